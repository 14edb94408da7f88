#version 330 core
// Lit character surface (sticks, joint spheres and the skinned mannequin).
#include "lighting.glsl"
in vec3 v_world;
in vec3 v_normal;
in vec4 v_color;
in vec4 v_light;
in float v_flags;
flat in vec4 v_foot_l;   // xyz foot joint, w contact weight (skinned style only)
flat in vec4 v_foot_r;
uniform vec3 u_eye;
uniform vec3 u_contact_color;
uniform vec3 u_select_color;
out vec4 f_color;
void main() {
    vec3 n = normalize(v_normal);
    vec3 v = normalize(u_eye - v_world);
    if (dot(n, v) < 0.0) n = -n;
    float ndl = max(dot(n, u_light_dir), 0.0);
    float sh = ndl > 0.0 ? shadow_factor(v_light) : 1.0;
    vec3 h = normalize(u_light_dir + v);
    float sp = max(dot(n, h), 0.0); sp *= sp; sp *= sp; sp *= sp; sp *= sp; sp *= sp;  // ^32 without pow
    float spec = sp * 0.25 * sh;
    float tl = v_foot_l.w * (1.0 - smoothstep(0.11, 0.15, distance(v_world, v_foot_l.xyz)));
    float tr = v_foot_r.w * (1.0 - smoothstep(0.11, 0.15, distance(v_world, v_foot_r.xyz)));
    vec3 albedo = mix(v_color.rgb, u_contact_color, 0.85 * max(tl, tr));
    vec3 col = albedo * (ambient(n) + u_light_color * ndl * sh) + spec * u_light_color;
    float rim = 1.0 - max(dot(n, v), 0.0); rim = rim * rim * rim;
    col += v_flags * rim * u_select_color;
    f_color = vec4(col, v_color.a);
}
