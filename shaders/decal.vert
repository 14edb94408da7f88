#version 330 core
// Instanced ground decals (contact discs, selection rings) just above y = 0.
in vec2 in_corner;      // [-1, 1]^2
in vec4 in_decal;       // per instance: x, z, radius, kind (0 disc, 1 ring)
in vec4 in_color;       // per instance
uniform mat4 u_view_proj;
out vec2 v_uv;
out vec4 v_color;
flat out float v_kind;
void main() {
    v_uv = in_corner;
    v_color = in_color;
    v_kind = in_decal.w;
    vec3 world = vec3(in_decal.x + in_corner.x * in_decal.z, 0.004, in_decal.y + in_corner.y * in_decal.z);
    gl_Position = u_view_proj * vec4(world, 1.0);
}
