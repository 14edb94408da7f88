"""Status line (busy indicator, progress, last message, fps) and the error popup."""

from __future__ import annotations

import time

from imgui_bundle import imgui

from .common import UI, record

SPIN = "|/-\\"


def draw(ui: UI) -> None:
    ctl = ui.ctl
    prog = dict(ctl.worker.progress) if ctl.worker is not None else {}
    if ctl.busy:
        imgui.text_colored(imgui.ImVec4(1, 0.8, 0.3, 1), f"[{SPIN[int(time.monotonic() * 8) % 4]}] busy")
    else:
        imgui.text_disabled("[ ] idle")
    imgui.same_line()
    parts = [f"{k}: {m} {f * 100:.0f}%" for k, (f, m) in prog.items() if m]
    msg = " · ".join(parts) if parts else ctl.status
    right = f"{ui.fps:4.0f} fps · H: help"
    room = imgui.get_content_region_avail().x - imgui.calc_text_size(right).x - ui.font_px
    while msg and imgui.calc_text_size(msg).x > room:
        msg = msg[: max(0, len(msg) - 8)] + "…" if len(msg) > 9 else ""
    color = imgui.ImVec4(1, 0.45, 0.4, 1) if msg.startswith("error:") else imgui.ImVec4(0.9, 0.9, 0.9, 1)
    imgui.text_colored(color, msg)
    imgui.same_line(imgui.get_window_width() - imgui.calc_text_size(right).x - ui.font_px * 0.6)
    imgui.text_disabled(right)
    _errors(ui)


def _errors(ui: UI) -> None:
    ctl = ui.ctl
    if ctl.errors and not imgui.is_popup_open("Error"):
        imgui.open_popup("Error")
    imgui.set_next_window_size(imgui.ImVec2(ui.font_px * 32, 0))
    opened, _ = imgui.begin_popup_modal("Error", None, imgui.WindowFlags_.always_auto_resize)
    if opened:
        for e in ctl.errors[-6:]:
            imgui.text_wrapped(e)
        ok = imgui.button("OK", imgui.ImVec2(ui.font_px * 6, 0))
        record(ui, "error_ok")
        if ok or imgui.is_key_pressed(imgui.Key.enter):
            ctl.errors.clear()
            imgui.close_current_popup()
        imgui.end_popup()
