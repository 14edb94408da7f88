"""Offscreen OpenGL through EGL (Mesa llvmpipe works; no X server needed)."""

from __future__ import annotations

import numpy as np

from .errors import RenderError

EGL_HELP = (
    "Could not create an OpenGL 3.3 context through EGL. On Debian/Ubuntu install the Mesa EGL stack: "
    "`apt-get install -y libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 libglx-mesa0` "
    "(and `pip install moderngl glcontext`)."
)


def create_offscreen_context(require: int = 330):
    """A standalone moderngl context on EGL; raises RenderError with install hints on failure."""
    try:
        import moderngl
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise RenderError(f"moderngl is not installed ({exc}). {EGL_HELP}") from exc
    try:
        return moderngl.create_context(standalone=True, backend="egl", require=require)
    except Exception as exc:  # glcontext raises plain Exception subclasses
        raise RenderError(f"{EGL_HELP} Underlying error: {type(exc).__name__}: {exc}") from exc


def gl_renderer_string(ctx) -> str:
    """e.g. 'llvmpipe (LLVM 15.0.6, 256 bits) / OpenGL 4.5 (Core Profile) Mesa 22.3.6'."""
    info = ctx.info
    return f"{info.get('GL_RENDERER', '?')} / OpenGL {info.get('GL_VERSION', '?')}"


class OffscreenTarget:
    """A colour + depth framebuffer of a fixed size (no MSAA)."""

    def __init__(self, ctx, width: int, height: int):
        width, height = int(width), int(height)
        if width <= 0 or height <= 0:
            raise RenderError(f"offscreen target size must be positive, got {width}x{height}")
        self.ctx = ctx
        self.width, self.height = width, height
        try:
            self._color = ctx.renderbuffer((width, height), components=4)
            self._depth = ctx.depth_renderbuffer((width, height))
            self.fbo = ctx.framebuffer(color_attachments=[self._color], depth_attachment=self._depth)
        except Exception as exc:
            raise RenderError(f"could not allocate a {width}x{height} framebuffer: {exc}") from exc

    @property
    def size(self) -> tuple[int, int]:
        return self.width, self.height

    def use(self) -> None:
        self.fbo.use()
        self.ctx.viewport = (0, 0, self.width, self.height)

    def read(self) -> np.ndarray:
        """(H, W, 3) uint8, row 0 at the top of the image."""
        data = self.fbo.read(components=3, alignment=1)
        return np.frombuffer(data, np.uint8).reshape(self.height, self.width, 3)[::-1].copy()

    def release(self) -> None:
        for obj in (self.fbo, self._color, self._depth):
            obj.release()

    def __enter__(self) -> "OffscreenTarget":
        return self

    def __exit__(self, *exc) -> None:
        self.release()
