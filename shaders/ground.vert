#version 330 core
// Ground on y = 0: a tessellated square centred under the camera target. Fog and grid fade are
// evaluated per vertex (smooth, far from the camera) to keep the fragment shader cheap.
in vec2 in_xz;              // [-1, 1]^2
uniform mat4 u_view_proj;
uniform vec3 u_eye;
uniform vec4 u_rect;        // centre x, centre z, half size x, half size z
uniform vec2 u_grid_fade;   // start, end distance of the grid fade
uniform vec2 u_fog;         // start, end distance of the fog
out vec3 v_world;
out float v_fade;
out float v_fog;
#ifdef SHADOW_RECEIVER
uniform mat4 u_light_vp;
out vec4 v_light;
#endif
void main() {
    vec3 world = vec3(u_rect.x + in_xz.x * u_rect.z, 0.0, u_rect.y + in_xz.y * u_rect.w);
    float dist = distance(u_eye, world);
    v_world = world;
    v_fade = 1.0 - smoothstep(u_grid_fade.x, u_grid_fade.y, dist);
    v_fog = smoothstep(u_fog.x, u_fog.y, dist);
#ifdef SHADOW_RECEIVER
    v_light = u_light_vp * vec4(world, 1.0);
#endif
    gl_Position = u_view_proj * vec4(world, 1.0);
}
