#version 330 core
// Map overlays (path ribbons, crosshair) in [0, 1]^2 coordinates.
in vec2 in_pos;
in vec4 in_color;
out vec4 v_color;
void main() {
    v_color = in_color;
    gl_Position = vec4(in_pos * 2.0 - 1.0, 0.0, 1.0);
}
