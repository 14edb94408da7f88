"""The 3D view's own framebuffer and its copy into the window.

On llvmpipe, drawing the scene into an offscreen RGBA8 framebuffer and copying it into the window
with one texel-fetch pass is ~30% cheaper than drawing into the window directly (the scene's
background cache blits fast between same-format framebuffers, slowly into the window's).  It also
makes the window's pixels those of the headless renderer, which uses the same kind of target.
"""

from __future__ import annotations

import moderngl

_VERT = """#version 330
void main() {
    vec2 p = vec2((gl_VertexID << 1) & 2, gl_VertexID & 2);
    gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);
}"""
_FRAG = """#version 330
uniform sampler2D u_image;
out vec4 color;
void main() { color = vec4(texelFetch(u_image, ivec2(gl_FragCoord.xy), 0).rgb, 1.0); }"""


class ViewTarget:
    """An offscreen colour texture + depth buffer sized to the view; ``present`` copies it into the
    bottom-left corner of the window's framebuffer."""

    def __init__(self, ctx):
        self.ctx = ctx
        self.prog = ctx.program(vertex_shader=_VERT, fragment_shader=_FRAG)
        self.vao = ctx.vertex_array(self.prog, [])
        self.size = (0, 0)
        self.tex = self.depth = self.fbo = None

    def use(self, w: int, h: int):
        if (w, h) != self.size:
            self.release_targets()
            self.tex = self.ctx.texture((w, h), 4)
            self.depth = self.ctx.depth_renderbuffer((w, h))
            self.fbo = self.ctx.framebuffer([self.tex], self.depth)
            self.size = (w, h)
        self.fbo.use()
        self.ctx.viewport = (0, 0, w, h)
        return self.fbo

    def present(self) -> None:
        ctx, (w, h) = self.ctx, self.size
        ctx.screen.use()
        ctx.viewport = (0, 0, w, h)
        ctx.disable(moderngl.BLEND | moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        self.tex.use(0)
        self.prog["u_image"].value = 0
        self.vao.render(moderngl.TRIANGLES, vertices=3)

    def release_targets(self) -> None:
        for obj in (self.fbo, self.tex, self.depth):
            if obj is not None:
                obj.release()
        self.fbo = self.tex = self.depth = None

    def release(self) -> None:
        self.release_targets()
        self.vao.release()
        self.prog.release()
