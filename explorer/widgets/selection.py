"""The map's selection and filters: Shift+drag draws a box, Ctrl+drag a lasso (the points inside,
unless filtered out, become the selection); the selection bar ('crowd', 'gallery', 'clear'); the
filter controls (predicted actions, an attribute score range); the hover tooltip with the
sample's motion playing in it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from imgui_bundle import imgui

from .common import UI, dim, record, tip, u32
from .figure import figure_box

LASSO_STEP = 0.004  # map units between lasso vertices
SHAPE = (1.0, 0.95, 0.3)  # the box / lasso outline while it is drawn
HINT = "Shift+drag: box · Ctrl+drag: lasso"


@dataclass
class MapDrag:
    mode: str  # 'box' | 'lasso'
    points: list = field(default_factory=list)  # map coordinates (x, y up)


# ----------------------------------------------------------------------------------- box / lasso
def track_drag(ui: UI, xy, hovered: bool) -> bool:
    """Start (Shift / Ctrl + press on the map), extend and finish a box or lasso; True while one is
    being drawn (and in the frame it is released), when the map's click and hover stay off."""
    io, d = imgui.get_io(), ui.map_drag
    p = (float(np.clip(xy[0], 0, 1)), float(np.clip(xy[1], 0, 1)))
    if d is None:
        if hovered and imgui.is_mouse_clicked(imgui.MouseButton_.left) and (io.key_shift or io.key_ctrl):
            ui.map_drag = MapDrag("box" if io.key_shift else "lasso", [p, p])
            return True
        return False
    if d.mode == "box":
        d.points[1] = p
    elif np.hypot(p[0] - d.points[-1][0], p[1] - d.points[-1][1]) >= LASSO_STEP:
        d.points.append(p)
    if imgui.is_mouse_down(imgui.MouseButton_.left):
        return True
    ui.map_drag = None
    if d.mode == "box":
        ui.ctl.selection.box(d.points[0], d.points[1])
    else:
        ui.ctl.selection.lasso(d.points)
    return True


def draw_drag(ui: UI, x0: float, y0: float, s: float) -> None:
    """The box or lasso being drawn, over the map image at (x0, y0), side s."""
    d = ui.map_drag
    if d is None:
        return
    pts = [imgui.ImVec2(x0 + x * s, y0 + (1.0 - y) * s) for x, y in d.points]
    dl = imgui.get_window_draw_list()
    if d.mode == "box":
        a, b = pts[0], pts[1]
        dl.add_rect(imgui.ImVec2(min(a.x, b.x), min(a.y, b.y)), imgui.ImVec2(max(a.x, b.x), max(a.y, b.y)),
                    u32(SHAPE), 0.0, 1.5)
    elif len(pts) >= 2:
        dl.add_polyline(pts, u32(SHAPE), 1.5, imgui.ImDrawFlags_.closed if len(pts) > 2 else 0)


# ----------------------------------------------------------------------------------- tooltip
def point_tooltip(ui: UI, i: int, text: str) -> None:
    """The hovered sample's facts and its motion playing (from ctl.previews)."""
    imgui.begin_tooltip()
    imgui.text(text)
    if figure_box(ui, i, ui.font_px * 7):
        ui.preview_drawn = i
    imgui.end_tooltip()


# ----------------------------------------------------------------------------------- selection bar
def selection_bar(ui: UI) -> None:
    """'N selected' and what to do with them, or how to select."""
    ctl = ui.ctl
    sel = ctl.selection.indices()
    if not sel:
        dim(f"{HINT} to select points")
        return
    imgui.text(f"{len(sel)} selected")
    imgui.same_line()
    if imgui.small_button("crowd##sel"):
        ctl.selection.crowd()
    record(ui, "selection_crowd")
    tip("crowd from selection: one character per selected sample (their own W, no jitter)")
    imgui.same_line()
    m = ctl.state.map
    if imgui.small_button("close gallery##sel" if m.gallery else "gallery##sel"):
        ctl.selection.set_gallery(not m.gallery)
    record(ui, "selection_gallery")
    tip("a window with the selection's motions playing together")
    imgui.same_line()
    if imgui.small_button("clear##sel"):
        ctl.selection.clear()
    record(ui, "selection_clear")
    if ctl.state.crowd.members:
        dim(f"crowd: {len(ctl.state.crowd.members)} selected samples")
        imgui.same_line()
        if imgui.small_button("back to one##sel"):
            ctl.selection.clear_crowd()


