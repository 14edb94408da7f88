#version 330 core
// Full-screen triangle at depth 1 (depth func <=, so early-z skips covered pixels); the view ray (un-normalised, to the far plane) is interpolated linearly,
// which is exact for a perspective camera and keeps the fragment shader cheap on llvmpipe.
uniform mat4 u_inv_view_proj;
uniform vec3 u_eye;
noperspective out vec3 v_ray;
void main() {
    vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2)) * 2.0 - 1.0;
    vec4 far = u_inv_view_proj * vec4(p, 1.0, 1.0);
    v_ray = far.xyz / far.w - u_eye;
    gl_Position = vec4(p, 1.0, 1.0);   // on the far plane: drawn last, only where nothing else is
}
