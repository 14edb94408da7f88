"""Edit: one slider per semantic direction (a step along it - an SVM normal, mean gradient or
orthogonalised normal in W, or a W+ path direction - on a chosen range of W+ slots), the shown motion's live attribute score, the selected direction's response curve
(score vs step, computed in the worker) and diagnostics (validation accuracy, cosine matrix).
Without a directions file for the checkpoint: a button that computes them in the background."""

from __future__ import annotations

import numpy as np
from imgui_bundle import imgui

from ..params import DIRECTIONS_N
from .common import UI, dim, dim_wrapped, record, tip

SHORT = {
    "gradual_right_arm_lift": "R arm lift", "right_elbow_angle": "R elbow angle",
    "right_wrist_verticality": "R wrist vertical", "body_verticality": "body vertical",
    "root_speed": "speed", "turning_rate": "turning", "jump_height": "jump height", "airtime": "airtime",
    "crouch_depth": "crouch", "hand_height": "hand height", "foot_contact_ratio": "foot contact",
    "left_right_asymmetry": "L/R asymmetry",
}


NEUTRAL, POSITIVE, NEGATIVE = (np.array(c) for c in ((0.22, 0.24, 0.28), (0.95, 0.28, 0.25), (0.25, 0.5, 0.95)))


VARIANTS = {".ortho": " (orth)", ".grad": " (grad)", ".path": " (path)"}   # orthogonalised, mean gradient, W+ path


KIND_TITLES = {"svm": "SVM normal in W", "gradient": "mean-gradient direction in W",
               "path": "W+ path direction", "ortho": "SVM normal in W, orthogonalised"}


def step_tooltip(kind: str, radius: float) -> str:
    """The step slider's tooltip for a direction of ``kind`` (``explorer.edits.direction_kind``)."""
    what = {
        "svm": "step along the unit SVM normal in W (the attribute's fitted linear boundary)",
        "gradient": "step along the mean-gradient direction in W (unit; the attribute's gradient averaged over samples)",
        "path": "step along the W+ path direction: one vector per synthesis slot, a step moving each slot by "
                "about that much on average (optimised so that every step raises the score)",
        "ortho": "step along the SVM normal in W orthogonalised against the other directions (unit)",
    }.get(kind, "step along the direction")
    reach = ("the radius it was optimised for" if kind == "path"
             else "twice the fitted boundary distance")
    return f"{what}. ±{radius:.2f} = {reach}. Ctrl+click to type; right-click: 0"


def short_name(name: str) -> str:
    base, tag = name, ""
    for suffix, label in VARIANTS.items():
        if name.endswith(suffix):
            base, tag = name[:-len(suffix)], label
    return SHORT.get(base, base.replace("_", " ")) + tag


def _progress(ui: UI, kind: str) -> bool:
    prog = ui.ctl.worker.progress.get(kind) if ui.ctl.worker is not None else None
    if prog is None:
        return False
    imgui.progress_bar(prog[0], imgui.ImVec2(-1, 0), prog[1][:48] or "working")
    return True


def _no_directions(ui: UI) -> None:
    ctl = ui.ctl
    imgui.text_wrapped(ctl.edits.directions_note or "no directions are loaded")
    if ctl.edits.directions_pending:
        if not _progress(ui, "directions"):
            dim("computing directions ...")
        return
    dim_wrapped("Fit one linear-SVM direction per attribute in W (written beside the checkpoint).")
    imgui.set_next_item_width(ui.font_px * 6)
    _, n = imgui.input_int("samples N", ctl.edits.directions_n, *DIRECTIONS_N.step)
    ctl.edits.directions_n = DIRECTIONS_N.clamp(n)
    if imgui.button("Compute directions"):
        ctl.edits.compute_directions()
    record(ui, "compute_directions")
    tip("Runs in the background: samples N latents, scores every attribute, fits the SVMs.")


