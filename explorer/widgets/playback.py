"""Timeline: play/pause, step, scrub, speed, endless, loop (time-based playback at 30 fps)."""

from __future__ import annotations

from imgui_bundle import imgui

from ..params import SPEED
from ..scene_build import FPS
from .common import UI, record, tip


def draw(ui: UI) -> None:
    ctl, p = ui.ctl, ui.ctl.state.playback
    n = ctl.n_frames
    p0 = imgui.get_window_pos()
    ui.rects["timeline_window"] = (p0.x, p0.y, p0.x + imgui.get_window_width(), p0.y + imgui.get_window_height())
    if imgui.button("|<"):
        ctl.set_frame(0)
    tip("first frame (Home)")
    imgui.same_line()
    if imgui.button("<"):
        ctl.step_frame(-1)
    tip("previous frame (Left; Shift: 10)")
    imgui.same_line()
    if imgui.button("Pause" if p.playing else "Play ", imgui.ImVec2(ui.font_px * 3.6, 0)):
        ctl.toggle_play()
    record(ui, "play_button")
    tip("play / pause (Space)")
    imgui.same_line()
    if imgui.button(">"):
        ctl.step_frame(1)
    tip("next frame (Right; Shift: 10)")
    imgui.same_line()
    if imgui.button(">|"):
        ctl.set_frame(n - 1)
    tip("last frame (End)")
    imgui.same_line()
    avail = imgui.get_content_region_avail().x
    imgui.set_next_item_width(max(avail - ui.font_px * 22, ui.font_px * 8) if ui.wide_timeline else -1)
    changed, f = imgui.slider_int("##timeline", int(p.frame), 0, n - 1, f"frame %d / {n - 1}")
    record(ui, "timeline")
    if changed:
        ctl.scrub(f)
    if ui.wide_timeline:
        imgui.same_line()
    imgui.set_next_item_width(ui.font_px * 7)
    changed, s = imgui.slider_float("speed", p.speed, *SPEED.slider, "%.2fx")
    if changed:
        ctl.set_speed(s)
    tip("playback speed ([ and ])")
    imgui.same_line()
    changed, endless = imgui.checkbox("endless", p.continuous)
    if changed:
        ctl.set_continuous(endless)
    tip("continuous playback: every character moves on past its 64 frames (the next frames are predicted\n"
        "from the last ones); off: the 64-frame window loops or plays once")
    imgui.same_line()
    changed, loop = imgui.checkbox("loop", p.loop)
    if changed:
        ctl.set_loop(loop)
    tip("with endless off: loop the window (else play it once)")
    imgui.same_line()
    imgui.text(f"{p.frame / FPS:5.2f} s")
