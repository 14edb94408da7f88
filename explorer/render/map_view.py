"""2-D scatter of the latent map drawn with moderngl into its own texture (cheap on llvmpipe).

Coordinates are in [0, 1]^2 with y up: (0, 0) is the bottom-left corner of the map.  The result is a
``moderngl.Texture`` (GL convention, row 0 at the bottom); show it with imgui as
``imgui.image(tex.glo, size, uv0=(0, 1), uv1=(1, 0))``.  ``read()`` returns it top-down.
"""

from __future__ import annotations

import moderngl
import numpy as np

from .errors import RenderError
from .programs import SHADER_DIR, DynamicBuffer, load_program

STYLE_DISC, STYLE_RING, STYLE_OUTLINED = 0.0, 1.0, 2.0
MARKER_A = (1.0, 0.55, 0.1)
MARKER_B = (0.2, 0.8, 1.0)
MARKER_CURRENT = (1.0, 1.0, 1.0)
HIGHLIGHT = (1.0, 0.95, 0.3)


def path_ribbon(path: np.ndarray, width_px: float, size: tuple[int, int], color) -> np.ndarray:
    """(M, 2) polyline in [0, 1]^2 -> (6 (M - 1), 6) triangle vertices (xy + rgba), ``width_px`` wide."""
    p = np.asarray(path, np.float32).reshape(-1, 2)
    if len(p) < 2:
        return np.zeros((0, 6), np.float32)
    px = p * np.asarray(size, np.float32)  # work in pixels so the width is isotropic
    seg = px[1:] - px[:-1]
    nrm = np.stack([-seg[:, 1], seg[:, 0]], -1)
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-6)
    off = nrm * (width_px / 2.0)
    a0, a1, b0, b1 = px[:-1] - off, px[:-1] + off, px[1:] - off, px[1:] + off
    tri = np.stack([a0, b0, b1, a0, b1, a1], 1).reshape(-1, 2) / np.asarray(size, np.float32)
    col = np.broadcast_to(np.asarray(color, np.float32), (len(tri), 4))
    return np.concatenate([tri, col], 1).astype(np.float32)