# ----------------------------------------------------------------------------------- filters
def filters(ui: UI) -> None:
    """'filter points': by predicted action (checkboxes) and by an attribute score's range."""
    ctl, m = ui.ctl, ui.ctl.state.map
    active = m.filter_actions is not None or m.filter_range is not None
    changed, on = imgui.checkbox("filter points", ui.show_filter or active)
    record(ui, "filter_toggle")
    tip("filtered-out points are dimmed and can be neither clicked nor selected")
    if changed:
        ui.show_filter = on
        if not on:
            ctl.selection.clear_filters()
    if not (ui.show_filter or active):
        return
    mm = ctl.map_motion
    if mm is None or mm.n != (0 if ctl.map is None else len(ctl.map.w)):
        dim("the motions of the map are being measured")
        return
    _action_filter(ui, mm)
    _range_filter(ui, mm)


def _action_filter(ui: UI, mm) -> None:
    ctl, m = ui.ctl, ui.ctl.state.map
    if not mm.has_actions:
        dim(f"no predicted actions: {mm.note or 'no classifier'}")
        return
    counts = np.bincount(np.asarray(mm.pred), minlength=len(mm.actions))
    right = imgui.get_cursor_screen_pos().x + imgui.get_content_region_avail().x
    for k, a in enumerate(i for i in np.argsort(-counts, kind="stable") if counts[i] > 0):
        name = mm.actions[int(a)]
        label = f"{name} ({int(counts[a])})"
        if k:
            imgui.same_line()
            if imgui.get_cursor_screen_pos().x + imgui.calc_text_size(label).x + ui.font_px * 2 > right:
                imgui.new_line()
        kept = m.filter_actions is None or name in m.filter_actions
        if imgui.checkbox(f"{label}##fa", kept)[0]:
            ctl.selection.toggle_action(name)
        record(ui, f"filter_action_{name}")


def _range_filter(ui: UI, mm) -> None:
    ctl, m = ui.ctl, ui.ctl.state.map
    names = list(mm.scores)
    if not names:
        dim("no attribute scores for this model")
        return
    attr = m.filter_attribute if m.filter_attribute in names else (
        m.colour_attribute if m.colour_attribute in names else names[0])
    s = np.asarray(mm.scores[attr], np.float64)
    lo, hi = float(np.nanmin(s)), float(np.nanmax(s))
    changed, on = imgui.checkbox("score in##fr", m.filter_range is not None)
    record(ui, "filter_range_on")
    if changed:
        ctl.selection.set_filter(attribute=attr if on else None, rng=[lo, hi] if on else None)
    imgui.same_line()
    imgui.set_next_item_width(ui.font_px * 7)
    if imgui.begin_combo("##fattr", attr):
        for a in names:
            if imgui.selectable(a, a == attr)[0] and a != attr:  # that score, its whole range to start
                sa = np.asarray(mm.scores[a], np.float64)
                ctl.selection.set_filter(attribute=a, rng=[float(np.nanmin(sa)), float(np.nanmax(sa))])
        imgui.end_combo()
    if m.filter_range is None:
        return
    r0, r1 = m.filter_range
    imgui.set_next_item_width(-1)
    changed, a, b = imgui.drag_float_range2("##frange", float(r0), float(r1), max(hi - lo, 1e-6) / 300, lo, hi, "%.3g")
    record(ui, "filter_range")
    if changed:
        ctl.selection.set_filter(rng=[min(a, b), max(a, b)])
