"""Compare & plot: pin motions and show them side by side on one timeline (view 'compare'), and the
plot over time (implot) of per-frame quantities of what is shown, one curve per character in its
colour, the playhead a vertical line; a click or drag on a plot moves the playhead there."""

from __future__ import annotations

import numpy as np
from imgui_bundle import imgui, implot

from ..curves_over_time import ATTR, QUANTITIES, quantity_names
from ..scene_build import character_colors
from .common import UI, dim, record, rgb, same_line_if_fits, tip

NAMES = {"joint_speed": "joint speed", "root_speed": "root speed", "foot_height": "foot heights"}
PLAYHEAD = (1.0, 0.85, 0.3)


# ---------------------------------------------------------------------------------- the panel
def draw(ui: UI) -> None:
    _pin_buttons(ui)
    _pinned_list(ui)
    imgui.separator()
    _plot_choices(ui)


def _pin_buttons(ui: UI) -> None:
    ctl, st = ui.ctl, ui.ctl.state
    if imgui.button("Pin for compare"):
        ctl.compare.pin_current()
    record(ui, "compare_pin")
    tip("Pin the current motion: the compare view shows it beside the current one.")
    imgui.same_line()
    it = st.interp
    imgui.begin_disabled(it.a is None and it.b is None)
    if imgui.button("Pin A and B"):
        ctl.compare.pin_endpoints()
    record(ui, "compare_pin_ab")
    imgui.end_disabled()
    changed, on = imgui.checkbox("compare view (5)", st.view == "compare")
    record(ui, "compare_view")
    tip("The current motion beside every pinned one, sharing one playhead.")
    if changed:
        ctl.compare.show() if on else ctl.set_view("single")
    if st.compare.pinned:
        same_line_if_fits("clear")
        if imgui.small_button("clear"):
            ctl.compare.clear()


def _colour_of_pin(ui: UI, k: int):
    """The colour pinned latent k (1-based) wears in the compare view (None when it is not shown)."""
    m = ui.ctl.motion
    if m is None or f"pin {k}" not in m.roles:
        return None
    return character_colors(ui.ctl.state, m)[m.roles.index(f"pin {k}")]


def _pinned_list(ui: UI) -> None:
    ctl = ui.ctl
    pinned = ctl.state.compare.pinned
    if not pinned:
        dim("Nothing pinned yet.")
        return
    for k, lat in enumerate(list(pinned), 1):
        if imgui.small_button(f"x##unpin{k}"):
            ctl.compare.unpin(k - 1)
        record(ui, f"compare_unpin_{k}")
        imgui.same_line()
        col = _colour_of_pin(ui, k)
        text = f"{k} · {lat.label}"
        imgui.text_colored(rgb(col), text) if col is not None else imgui.text(text)


def _plot_choices(ui: UI) -> None:
    ctl, p = ui.ctl, ui.ctl.state.plot
    changed, on = imgui.checkbox("plot over time", p.open)
    record(ui, "plot_open")
    if changed:
        ctl.compare.set_plot_open(on)
    for i, q in enumerate(QUANTITIES):
        if i:
            same_line_if_fits(NAMES[q])
        if imgui.checkbox(NAMES[q], q in p.quantities)[0]:
            ctl.compare.toggle_quantity(q)
        record(ui, f"plot_q_{q}")
    _joint_combo(ui)
    _score_choices(ui)


def _joint_combo(ui: UI) -> None:
    ctl = ui.ctl
    sk = ctl.skeleton
    if sk is None:
        return
    names = list(sk.names)
    shown = ctl.compare.joint_name()
    imgui.set_next_item_width(ui.font_px * 9)
    changed, i = imgui.combo("joint (speed)", names.index(shown) if shown in names else 0, names)
    if changed:
        ctl.compare.set_joint(names[i])


def _score_choices(ui: UI) -> None:
    ctl, p = ui.ctl, ui.ctl.state.plot
    scores = [q for q in quantity_names() if q.startswith(ATTR)]
    for q in [q for q in p.quantities if q.startswith(ATTR)]:
        if imgui.checkbox(q[len(ATTR):], True)[0]:
            ctl.compare.toggle_quantity(q)
    imgui.set_next_item_width(ui.font_px * 12)
    labels = ["+ attribute score..."] + [q[len(ATTR):] for q in scores]
    changed, i = imgui.combo("##plot_score", 0, labels)
    tip("Attribute scores over time: each frame scores the 16 frames around it (a sliding window).")
    if changed and i > 0 and scores[i - 1] not in p.quantities:
        ctl.compare.toggle_quantity(scores[i - 1])