class MapRenderer:
    """Draws up to tens of thousands of points as round GL points into an RGBA texture."""

    def __init__(self, ctx, size: tuple[int, int] = (512, 512), shader_dir=None,
                 background=(0.09, 0.10, 0.12)):
        self.ctx = ctx
        self.background = tuple(background)
        d = shader_dir or SHADER_DIR
        self.points_prog = load_program(ctx, d, "map_points.vert", "map_points.frag")
        self.flat_prog = load_program(ctx, d, "map_flat.vert", "flat.frag")
        self.points = DynamicBuffer(ctx, 1 << 16)
        self.markers = DynamicBuffer(ctx)
        self.lines = DynamicBuffer(ctx)
        self._vaos: dict[str, tuple[int, object]] = {}
        self.texture = self.fbo = None
        self._base_tex = self._base = None  # background + points, re-drawn only when they change
        self.size = (0, 0)
        self._uploaded = None  # (points, colors, size_px, token) of the uploaded point buffer
        self._base_key = None
        self._n_points = 0
        self.resize(size)

    def resize(self, size: tuple[int, int]) -> None:
        w, h = int(size[0]), int(size[1])
        if w <= 0 or h <= 0:
            raise RenderError(f"map size must be positive, got {w}x{h}")
        if (w, h) == self.size:
            return
        for obj in (self.fbo, self.texture, self._base, self._base_tex):
            if obj is not None:
                obj.release()
        self.texture = self.ctx.texture((w, h), 4)
        self.texture.filter = (moderngl.LINEAR, moderngl.LINEAR)
        self.fbo = self.ctx.framebuffer([self.texture])
        self._base_tex = self.ctx.texture((w, h), 4)
        self._base = self.ctx.framebuffer([self._base_tex])
        self.size = (w, h)
        self._base_key = None

    def _vao(self, name: str, prog, buf: DynamicBuffer, fmt: str, attrs):
        gen, vao = self._vaos.get(name, (-1, None))
        if gen != buf.generation:
            if vao is not None:
                vao.release()
            vao = self.ctx.vertex_array(prog, [(buf.buffer, fmt, *attrs)])
            self._vaos[name] = (buf.generation, vao)
        return vao

    @staticmethod
    def _pack(xy, rgb, size_px, style, alpha=1.0) -> np.ndarray:
        xy = np.asarray(xy, np.float32).reshape(-1, 2)
        out = np.empty((len(xy), 8), np.float32)
        out[:, :2] = xy
        out[:, 2:5] = np.broadcast_to(np.asarray(rgb, np.float32).reshape(-1, 3), (len(xy), 3))
        out[:, 5] = alpha
        out[:, 6] = size_px
        out[:, 7] = style
        return out

    def draw(self, points: np.ndarray, colors: np.ndarray | None = None, size_px: float = 4.0,
             current=None, a=None, b=None, path=None, highlight=None, size=None):
        """Render the map and return its texture.

        points (N, 2) in [0, 1]^2; colors (N, 3) in [0, 1] (default grey); current / a / b: (x, y)
        markers; path: (M, 2) polyline; highlight: indices of points to ring."""
        if size is not None:
            self.resize(size)
        pts = np.asarray(points, np.float32).reshape(-1, 2)
        n = len(pts)
        cols = np.full((n, 3), 0.7, np.float32) if colors is None else np.asarray(colors, np.float32)
        if cols.shape != (n, 3):
            raise RenderError(f"map colors must be (N={n}, 3), got {cols.shape}")
        last = self._uploaded
        if last is None or last[2] != float(size_px) or not (np.array_equal(last[0], pts) and np.array_equal(last[1], cols)):
            # re-upload (and re-draw the cached scatter) only when points, colours or size changed
            self.points.write(self._pack(pts, cols, size_px, STYLE_DISC, 0.9))
            self._uploaded, self._n_points = (pts.copy(), cols.copy(), float(size_px), object()), n
        marks = []
        if highlight is not None and len(np.atleast_1d(highlight)):
            idx = np.asarray(highlight, np.int64).reshape(-1)
            idx = idx[(idx >= 0) & (idx < n)]
            marks.append(self._pack(pts[idx], HIGHLIGHT, size_px * 2.2 + 2.0, STYLE_RING))
        for xy, rgb in ((a, MARKER_A), (b, MARKER_B)):
            if xy is not None:
                marks.append(self._pack(xy, rgb, max(14.0, size_px * 3.5), STYLE_OUTLINED))
        if current is not None:
            marks.append(self._pack(current, (0.0, 0.0, 0.0), max(18.0, size_px * 4.5), STYLE_RING))
            marks.append(self._pack(current, MARKER_CURRENT, max(15.0, size_px * 3.8), STYLE_RING))
        mk = np.concatenate(marks) if marks else np.zeros((0, 8), np.float32)
        self.markers.write(mk)
        line = path_ribbon(path, 2.0, self.size, (1.0, 1.0, 1.0, 0.85)) if path is not None else np.zeros((0, 6), np.float32)
        self.lines.write(line)

        ctx = self.ctx
        prev = ctx.fbo
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        ctx.enable(moderngl.BLEND | moderngl.PROGRAM_POINT_SIZE)
        ctx.blend_func = moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA
        fmt, attrs = "2f 4f 1f 1f", ("in_pos", "in_color", "in_size", "in_style")
        base_key = (id(self._uploaded[3]), self.size, self.background)
        if base_key != self._base_key:  # the scatter itself: only when points, colours or size change
            self._base.use()
            ctx.viewport = (0, 0, *self.size)
            ctx.clear(*self.background, 1.0)
            if self._n_points:
                self._vao("points", self.points_prog, self.points, fmt, attrs).render(
                    moderngl.POINTS, vertices=self._n_points)
            self._base_key = base_key
        ctx.copy_framebuffer(self.fbo, self._base)  # markers change every frame: start from the cache
        self.fbo.use()
        ctx.viewport = (0, 0, *self.size)
        if len(line):
            self._vao("lines", self.flat_prog, self.lines, "2f 4f", ("in_pos", "in_color")).render(
                moderngl.TRIANGLES, vertices=len(line))
        if len(mk):
            self._vao("markers", self.points_prog, self.markers, fmt, attrs).render(moderngl.POINTS, vertices=len(mk))
        ctx.disable(moderngl.BLEND | moderngl.PROGRAM_POINT_SIZE)
        if prev is not None:
            prev.use()
        return self.texture

    def read(self) -> np.ndarray:
        """(H, W, 3) uint8 of the last ``draw``, row 0 at the top (y = 1)."""
        w, h = self.size
        data = self.fbo.read(components=3, alignment=1)
        return np.frombuffer(data, np.uint8).reshape(h, w, 3)[::-1].copy()

    def release(self) -> None:
        for _, vao in self._vaos.values():
            vao.release()
        for obj in (self.points, self.markers, self.lines, self.points_prog, self.flat_prog, self.fbo, self.texture,
                    self._base, self._base_tex):
            obj.release()
