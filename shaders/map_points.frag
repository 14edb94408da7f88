#version 330 core
in vec4 v_color;
flat in float v_style;
flat in float v_size;
out vec4 f_color;
void main() {
    vec2 d = gl_PointCoord * 2.0 - 1.0;
    float r = length(d);
    float aa = 2.0 / max(v_size, 1.0);           // about one pixel of edge softness
    float disc = 1.0 - smoothstep(1.0 - aa, 1.0, r);
    if (disc <= 0.0) discard;
    vec3 col = v_color.rgb;
    if (v_style > 1.5) {                          // outlined disc
        col = mix(col, vec3(0.05), smoothstep(0.62 - aa, 0.62, r));
    } else if (v_style > 0.5) {                   // ring
        disc *= smoothstep(0.55 - aa, 0.55, r);
    }
    f_color = vec4(col, v_color.a * disc);
}
