#version 330 core
// Background replay: the sky/ground colour rendered earlier for this camera, fetched per pixel.
// Drawn with the real ground geometry (and the sky triangle at depth 1) so depth stays correct.
uniform sampler2D u_cache;
out vec4 f_color;
void main() {
    f_color = texelFetch(u_cache, ivec2(gl_FragCoord.xy), 0);
}
