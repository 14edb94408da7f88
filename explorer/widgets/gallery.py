"""The gallery: a window with a grid of the map selection's motions playing together as small stick
figures (at most ``previews.GALLERY_MAX``); click one to play it in the 3D view."""

from __future__ import annotations

import math

from imgui_bundle import imgui

from ..previews import GALLERY_MAX
from .common import UI
from .figure import figure_box


def draw(ui: UI) -> None:
    ctl, m = ui.ctl, ui.ctl.state.map
    ui.gallery_drawn = 0
    sel = ctl.selection.indices()
    if not m.gallery or not sel:
        return
    shown = sel[:GALLERY_MAX]
    cols = math.ceil(math.sqrt(len(shown)))
    cell = ui.font_px * (6.0 if cols <= 4 else 4.5)
    view = ui.rects.get("view", (0, 0, 800, 600))
    imgui.set_next_window_pos(imgui.ImVec2(view[0] + 12, view[1] + 40), imgui.Cond_.first_use_ever)
    imgui.set_next_window_bg_alpha(0.92)
    of = f"{len(shown)} of {len(sel)}" if len(sel) > len(shown) else f"{len(sel)}"
    title = f"Gallery: {of} selected"
    flags = imgui.WindowFlags_.always_auto_resize | imgui.WindowFlags_.no_collapse
    opened, keep = imgui.begin(f"{title}###gallery", True, flags)
    if opened:
        ctl.previews.want(shown)
        for k, i in enumerate(shown):
            if k % cols:
                imgui.same_line()
            ui.gallery_drawn += figure_box(ui, i, cell, f"#{i}")
            if imgui.is_item_hovered():
                imgui.set_tooltip(f"map #{i}: click to play it")
                if imgui.is_mouse_clicked(imgui.MouseButton_.left):
                    ctl.select_map_point(i)
        p, size = imgui.get_window_pos(), imgui.get_window_size()
        ui.rects["gallery_window"] = (p.x, p.y, p.x + size.x, p.y + size.y)
    imgui.end()
    if keep is False:
        ctl.selection.set_gallery(False)