def _sliders(ui: UI, d) -> None:
    ctl, ed = ui.ctl, ui.ctl.state.edit
    flags = imgui.TableFlags_.sizing_stretch_prop | imgui.TableFlags_.row_bg
    if not imgui.begin_table("directions", 3, flags):
        return
    imgui.table_setup_column("direction", imgui.TableColumnFlags_.width_fixed, ui.font_px * 7.2)
    imgui.table_setup_column("step", imgui.TableColumnFlags_.width_stretch)
    imgui.table_setup_column("score", imgui.TableColumnFlags_.width_fixed, ui.font_px * 3.2)
    for name in d.names:
        imgui.table_next_row()
        imgui.table_next_column()
        imgui.align_text_to_frame_padding()
        if imgui.selectable(f"{short_name(name)}##sel{name}", ed.selected == name)[0]:
            ctl.edits.select_direction(name)
        kind = d.kinds.get(name, "svm")
        tip(f"{name} ({KIND_TITLES.get(kind, kind)}): validation accuracy {d.val_accuracy[name]:.2f}; "
            "click to plot its response curve")
        imgui.table_next_column()
        step = float(ed.steps.get(name, 0.0))
        r = max(ctl.edits.direction_radius(name), abs(step))  # a typed-in step beyond ±r stays visible
        imgui.set_next_item_width(-1)
        changed, v = imgui.slider_float(f"##step{name}", step, -r, r, "%+.2f")
        record(ui, f"edit_{name}")
        tip(step_tooltip(kind, r))
        if changed:
            ctl.edits.set_step(name, v)
        if imgui.is_item_clicked(imgui.MouseButton_.right):
            ctl.edits.set_step(name, 0.0)
        imgui.table_next_column()
        sc = ctl.edits.live_score(name)
        imgui.align_text_to_frame_padding()
        imgui.text("—" if sc is None else f"{sc:.2f}")
        tip(f"live {d.attrs[name]} of the shown motion")
    imgui.end_table()


def _curve(ui: UI, d) -> None:
    ctl, ed = ui.ctl, ui.ctl.state.edit
    name = ed.selected
    if name not in d.names:
        return
    r = ctl.edits.direction_radius(name)
    imgui.text(f"{short_name(name)}: score vs step")
    sug = d.suggested_slots.get(name)
    if sug is not None and list(ctl.state.edit.slots or []) != list(sug):
        imgui.same_line()
        if imgui.small_button(f"use slots {sug[0]}..{sug[1]}"):
            ctl.edits.set_slots(*sug)
        record(ui, "edit_suggested_slots")
        tip("The W+ slot range on which this direction edits most cleanly (chosen by `modi directions --check`).")
    cv = ctl.edits.curve
    h = ui.font_px * 4.2
    if cv is None or cv.name != name:
        imgui.dummy(imgui.ImVec2(-1, h))
        a = imgui.get_item_rect_min()
        imgui.get_window_draw_list().add_text(imgui.ImVec2(a.x + 6, a.y + h / 2 - ui.font_px / 2), 0xFF999999,
                                              "computing the response curve ...")
        return
    s = np.asarray(cv.scores, np.float32)
    lo, hi = float(s.min()), float(s.max())
    pad = max(hi - lo, 1e-6) * 0.15
    imgui.plot_lines("##curve", s, 0, None, lo - pad, hi + pad, imgui.ImVec2(-1, h))
    record(ui, "edit_curve")
    x0, y0 = imgui.get_item_rect_min().x, imgui.get_item_rect_min().y
    x1, y1 = imgui.get_item_rect_max().x, imgui.get_item_rect_max().y
    dl = imgui.get_window_draw_list()
    fp = imgui.get_style().frame_padding
    step = float(ed.steps.get(name, 0.0))
    u = (step + r) / (2 * r) if r > 0 else 0.5
    x = x0 + fp.x + float(np.clip(u, 0, 1)) * (x1 - x0 - 2 * fp.x)
    dl.add_line(imgui.ImVec2(x, y0 + 2), imgui.ImVec2(x, y1 - 2), 0xFF40C0FF, 1.5)  # the current step
    sc = ctl.edits.live_score(name)
    if sc is not None and hi + pad > lo - pad:
        v = (sc - (lo - pad)) / (hi - lo + 2 * pad)
        y = y1 - fp.y - float(np.clip(v, 0, 1)) * (y1 - y0 - 2 * fp.y)
        dl.add_circle_filled(imgui.ImVec2(x, y), 3.5, 0xFF40C0FF)
    if imgui.is_item_hovered():
        k = int(np.clip(round((imgui.get_io().mouse_pos.x - x0) / max(x1 - x0, 1) * (len(s) - 1)), 0, len(s) - 1))
        imgui.set_tooltip(f"step {cv.alphas[k]:+.2f}: {cv.attr} {s[k]:.3f}\n"
                          f"(slots {cv.slots[0]}..{cv.slots[1]}, the other edits kept)")
    dim(f"{-r:+.2f}      step      {r:+.2f}   ·   {cv.attr} {lo:.2f} .. {hi:.2f}")


