#version 330 core
// Background gradient by view-ray elevation: horizon colour up to the zenith colour.
noperspective in vec3 v_ray;
uniform vec3 u_horizon_color;
uniform vec3 u_zenith_color;
out vec4 f_color;
void main() {
    float e = v_ray.y * inversesqrt(dot(v_ray, v_ray));
    f_color = vec4(mix(u_horizon_color, u_zenith_color, sqrt(max(e, 0.0))), 1.0);
}
