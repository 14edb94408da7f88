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
SELECTED = (0.95, 0.95, 0.95)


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
    """Draws up to tens of thousands of points as round GL points into an RGBA texture.

    Point positions and colours live in separate buffers: a recolouring uploads only the colours
    (``uploads`` counts both kinds)."""

    def __init__(self, ctx, size: tuple[int, int] = (512, 512), shader_dir=None,
                 background=(0.09, 0.10, 0.12)):
        self.ctx = ctx
        self.background = tuple(background)
        d = shader_dir or SHADER_DIR
        self.points_prog = load_program(ctx, d, "map_points.vert", "map_points.frag")
        self.flat_prog = load_program(ctx, d, "map_flat.vert", "flat.frag")
        self.points = DynamicBuffer(ctx, 1 << 16)  # xy, size, style per point
        self.point_colors = DynamicBuffer(ctx, 1 << 16)  # rgba per point
        self.uploads = {"points": 0, "colors": 0}
        self.markers = DynamicBuffer(ctx)
        self.lines = DynamicBuffer(ctx)
        self._vaos: dict[str, tuple[int, object]] = {}
        self.texture = self.fbo = None
        self._base_tex = self._base = None  # background + points, re-drawn only when they change
        self.size = (0, 0)
        self._uploaded = None  # (points, size_px) of the uploaded point buffer
        self._uploaded_colors = None
        self._scatter_version = 0  # +1 on every upload: the cached scatter is stale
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

    def _points_vao(self):
        key = (self.points.generation, self.point_colors.generation)
        gen, vao = self._vaos.get("points", (None, None))
        if gen != key:
            if vao is not None:
                vao.release()
            vao = self.ctx.vertex_array(self.points_prog, [
                (self.points.buffer, "2f 1f 1f", "in_pos", "in_size", "in_style"),
                (self.point_colors.buffer, "4f", "in_color")])
            self._vaos["points"] = (key, vao)
        return vao

    def _upload_points(self, pts: np.ndarray, cols: np.ndarray, size_px: float) -> None:
        """Write what changed: positions and sizes, and/or colours (a recolouring is the latter alone)."""
        last = self._uploaded
        if last is None or last[1] != float(size_px) or not np.array_equal(last[0], pts):
            geom = np.empty((len(pts), 4), np.float32)
            geom[:, :2], geom[:, 2], geom[:, 3] = pts, size_px, STYLE_DISC
            self.points.write(geom)
            self._uploaded, self._n_points = (pts.copy(), float(size_px)), len(pts)
            self.uploads["points"] += 1
            self._scatter_version += 1
        if self._uploaded_colors is None or not np.array_equal(self._uploaded_colors, cols):
            rgba = np.empty((len(cols), 4), np.float32)
            rgba[:, :3], rgba[:, 3] = cols, 0.9
            self.point_colors.write(rgba)
            self._uploaded_colors = cols.copy()
            self.uploads["colors"] += 1
            self._scatter_version += 1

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
             current=None, a=None, b=None, path=None, highlight=None, selected=None, size=None):
        """Render the map and return its texture.

        points (N, 2) in [0, 1]^2; colors (N, 3) in [0, 1] (default grey); current / a / b: (x, y)
        markers; path: (M, 2) polyline; highlight: indices of points to ring; selected: indices of the
        selection (a thinner white ring each)."""
        if size is not None:
            self.resize(size)
        pts = np.asarray(points, np.float32).reshape(-1, 2)
        n = len(pts)
        cols = np.full((n, 3), 0.7, np.float32) if colors is None else np.asarray(colors, np.float32)
        if cols.shape != (n, 3):
            raise RenderError(f"map colors must be (N={n}, 3), got {cols.shape}")
        self._upload_points(pts, cols, size_px)  # the cached scatter is re-drawn only after an upload
        marks = []
        if selected is not None and len(np.atleast_1d(selected)):
            idx = np.asarray(selected, np.int64).reshape(-1)
            idx = idx[(idx >= 0) & (idx < n)]
            marks.append(self._pack(pts[idx], SELECTED, size_px * 1.9 + 2.0, STYLE_RING))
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
        base_key = (self._scatter_version, self.size, self.background)
        if base_key != self._base_key:  # the scatter itself: only when points, colours or size change
            self._base.use()
            ctx.viewport = (0, 0, *self.size)
            ctx.clear(*self.background, 1.0)
            if self._n_points:
                self._points_vao().render(moderngl.POINTS, vertices=self._n_points)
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
        if prev is not None and not isinstance(prev.mglo, moderngl.InvalidObject):  # (not another's released one)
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
        for obj in (self.points, self.point_colors, self.markers, self.lines, self.points_prog, self.flat_prog, self.fbo, self.texture,
                    self._base, self._base_tex):
            obj.release()


