#version 330 core
// Latent-map scatter: one GL point per sample, positions in [0, 1]^2 (y up).
in vec2 in_pos;
in vec4 in_color;
in float in_size;    // diameter in pixels
in float in_style;   // 0 filled disc, 1 ring, 2 disc with dark outline
out vec4 v_color;
flat out float v_style;
flat out float v_size;
void main() {
    v_color = in_color;
    v_style = in_style;
    v_size = in_size;
    gl_PointSize = in_size;
    gl_Position = vec4(in_pos * 2.0 - 1.0, 0.0, 1.0);
}
