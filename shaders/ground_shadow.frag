#version 330 core
// Shadow receiver on the ground over the casters' footprint. Outputs lit-with-shadow / lit (faded out
// with the fog), applied with multiplicative blending (dst * src) after the ground; with CACHED the
// cached ground colour is multiplied here and the quad is drawn before the ground (which early-z
// then skips there), so the footprint pixels are shaded once.
#include "lighting.glsl"
in vec3 v_world;
in float v_fade;
in float v_fog;
in vec4 v_light;
uniform vec3 u_ground_light;
uniform float u_shadow_strength;   // fraction of sunlight the shadow removes
#ifdef CACHED
uniform sampler2D u_cache;
#endif
out vec4 f_color;
void main() {
    float sh = shadow_factor(v_light);
    vec3 sun = u_light_color * max(u_light_dir.y, 0.0);
    vec3 ratio = (u_ground_light - sun * u_shadow_strength * (1.0 - sh)) / u_ground_light;
    vec3 k = mix(ratio, vec3(1.0), v_fog);
#ifdef CACHED
    f_color = vec4(texelFetch(u_cache, ivec2(gl_FragCoord.xy), 0).rgb * k, 1.0);
#else
    f_color = vec4(k, 1.0);
#endif
}