def map_picture(img: np.ndarray, col, font_px: int = 12) -> np.ndarray:
    """A rendered map (H, W, 3) uint8, row 0 at the top (``MapRenderer.read``) with Colouring
    ``col``'s cluster labels drawn on it and its legend below it (PIL's font): for PNGs without imgui."""
    from PIL import Image, ImageDraw, ImageFont

    h, w = img.shape[:2]
    font = ImageFont.load_default(size=font_px)
    leg = col.legend
    pad = font_px // 2
    texts = [f"{name} ({count})" for name, _, count in leg.entries]
    widest = max((font.getlength(t) for t in texts), default=0.0) + font_px + pad
    per_row = max(1, int((w - 2 * pad) // widest)) if texts else 1
    lines = 1 + bool(leg.note) + (-(-len(texts) // per_row) if texts else 1)
    out = Image.new("RGB", (w, h + lines * (font_px + pad) + 2 * pad + (font_px if leg.bar is not None else 0)),
                    (24, 26, 30))
    out.paste(Image.fromarray(img), (0, 0))
    d = ImageDraw.Draw(out)
    from ..map_colours import spread_labels

    boxes = [d.textbbox((0, 0), lb.text, font=font, anchor="mm") for lb in col.labels]
    centres = spread_labels([(lb.xy[0] * w, (1.0 - lb.xy[1]) * h) for lb in col.labels],
                            [(b[2] - b[0] + 4, b[3] - b[1] + 2) for b in boxes], x_range=(0, w))
    for lb, (x, y) in zip(col.labels, centres):
        box = d.textbbox((x, y), lb.text, font=font, anchor="mm")
        d.rectangle((box[0] - 2, box[1] - 1, box[2] + 2, box[3] + 1), fill=(0, 0, 0))
        d.text((x, y), lb.text, font=font, fill=(255, 255, 255), anchor="mm")
    y = h + pad
    d.text((pad, y), leg.title, font=font, fill=(230, 230, 230))
    y += font_px + pad
    if leg.note:
        d.text((pad, y), leg.note, font=font, fill=(150, 150, 150))
        y += font_px + pad
    if leg.bar is not None:
        x0, x1 = pad, w - pad
        for i, c in enumerate(leg.bar):
            a = x0 + (x1 - x0) * i / len(leg.bar)
            b = x0 + (x1 - x0) * (i + 1) / len(leg.bar)
            d.rectangle((a, y, b, y + font_px - 1), fill=tuple(int(v * 255) for v in c))
        y += font_px + 2
        d.text((x0, y), f"{leg.vmin:.3g}", font=font, fill=(230, 230, 230))
        d.text((x1, y), f"{leg.vmax:.3g}", font=font, fill=(230, 230, 230), anchor="ra")
    cw = (w - 2 * pad) / per_row
    for i, ((_, c, _), text) in enumerate(zip(leg.entries, texts)):
        x, yy = pad + (i % per_row) * cw, y + (i // per_row) * (font_px + pad)
        d.rectangle((x, yy + 2, x + font_px - 4, yy + font_px - 2), fill=tuple(int(v * 255) for v in c))
        d.text((x + font_px, yy), text, font=font, fill=(230, 230, 230))
    return np.asarray(out)
