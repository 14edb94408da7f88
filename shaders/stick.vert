#version 330 core
// Stick figures, instanced per character (gl_InstanceID = character). Each vertex belongs to one
// part (a bone prism or a joint sphere) of a unit mesh; the part's affine matrix (rows 0..2, scaled
// to the bone length and radius) and its colour (texel 3) come from an RGBA32F texture row.
in vec3 in_position;
in vec3 in_normal;
in int in_part;
in float in_flags;     // per instance: 1 = selected character
uniform sampler2D u_parts;

#ifdef SHADOW_PASS
uniform mat4 u_light_vp;
void main() {
    int x = 4 * in_part;
    vec4 p = vec4(in_position, 1.0);
    vec3 world = vec3(dot(texelFetch(u_parts, ivec2(x, gl_InstanceID), 0), p),
                      dot(texelFetch(u_parts, ivec2(x + 1, gl_InstanceID), 0), p),
                      dot(texelFetch(u_parts, ivec2(x + 2, gl_InstanceID), 0), p));
    gl_Position = u_light_vp * vec4(world, 1.0);
}
#else
uniform mat4 u_view_proj;
uniform mat4 u_light_vp;
uniform float u_normal_bias;
out vec3 v_world;
out vec3 v_normal;
out vec4 v_color;
out vec4 v_light;
out float v_flags;
flat out vec4 v_foot_l;
flat out vec4 v_foot_r;
void main() {
    int x = 4 * in_part;
    vec4 r0 = texelFetch(u_parts, ivec2(x, gl_InstanceID), 0);
    vec4 r1 = texelFetch(u_parts, ivec2(x + 1, gl_InstanceID), 0);
    vec4 r2 = texelFetch(u_parts, ivec2(x + 2, gl_InstanceID), 0);
    vec4 p = vec4(in_position, 1.0);
    vec3 world = vec3(dot(r0, p), dot(r1, p), dot(r2, p));
    vec3 s2 = r0.xyz * r0.xyz + r1.xyz * r1.xyz + r2.xyz * r2.xyz;   // squared column scales
    vec3 nl = in_normal / s2;                                         // inverse-transpose of R * S
    vec3 n = normalize(vec3(dot(r0.xyz, nl), dot(r1.xyz, nl), dot(r2.xyz, nl)));
    v_world = world;
    v_normal = n;
    v_color = texelFetch(u_parts, ivec2(x + 3, gl_InstanceID), 0);
    v_flags = in_flags;
    v_foot_l = vec4(0.0);
    v_foot_r = vec4(0.0);
    v_light = u_light_vp * vec4(world + n * u_normal_bias, 1.0);
    gl_Position = u_view_proj * vec4(world, 1.0);
}
#endif
