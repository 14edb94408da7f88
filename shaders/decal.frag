#version 330 core
in vec2 v_uv;
in vec4 v_color;
flat in float v_kind;
out vec4 f_color;
void main() {
    float r = length(v_uv);
    float a;
    if (v_kind < 0.5) a = (1.0 - smoothstep(0.8, 1.0, r)) * (0.55 + 0.45 * (1.0 - r));
    else a = smoothstep(0.72, 0.8, r) * (1.0 - smoothstep(0.92, 1.0, r));
    if (a <= 0.0) discard;
    f_color = vec4(v_color.rgb, v_color.a * a);
}