# ---------------------------------------------------------------------------------- the plot window
def plot_height(plot, font_px: float, window_h: float) -> float:
    """Pixels the open plot window takes above the 3D view (0 when closed): room for each quantity."""
    if not plot.open:
        return 0.0
    return float(min(font_px * (2.5 + 6.0 * max(len(plot.quantities), 1)), window_h * 0.5))


def draw_plot(ui: UI, x: float, y: float, w: float, h: float) -> None:
    """The plot window at (x, y) size (w, h) (above the 3D view; opaque: the scene does not draw
    there), when the plot is open."""
    ctl = ui.ctl
    p = ctl.state.plot
    if not p.open:
        ui.plot_scrub = False
        return
    flags = imgui.WindowFlags_.no_move | imgui.WindowFlags_.no_resize | imgui.WindowFlags_.no_collapse
    imgui.set_next_window_pos(imgui.ImVec2(x, y), imgui.Cond_.always)
    imgui.set_next_window_size(imgui.ImVec2(w, h), imgui.Cond_.always)
    _, keep = imgui.begin("Plot over time", True, flags | imgui.WindowFlags_.no_scrollbar)
    if keep is False:
        ctl.compare.set_plot_open(False)
    qs = list(p.quantities)
    series = [ctl.compare.series(q) for q in qs]
    if not qs:
        dim("Choose what to plot in Compare & plot.")
    elif series[0] is not None:
        _legend(series[0])
    axis = ui.font_px * 2.2  # the last plot's frame ticks and label
    room = imgui.get_content_region_avail().y - imgui.get_style().item_spacing.y * (len(qs) - 1) - axis
    each = max(room / max(len(qs), 1), ui.font_px * 3)
    for i, s in enumerate(series):
        last = i == len(qs) - 1
        _one_plot(ui, i, s, each + (axis if last else 0.0), last)
    if not imgui.is_mouse_down(0):
        ui.plot_scrub = False
    imgui.end()


def _legend(s) -> None:
    """One row: each plotted character's colour and name (the plots themselves have no legend)."""
    for c, name in enumerate(s.names):
        if c:
            imgui.same_line()
        side = imgui.get_text_line_height() * 0.8
        imgui.color_button(f"##legend{c}", rgb(s.colors[c]), imgui.ColorEditFlags_.no_tooltip, imgui.ImVec2(side, side))
        imgui.same_line(0, 4)
        imgui.text(name)


def _one_plot(ui: UI, i: int, s, height: float, last: bool) -> None:
    if s is None:
        return
    flags = implot.Flags_.no_box_select | implot.Flags_.no_menus | implot.Flags_.no_legend | implot.Flags_.no_title
    if not implot.begin_plot(f"##plot{i}", imgui.ImVec2(-1, height), flags):
        return
    x_flags = implot.AxisFlags_.lock | (0 if last else implot.AxisFlags_.no_tick_labels)
    implot.setup_axes("frame (30 fps)" if last else "", s.unit, x_flags, implot.AxisFlags_.auto_fit)
    implot.setup_axis_limits(implot.ImAxis_.x1, float(s.lo), float(max(s.hi - 1, s.lo + 1)), implot.Cond_.always)
    _curves(s)
    _playhead(ui, i)
    pos, size = implot.get_plot_pos(), implot.get_plot_size()
    ui.rects[f"plot_{i}"] = (pos.x, pos.y, pos.x + size.x, pos.y + size.y)
    implot.get_plot_draw_list().add_text(imgui.ImVec2(pos.x + 6, pos.y + 2), 0xDDFFFFFF, s.title)
    implot.end_plot()
    if s.note:
        dim(s.note)


def _curves(s) -> None:
    """One line per character and component (the right foot fainter)."""
    for c, name in enumerate(s.names):
        for k in range(s.y.shape[2] if s.y.size else 0):
            spec = implot.Spec(line_color=rgb(s.colors[c], 1.0 if k == 0 else 0.5), line_weight=2.0 if k == 0 else 1.5)
            label = name if k == 0 else f"##{name} {k}"
            implot.plot_line(f"{label}##c{c}k{k}", s.x, np.ascontiguousarray(s.y[c, :, k], np.float64), spec)


def _playhead(ui: UI, i: int) -> None:
    """The playhead as a draggable vertical line; a click or drag anywhere on the plot scrubs."""
    ctl = ui.ctl
    f = float(ctl.state.playback.frame)
    changed, nf, _, _, _ = implot.drag_line_x(1000 + i, f, rgb(PLAYHEAD), 2.0)
    if changed:
        ctl.scrub(nf)
        return
    if implot.is_plot_hovered() and imgui.is_mouse_clicked(0):
        ui.plot_scrub = True
    if ui.plot_scrub and implot.is_plot_hovered() and imgui.is_mouse_down(0):
        ctl.scrub(float(implot.get_plot_mouse_pos().x))
