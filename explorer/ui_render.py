"""Draw imgui's output, skipping opaque side panels whose pixels are already on screen.

On llvmpipe the panels' fill costs ~10 ms a frame, while they change only when touched.  Where
the window system keeps the back buffer across swaps (Mesa/Xlib copies on swap; checked at start),
a panel whose draw list is byte-identical to the previous frame's - and that no tooltip, popup or
menu covered in this or the previous frame - is not drawn again.  Everything else (the timeline
over the 3D view, overlays, popups) is drawn every frame.  Elsewhere (page-flipping drivers) every
frame is drawn in full.  A full redraw also happens every ``refresh`` frames and after a resize.
"""

from __future__ import annotations

import ctypes
import zlib

import numpy as np
from imgui_bundle import imgui

_VERT = np.dtype([("pos", "<f4", 2), ("uv", "<f4", 2), ("col", "<u4")])


def back_buffer_preserved(glfw, window, ctx) -> bool:
    """True when the back buffer still holds the last frame after a swap (copy-swap)."""
    ok = True
    for color in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)):
        ctx.screen.use()
        ctx.clear(*color, 1.0)
        glfw.swap_buffers(window)
        px = np.frombuffer(ctx.screen.read(viewport=(0, 0, 1, 1), components=3), np.uint8)
        _ = ctx.error  # the default-framebuffer read leaves GL error 1282
        ok &= bool(np.array_equal(px > 127, np.asarray(color) > 0.5))
    return ok


def _buffers(dl) -> tuple[bytes, bytes]:
    vtx = ctypes.string_at(dl.vtx_buffer.data_address(), dl.vtx_buffer.size() * imgui.VERTEX_SIZE)
    idx = ctypes.string_at(dl.idx_buffer.data_address(), dl.idx_buffer.size() * imgui.INDEX_SIZE)
    return vtx, idx


def _digest(dl, vtx: bytes, idx: bytes) -> int:
    """crc32 of a draw list's vertices, indices and commands (texture, clip rect, counts)."""
    cmds = [(_tex(c), tuple(c.clip_rect), c.elem_count, c.idx_offset) for c in dl.cmd_buffer]
    return zlib.crc32(repr(cmds).encode(), zlib.crc32(idx, zlib.crc32(vtx)))


def _tex(cmd) -> int:
    try:
        return cmd.get_tex_id()
    except RuntimeError:  # a texture the backend has not uploaded yet (first frame): unique key
        return -id(cmd)


def _bounds(dl, vtx: bytes):
    """Screen box (x0, y0, x1, y1) of what a draw list covers (its vertices within its clip
    rectangles), or None when it draws nothing."""
    rects = [tuple(c.clip_rect) for c in dl.cmd_buffer if c.elem_count]
    if not rects or not vtx:
        return None
    r = np.asarray(rects, np.float64)
    lo, hi = r[:, :2].min(0), r[:, 2:].max(0)
    if imgui.VERTEX_SIZE == _VERT.itemsize:
        pos = np.frombuffer(vtx, _VERT)["pos"]
        lo, hi = np.maximum(pos.min(0), lo), np.minimum(pos.max(0), hi)
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


def _overlap(a, b) -> bool:
    return a is not None and b is not None and a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


class PanelRenderer:
    """impl: the imgui GL backend; panels: names of opaque windows that may be skipped."""

    def __init__(self, impl, panels=("Controls", "Latent map"), preserved: bool = False, refresh: int = 120):
        self.impl, self.panels, self.preserved, self.refresh = impl, tuple(panels), preserved, refresh
        self._last: dict = {}  # panel -> (digest, extra key)
        self._covers_last: list = []
        self._size = None
        self._n = 0
        self.skipped = 0  # panels skipped in the last frame (for tests / the HUD)

    def render(self, draw_data, extra: dict | None = None) -> None:
        """extra: panel -> a key for content the draw list cannot see (e.g. a texture's version)."""
        extra = extra or {}
        lists = list(draw_data.cmd_lists)
        size = (draw_data.display_size.x, draw_data.display_size.y)
        self._n += 1
        full = (not self.preserved or size != self._size or self._n % self.refresh == 0)
        self._size = size
        bufs = [_buffers(dl) for dl in lists]
        covers = [_bounds(dl, b[0]) for dl, b in zip(lists, bufs) if dl._owner_name not in self.panels]
        keep, skipped, now = [], 0, {}
        for dl, (vtx, idx) in zip(lists, bufs):
            name = dl._owner_name
            if name in self.panels:
                key = (_digest(dl, vtx, idx), extra.get(name))
                now[name] = key
                box = _bounds(dl, vtx)
                covered = any(_overlap(box, c) for c in covers + self._covers_last)
                if not full and not covered and self._last.get(name) == key:
                    skipped += 1
                    continue
            keep.append(dl)
        self._last, self._covers_last, self.skipped = now, covers, skipped
        if skipped == 0:
            self.impl.render(draw_data)
            return
        sub = imgui.ImDrawData()
        sub.valid = True
        sub.display_pos, sub.display_size = draw_data.display_pos, draw_data.display_size
        sub.framebuffer_scale = draw_data.framebuffer_scale
        for dl in keep:
            sub.add_draw_list(dl)
        self.impl.render(sub)
