#version 330 core
// Linear-blend skinning: bone matrices of every character in an RGBA32F texture,
// 4 texels (the matrix rows) per matrix, one texture row per character = gl_InstanceID.
// Bone matrices are affine, so only the first three rows are fetched.
in vec3 in_position;
in vec3 in_normal;
in ivec2 in_bones;
in vec2 in_weights;
in vec4 in_color;      // per instance
in vec4 in_foot_l;     // per instance: xyz foot joint, w contact in [0, 1]
in vec4 in_foot_r;
in float in_flags;

uniform sampler2D u_bones;

// Returns the transpose of the 3x4 affine part: columns are the matrix rows, so v * m = M v.
mat3x4 bone_rows(int b) {
    int x = 4 * b;
    return mat3x4(texelFetch(u_bones, ivec2(x, gl_InstanceID), 0),
                  texelFetch(u_bones, ivec2(x + 1, gl_InstanceID), 0),
                  texelFetch(u_bones, ivec2(x + 2, gl_InstanceID), 0));
}

#ifdef SHADOW_PASS
uniform mat4 u_light_vp;
void main() {
    mat3x4 m = in_weights.x * bone_rows(in_bones.x) + in_weights.y * bone_rows(in_bones.y);
    gl_Position = u_light_vp * vec4(vec4(in_position, 1.0) * m, 1.0);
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
flat out vec4 v_foot_l;   // contact tint is evaluated per fragment
flat out vec4 v_foot_r;
void main() {
    mat3x4 m = in_weights.x * bone_rows(in_bones.x) + in_weights.y * bone_rows(in_bones.y);
    vec4 world = vec4(vec4(in_position, 1.0) * m, 1.0);
    vec3 n = normalize(vec4(in_normal, 0.0) * m);
    v_color = in_color;
    v_foot_l = in_foot_l;
    v_foot_r = in_foot_r;
    v_world = world.xyz;
    v_normal = n;
    v_flags = in_flags;
    v_light = u_light_vp * vec4(world.xyz + n * u_normal_bias, 1.0);
    gl_Position = u_view_proj * world;
}
#endif
