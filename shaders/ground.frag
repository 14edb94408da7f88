#version 330 core
// Ground: base colour with a 1 m / 0.25 m anti-aliased grid, lit by a constant (flat ground),
// fogged into the horizon colour.  Shadows are multiplied on afterwards by ground_shadow.frag,
// only over the casters' footprint.
in vec3 v_world;
in float v_fade;
in float v_fog;
uniform vec3 u_ground_color;
uniform vec3 u_grid_color;
uniform vec3 u_horizon_color;
uniform vec3 u_ground_light;   // ambient(up) + sun * max(light_dir.y, 0)
out vec4 f_color;
void main() {
    vec2 g = v_world.xz * 4.0;                 // minor cells of 0.25 m
    vec2 w = max(fwidth(g), vec2(1e-5));
    vec2 dmin = abs(fract(g - 0.5) - 0.5) / w;             // pixels to the nearest minor line
    vec2 dmaj = abs(fract(g * 0.25 - 0.5) - 0.5) * 4.0 / w;  // pixels to the nearest major line
    float wmax = max(w.x, w.y);
    float minor = (1.0 - min(min(dmin.x, dmin.y) / 0.8, 1.0)) * (1.0 - smoothstep(0.25, 0.8, wmax)) * 0.45;
    float major = (1.0 - min(min(dmaj.x, dmaj.y) / 1.2, 1.0)) * (1.0 - smoothstep(0.5, 1.6, wmax));
    vec3 albedo = mix(u_ground_color, u_grid_color, max(major, minor) * v_fade);
    f_color = vec4(mix(albedo * u_ground_light, u_horizon_color, v_fog), 1.0);
}
