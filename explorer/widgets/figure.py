"""A map sample's motion as a small looping stick figure drawn with the imgui draw list (the hover
tooltip and the gallery); the figures come from ``ctl.previews`` (``explorer.stickfig``)."""

from __future__ import annotations

import time

from imgui_bundle import imgui

from ..stickfig import frame_at
from .common import UI, u32

BONE = (0.95, 0.62, 0.25)  # the characters' orange
GROUND = (0.55, 0.58, 0.62)
BACKDROP = (0.06, 0.07, 0.08)


def draw_figure(dl, pts, bones, x0: float, y0: float, size: float, colour=BONE) -> None:
    """One frame ``pts`` (J, 2) in the unit box (y down) as bones (B, 2) into the square at (x0, y0)."""
    thick = max(1.0, size / 60.0)
    col = u32(colour)
    p = [imgui.ImVec2(x0 + float(x) * size, y0 + float(y) * size) for x, y in pts]
    for c, par in bones:
        dl.add_line(p[int(c)], p[int(par)], col, thick)
    dl.add_circle_filled(p[0], thick * 1.6, col)


def figure_box(ui: UI, i: int, size: float, label: str = "") -> bool:
    """Reserve a size × size square at the cursor and play map sample i's preview in it (asked for
    when missing: '…' meanwhile); True when the animation was drawn."""
    ctl = ui.ctl
    ctl.previews.want([i])
    fig, bones = ctl.previews.get(i), ctl.previews.bones
    p = imgui.get_cursor_screen_pos()
    imgui.dummy(imgui.ImVec2(size, size))
    dl = imgui.get_window_draw_list()
    x0, y0 = p.x, p.y
    dl.add_rect_filled(imgui.ImVec2(x0, y0), imgui.ImVec2(x0 + size, y0 + size), u32(BACKDROP, 0.9), 3.0)
    drawn = fig is not None and bones is not None
    if drawn:
        ground = float(fig[..., 1].max()) * size + y0
        dl.add_line(imgui.ImVec2(x0 + size * 0.15, ground), imgui.ImVec2(x0 + size * 0.85, ground), u32(GROUND, 0.8))
        draw_figure(dl, fig[frame_at(time.perf_counter(), len(fig))], bones, x0, y0, size)
    else:
        dl.add_text(imgui.ImVec2(x0 + size / 2 - 6, y0 + size / 2 - 8), u32(GROUND), "…")
        ui.late_figures.append((i, x0, y0, size))
    if label:
        dl.add_text(imgui.ImVec2(x0 + 3, y0 + 2), u32((0.85, 0.85, 0.85)), label)
    return drawn


def draw_late(ui: UI) -> list[int]:
    """Figures whose preview arrived after their box was laid out this frame (the app waits a
    little for a newly hovered point's): drawn on the foreground list, over their '…'; returns their
    map indices."""
    ctl, done = ui.ctl, []
    for i, x0, y0, size in ui.late_figures:
        fig, bones = ctl.previews.get(i), ctl.previews.bones
        if fig is None or bones is None:
            continue
        dl = imgui.get_foreground_draw_list()
        dl.add_rect_filled(imgui.ImVec2(x0, y0), imgui.ImVec2(x0 + size, y0 + size), u32(BACKDROP), 3.0)
        draw_figure(dl, fig[frame_at(time.perf_counter(), len(fig))], bones, x0, y0, size)
        done.append(i)
    ui.late_figures = []
    return done
