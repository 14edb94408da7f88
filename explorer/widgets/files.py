"""Checkpoint, BVH import, state save/load, BVH / video / screenshot export: paths typed in or chosen
with the "..." file dialog (which acts at once: choosing a BVH imports it, a save name saves)."""

from __future__ import annotations

from imgui_bundle import imgui

from ..params import OPT_STEPS, VIDEO_FRAMES, VIDEO_SIZE
from ..requests import IMPORT_METHODS
from .browser import browse_button
from .common import UI, dim, record, tip


def _path(ui: UI, key: str, label: str, browse: str | None = None) -> None:
    """A path field, its "..." chooser (``browse``: the chooser's purpose, default ``key``), then
    the caller's button on the same line."""
    imgui.set_next_item_width(-ui.font_px * 7.5)
    _, ui.paths[key] = imgui.input_text(f"##{key}", ui.paths[key])
    imgui.same_line()
    browse_button(ui, browse or key)
    imgui.same_line()


def draw(ui: UI) -> None:
    ctl = ui.ctl
    info = ctl.model_info
    dim(f"checkpoint: {info.path} ({info.hash}, it {info.iteration})" if info else "no checkpoint loaded")
    _path(ui, "ckpt", "checkpoint")
    if imgui.button("Load ckpt"):
        ctl.load_checkpoint(ui.paths["ckpt"])
    imgui.separator_text("import BVH")
    _path(ui, "import", "bvh")
    if imgui.button("Open"):
        ctl.imports.import_bvh(ui.paths["import"])
        ui.header_open["Imported BVH"] = True
    record(ui, "import_open")
    tip("Read a BVH (joints matched to the model by name, resampled to 30 fps), encode 64 frames into W+ "
        "and show the reconstruction beside the original. \"...\" (Ctrl+O) opens a file dialog; you can "
        "also drop a .bvh onto the window.")
    imgui.set_next_item_width(-ui.font_px * 7.5)
    changed, path = imgui.input_text_with_hint("##encoder", "auto (beside the checkpoint, assets/)",
                                               ctl.imports.encoder_path)
    if changed:
        ctl.imports.set_options(encoder=path)
    imgui.same_line()
    browse_button(ui, "encoder")
    imgui.same_line()
    imgui.text("encoder")
    tip("Encoder checkpoint (modi train-encoder). Empty: encoder.safetensors beside the checkpoint, "
        "$MODI_ENCODER or assets/encoder.safetensors; without one, optimisation-based inversion.")
    imgui.set_next_item_width(ui.font_px * 7)
    changed, i = imgui.combo("inversion", IMPORT_METHODS.index(ctl.imports.method), list(IMPORT_METHODS))
    if changed:
        ctl.imports.set_options(method=IMPORT_METHODS[i])
    tip("encoder: its W+ for the window, refined by two joint steps (modi.encode_window, about 0.25 s); "
        "optimisation: Adam on W+ from the mean latent; auto: the encoder when one fits the checkpoint")
    if ctl.imports.method != "encoder":
        imgui.same_line()
        imgui.set_next_item_width(ui.font_px * 5)
        changed, steps = imgui.input_int("steps", ctl.imports.opt_steps, *OPT_STEPS.step)
        if changed:
            ctl.imports.set_options(steps=steps)
        tip("Adam steps of the optimisation-based inversion")
    imgui.separator_text("state")
    _path(ui, "state", "state")
    if imgui.button("Save"):
        ctl.files.save_state(ui.paths["state"])
    tip("Save everything on screen as JSON (Ctrl+S); \"...\" chooses where. "
        "modi-explorer --headless --state FILE renders it.")
    imgui.same_line()
    if imgui.button("Load"):
        ctl.files.load_state(ui.paths["state"])
    imgui.same_line()
    browse_button(ui, "state_load")
    imgui.separator_text("export")
    _path(ui, "bvh", "bvh")
    if imgui.button("BVH"):
        ctl.files.export_bvh(ui.paths["bvh"], 0)
    tip("The shown motion (crowd: agent 0; an imported clip: its reconstruction, with edits) as BVH at 30 fps.")
    _path(ui, "video", "video")
    if imgui.button("Video"):
        ctl.files.export_video(ui.paths["video"], ui.video_frames, VIDEO_SIZE)
    tip("mp4 1280x720 rendered by a headless child process from the current state.")
    imgui.set_next_item_width(ui.font_px * 6)
    _, frames = imgui.input_int("video frames", ui.video_frames, *VIDEO_FRAMES.step)
    ui.video_frames = VIDEO_FRAMES.clamp(frames)
    _path(ui, "screenshot", "png")
    if imgui.button("PNG"):
        ui.requests.add("screenshot")
    tip("Screenshot of the whole window (P).")