def _diagnostics(ui: UI, d) -> None:
    want = ui.header_open.pop("diagnostics", None)
    if want is not None:
        imgui.set_next_item_open(bool(want), imgui.Cond_.always)
    if not imgui.tree_node("diagnostics"):
        return
    flags = imgui.TableFlags_.sizing_stretch_prop | imgui.TableFlags_.row_bg | imgui.TableFlags_.borders_inner_v
    if imgui.begin_table("dir_acc", 4, flags):
        for h in ("#  direction", "val acc", "rest", "n"):
            imgui.table_setup_column(h)
        imgui.table_headers_row()
        for i, name in enumerate(d.names):
            imgui.table_next_row()
            imgui.table_next_column()
            imgui.text(f"{i:<2d} {short_name(name)}")
            for v, fmt in ((d.val_accuracy[name], "{:.2f}"), (d.remaining_accuracy[name], "{:.2f}"),
                           (d.n_train[name], "{}")):
                imgui.table_next_column()
                imgui.text("—" if isinstance(v, float) and not np.isfinite(v) else fmt.format(v))
        imgui.end_table()
    dim_wrapped("val acc: held-out extreme samples; rest: the middle samples, split at the score midpoint")
    _cosine(ui, d)
    imgui.tree_pop()


def _cosine(ui: UI, d) -> None:
    """The cosine similarity matrix as coloured cells (red +1, blue −1); hover for the value."""
    k = len(d.names)
    if k == 0:
        return
    imgui.text("cosine similarity between directions")
    avail = imgui.get_content_region_avail().x - ui.font_px * 1.6
    cell = float(np.clip(avail / k, 6.0, ui.font_px * 1.4))
    p = imgui.get_cursor_screen_pos()
    ox, oy = p.x + ui.font_px * 1.6, p.y + ui.font_px * 1.1
    dl = imgui.get_window_draw_list()
    for i in range(k):
        dl.add_text(imgui.ImVec2(ox + i * cell + cell / 2 - ui.font_px * 0.3, p.y), 0xFFBBBBBB, str(i)[-1])
        dl.add_text(imgui.ImVec2(p.x, oy + i * cell + cell / 2 - ui.font_px / 2), 0xFFBBBBBB, str(i))
        for j in range(k):
            c = float(d.cosine[i, j])
            a = min(abs(c), 1.0)
            end = POSITIVE if c >= 0 else NEGATIVE
            col = NEUTRAL + a * (end - NEUTRAL)
            u32 = imgui.color_convert_float4_to_u32(imgui.ImVec4(*(float(v) for v in col), 1.0))
            dl.add_rect_filled(imgui.ImVec2(ox + j * cell, oy + i * cell),
                               imgui.ImVec2(ox + (j + 1) * cell - 1, oy + (i + 1) * cell - 1), u32)
    imgui.invisible_button("cosine", imgui.ImVec2(ox - p.x + k * cell, oy - p.y + k * cell))
    record(ui, "edit_cosine")
    if imgui.is_item_hovered():
        mp = imgui.get_io().mouse_pos
        i, j = int((mp.y - oy) // cell), int((mp.x - ox) // cell)
        if 0 <= i < k and 0 <= j < k:
            imgui.set_tooltip(f"{d.names[i]} · {d.names[j]}: cos {d.cosine[i, j]:+.3f}")


def draw(ui: UI) -> None:
    ctl = ui.ctl
    d = ctl.edits.directions
    if ctl.model_info is None:
        dim("no checkpoint loaded")
        return
    if d is None:
        _no_directions(ui)
        return
    if d.note:
        dim_wrapped(d.note)
    n = ctl.n_latent
    lo, hi = ctl.state.edit.slots or (0, n - 1)
    imgui.set_next_item_width(ui.font_px * 9)
    changed, lo, hi = imgui.drag_int_range2("W+ slots", int(lo), int(hi), 0.1, 0, n - 1, "from %d", "to %d")
    record(ui, "edit_slots")
    tip("Edit only these W+ slots (0 = coarsest: trajectory, tempo; the last = finest: style).")
    if changed:
        ctl.edits.set_slots(lo, hi)
    imgui.same_line()
    if imgui.small_button("all##slots"):
        ctl.edits.set_slots(0, n - 1)
    imgui.same_line()
    if imgui.small_button("reset steps"):
        ctl.edits.reset_steps()
    _sliders(ui, d)
    _curve(ui, d)
    _diagnostics(ui, d)
    if not ctl.edits.directions_pending:
        if imgui.small_button("recompute directions"):
            ctl.edits.compute_directions()
        tip(f"Fit them again from N = {ctl.edits.directions_n} samples (background).")
    else:
        _progress(ui, "directions")
