"""The imported BVH: which window, original beside / overlaid / hidden, reuse its W+ as the current
latent or as A / B (the file is opened in Files & export or dropped onto the window)."""

from __future__ import annotations

import numpy as np
from imgui_bundle import imgui

from .common import UI, dim, dim_wrapped, record, same_line_if_fits, tip, u32

MODES = (("side_by_side", "side by side"), ("overlay", "overlay"), ("hidden", "hide original"))


def fit_plot(ui: UI, frame_cm: np.ndarray, playhead: float) -> None:
    """The reconstruction's pose error of every frame of the window (cm), the playhead marked."""
    hi = max(float(frame_cm.max()), 1.0)
    imgui.plot_lines("##fit_frames", frame_cm, 0, f"fit per frame: up to {hi:.1f} cm", 0.0, hi * 1.15,
                     imgui.ImVec2(-1, ui.font_px * 2.6))
    record(ui, "import_fit_plot")
    a, b = imgui.get_item_rect_min(), imgui.get_item_rect_max()
    x = a.x + (b.x - a.x) * min(max(playhead, 0.0), len(frame_cm) - 1) / max(len(frame_cm) - 1, 1)
    imgui.get_window_draw_list().add_line(imgui.ImVec2(x, a.y), imgui.ImVec2(x, b.y), u32((1.0, 0.8, 0.2)), 1.5)
    tip("Joint error of the reconstruction at each frame of the window (root-aligned, cm); the line is "
        "the playhead. Peaks show where the model cannot follow the clip.")


def draw(ui: UI) -> None:
    ctl = ui.ctl
    im = ctl.state.imported
    prog = ctl.worker.progress.get("import") if ctl.worker is not None else None
    if prog is not None:
        imgui.progress_bar(prog[0], imgui.ImVec2(-1, 0), prog[1][:48] or "importing")
    elif ctl.imports.pending:
        dim("importing ...")
    if im is None:
        if not ctl.imports.pending:
            dim_wrapped("Open a BVH in Files & export, or drop one onto the window.")
        return
    imgui.text_wrapped(im.label)
    info = ctl.imports.clip_info
    if info is not None:
        last = info.max_start
        if ui.import_start is None:
            ui.import_start = im.window_start
        imgui.begin_disabled(last == 0)
        _, ui.import_start = imgui.slider_int("window start", int(ui.import_start), 0, max(last, 1),
                                              f"frame %d (of {info.n_frames})")
        record(ui, "import_window")
        tip("The 64 frames (30 fps) encoded into W+; applied when you let go.")
        if imgui.is_item_deactivated_after_edit():
            ctl.imports.set_window(min(int(ui.import_start), last))
        elif not imgui.is_item_active() and not ctl.imports.pending:
            ui.import_start = im.window_start  # follow the state (a loaded file, a finished import)
        imgui.end_disabled()
    for i, (mode, name) in enumerate(MODES):
        if i:
            same_line_if_fits(name)
        if imgui.radio_button(name, im.view_mode == mode):
            ctl.imports.set_view(mode)
    tip("The original window beside the reconstruction (ivory), or overlaid on it as cyan sticks drawn on top.")
    showing = ctl.state.latent.w == im.w and ctl.state.view == "single"
    if imgui.small_button("show reconstruction" if not showing else "showing it"):
        ctl.imports.use("current")
    tip("Make the imported W+ the current latent (truncation, edits and crowds apply to it).")
    imgui.same_line()
    if imgui.small_button("= A##imp"):
        ctl.imports.use("A")
    imgui.same_line()
    if imgui.small_button("= B##imp"):
        ctl.imports.use("B")
    imgui.same_line()
    if imgui.small_button("clear##imp"):
        ctl.imports.clear()
    last = ctl.imports.last_result
    if last is not None and last.fit is not None and last.info.path == im.path and last.start == im.window_start:
        f = last.fit
        dim_wrapped(f"fit: {f['pose_cm']:.1f} cm pose, {f['global_cm']:.1f} cm with the path, {f['rot_deg']:.1f} deg "
            f"(by {last.method}; read and encoded in {last.seconds * 1000:.0f} ms)")
        record(ui, "import_fit")
        tip("Mean joint error of the reconstruction against the original window: root-aligned per frame "
            "(the pose), and in world space (pose and trajectory); mean joint-rotation error. The encoder is "
            "fast and approximate; 'optimisation' in Files & export fits closer, taking seconds.")
        frames = f.get("frame_cm")
        if frames is not None and len(frames):
            fit_plot(ui, np.asarray(frames, np.float32), ctl.state.playback.frame)
    if last is not None and last.note:
        dim_wrapped(last.note)
