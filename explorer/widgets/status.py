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


ERRORS_SHOWN = 50  # the newest errors listed in the popup; older ones are counted


def _errors(ui: UI) -> None:
    """The error popup: centred, never larger than the window; the messages wrap and scroll in a child
    region above the OK button, which stays on screen."""
    ctl = ui.ctl
    if ctl.errors and not imgui.is_popup_open("Error"):
        imgui.open_popup("Error")
    disp = imgui.get_io().display_size
    margin = ui.font_px * 1.5
    width = max(ui.font_px * 8, min(ui.font_px * 32, disp.x - 2 * margin))
    max_h = max(ui.font_px * 6, disp.y - 2 * margin)
    imgui.set_next_window_pos(imgui.ImVec2(disp.x / 2, disp.y / 2), imgui.Cond_.always, imgui.ImVec2(0.5, 0.5))
    imgui.set_next_window_size(imgui.ImVec2(width, 0))
    imgui.set_next_window_size_constraints(imgui.ImVec2(width, 0), imgui.ImVec2(width, max_h))
    opened, _ = imgui.begin_popup_modal("Error", None, imgui.WindowFlags_.always_auto_resize)
    if not opened:
        ui.rects.pop("error_popup", None)
        ui.rects.pop("error_text", None)
        return
    st = imgui.get_style()
    shown = ctl.errors[-ERRORS_SHOWN:]
    older = len(ctl.errors) - len(shown)
    wrap = imgui.get_content_region_avail().x - st.scrollbar_size
    text_h = sum(imgui.calc_text_size(e, wrap_width=wrap).y + st.item_spacing.y for e in shown)
    chrome = imgui.get_frame_height() + 2 * st.window_padding.y  # title bar and padding
    footer = imgui.get_frame_height() + 2 * st.item_spacing.y + (imgui.get_text_line_height() if older else 0)
    child_h = max(imgui.get_text_line_height(), min(text_h + st.item_spacing.y, max_h - chrome - footer))
    imgui.begin_child("error_text", imgui.ImVec2(0, child_h))
    for e in shown:
        imgui.text_wrapped(e)
    imgui.end_child()
    record(ui, "error_text")
    if older:
        imgui.text_disabled(f"({older} earlier error{'s' if older > 1 else ''} not listed)")
    ok = imgui.button("OK", imgui.ImVec2(ui.font_px * 6, 0))
    record(ui, "error_ok")
    pos, size = imgui.get_window_pos(), imgui.get_window_size()
    ui.rects["error_popup"] = (pos.x, pos.y, pos.x + size.x, pos.y + size.y)
    if ok or imgui.is_key_pressed(imgui.Key.enter):
        ctl.errors.clear()
        imgui.close_current_popup()
    imgui.end_popup()
