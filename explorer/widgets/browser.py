"""The "..." buttons beside path fields: a native file dialog where the platform has one, else the
built-in browser (``explorer.file_browser.FileBrowser``) as an imgui modal. A chosen path is
written into the field and, for the actions below, acted on at once (Open imports, Save saves)."""

from __future__ import annotations

from pathlib import Path

from imgui_bundle import imgui

from ..file_browser import FileBrowser, NativeDialog, native_dialog_available
from ..params import VIDEO_SIZE
from .common import UI, dim, record, tip

POPUP = "Choose a file"

# purpose -> (mode, extensions, dialog title); the purpose is also the ui.paths key it fills
PURPOSES = {
    "import": ("open", (".bvh",), "Import a BVH"),
    "ckpt": ("open", (".safetensors",), "Open a generator checkpoint"),
    "encoder": ("open", (".safetensors",), "Choose an encoder"),
    "state_load": ("open", (".json",), "Load an explorer state"),
    "state": ("save", (".json",), "Save the explorer state"),
    "bvh": ("save", (".bvh",), "Export the motion as BVH"),
    "video": ("save", (".mp4",), "Export a video"),
    "screenshot": ("save", (".png",), "Save a screenshot"),
}


def browse_button(ui: UI, purpose: str) -> None:
    """A small "..." button that opens the chooser for ``purpose``."""
    if imgui.button(f"...##browse_{purpose}"):
        open_chooser(ui, purpose)
    record(ui, f"browse_{purpose}")
    tip(PURPOSES[purpose][2] + " (file dialog)")


def _start_path(ui: UI, purpose: str) -> Path:
    key = "state" if purpose == "state_load" else purpose
    typed = ui.ctl.imports.encoder_path if purpose == "encoder" else ui.paths.get(key, "")
    return Path(typed).expanduser() if typed else Path.cwd()


def open_chooser(ui: UI, purpose: str) -> None:
    mode, exts, title = PURPOSES[purpose]
    start = _start_path(ui, purpose)
    if native_dialog_available():
        try:
            ui.native_dialog = NativeDialog(purpose, mode, exts, start, title)
            return
        except Exception as exc:  # noqa: BLE001 - no usable backend after all: fall back, say why
            ui.ctl.error(f"native file dialog unavailable ({exc}); using the built-in browser")
    ui.browser = FileBrowser(purpose, mode, exts, cwd=start)
    ui.browser_just_opened = True


def deliver(ui: UI, purpose: str, path: Path) -> None:
    """Put the chosen path where it belongs and run the action it was chosen for."""
    ctl, p = ui.ctl, str(path)
    if purpose == "encoder":
        ctl.imports.set_options(encoder=p)
        return
    ui.paths["state" if purpose == "state_load" else purpose] = p
    if purpose == "import":
        ui.header_open["Imported BVH"] = True
        ctl.imports.import_bvh(p)
    elif purpose == "ckpt":
        ctl.load_checkpoint(p)
    elif purpose == "state_load":
        ctl.files.load_state(p)
    elif purpose == "state":
        ctl.files.save_state(p)
    elif purpose == "bvh":
        ctl.files.export_bvh(p, 0)
    elif purpose == "video":
        ctl.files.export_video(p, ui.video_frames, VIDEO_SIZE)
    elif purpose == "screenshot":
        ui.requests.add("screenshot")


def draw(ui: UI) -> None:
    """Every frame: poll a native dialog, or draw the built-in browser while one is open."""
    if ui.native_dialog is not None:
        done, path = ui.native_dialog.poll()
        if done:
            purpose, ui.native_dialog = ui.native_dialog.purpose, None
            if path is not None:
                deliver(ui, purpose, path)
    if ui.browser is None:
        return
    if ui.browser_just_opened:
        imgui.open_popup(POPUP)
        ui.browser_just_opened = False
    vp = imgui.get_main_viewport()
    imgui.set_next_window_size(imgui.ImVec2(min(vp.size.x * 0.8, ui.font_px * 40),
                                            min(vp.size.y * 0.8, ui.font_px * 30)), imgui.Cond_.appearing)
    imgui.set_next_window_pos(vp.get_center(), imgui.Cond_.appearing, imgui.ImVec2(0.5, 0.5))
    opened, _ = imgui.begin_popup_modal(POPUP, None)
    if not opened:
        ui.browser = None  # closed from outside (Esc)
        return
    chosen = _draw_browser(ui, ui.browser)
    imgui.end_popup()
    if chosen is not None:
        purpose, ui.browser = ui.browser.purpose, None
        deliver(ui, purpose, chosen)


def _draw_browser(ui: UI, fb: FileBrowser) -> Path | None:
    chosen = None
    title = PURPOSES.get(fb.purpose, ("", (), fb.purpose))[2]
    imgui.text(title)
    if imgui.button("Up"):
        fb.up()
    imgui.same_line()
    if imgui.button("Home"):
        fb.go(Path.home())
    imgui.same_line()
    changed, fb.show_hidden = imgui.checkbox("hidden", fb.show_hidden)
    if changed:
        fb.refresh()
    imgui.same_line()
    dim(str(fb.cwd))
    footer = imgui.get_frame_height_with_spacing() * (3 if fb.error else 2)
    imgui.begin_child("entries", imgui.ImVec2(0, -footer), imgui.ChildFlags_.borders)
    for i, e in enumerate(fb.entries):
        label = f"[{e.name}]" if e.is_dir else f"{e.name}    {e.size / 1e6:.1f} MB" if e.size > 1e5 else e.name
        clicked, _ = imgui.selectable(f"{label}##{i}", fb.filename == e.name and not e.is_dir,
                                      imgui.SelectableFlags_.allow_double_click)
        record(ui, f"browser_entry_{e.name}")
        if clicked:
            if imgui.is_mouse_double_clicked(0) or e.is_dir:
                picked = fb.activate(e)
                if picked is not None and fb.mode == "open":
                    chosen = picked
                break  # the listing may have changed
            fb.filename = e.name
    if not fb.entries and not fb.error:
        dim("(no folders or matching files here)")
    imgui.end_child()
    if fb.error:
        imgui.text_colored(imgui.ImVec4(1.0, 0.45, 0.4, 1.0), fb.error)
    imgui.set_next_item_width(-ui.font_px * 10)
    entered, fb.filename = imgui.input_text("##name", fb.filename, imgui.InputTextFlags_.enter_returns_true)
    imgui.same_line()
    if imgui.button("Open" if fb.mode == "open" else "Save") or entered:
        chosen = fb.confirm() or chosen
    record(ui, "browser_ok")
    imgui.same_line()
    if imgui.button("Cancel") or imgui.is_key_pressed(imgui.Key.escape):
        ui.browser = None
        imgui.close_current_popup()
        return None
    if chosen is not None:
        imgui.close_current_popup()
    return chosen
