"""Keyboard shortcuts and the orbit camera, fed from imgui's input state (so whatever imgui wants
- a panel under the mouse, an active text field - never reaches the camera or the shortcuts)."""

from __future__ import annotations

import random

from imgui_bundle import imgui

K = imgui.Key
ORBIT_DEG_PER_PX = 0.35


def handle_keys(app) -> None:
    io, ctl, ui = imgui.get_io(), app.ctl, app.ui
    if io.want_text_input:
        return
    pressed = imgui.is_key_pressed
    if io.key_ctrl:
        if pressed(K.s, False):
            ctl.files.save_state(ui.paths["state"])
        if pressed(K.z, False):
            ctl.pins.undo()
        if pressed(K.y, False):
            ctl.pins.redo()
        if pressed(K.o, False) and ui.browser is None and ui.native_dialog is None:
            from .widgets.browser import open_chooser

            open_chooser(ui, "import")
        return
    if pressed(K.escape, False):
        ui.show_help = False
    if pressed(K.h, False):
        ui.show_help = not ui.show_help
    if io.want_capture_keyboard:
        return
    step = 10 if io.key_shift else 1
    table = {
        K.space: ctl.toggle_play,
        K.left_arrow: lambda: ctl.step_frame(-step),
        K.right_arrow: lambda: ctl.step_frame(step),
        K.comma: lambda: ctl.step_frame(-1),
        K.period: lambda: ctl.step_frame(1),
        K.home: lambda: ctl.set_frame(0),
        K.end: lambda: ctl.set_frame(ctl.n_frames - 1),
        K.left_bracket: lambda: ctl.set_speed(ctl.state.playback.speed / 1.25),
        K.right_bracket: lambda: ctl.set_speed(ctl.state.playback.speed * 1.25),
        K.l: lambda: ctl.set_loop(not ctl.state.playback.loop),
        K.e: lambda: ctl.set_continuous(not ctl.state.playback.continuous),
        K.f: ctl.camera.frame,
        K.c: ctl.camera.toggle_follow,
        K.r: ctl.camera.reset,
        K._1: lambda: ctl.set_view("single"),
        K._2: lambda: ctl.set_view("interp"),
        K._3: lambda: ctl.set_view("mix"),
        K._4: lambda: ctl.set_view("psi_strip"),
        K._5: lambda: ctl.set_view("compare"),
        K.a: lambda: ctl.set_endpoint("A"),
        K.b: lambda: ctl.set_endpoint("B"),
        K.g: lambda: ctl.set_seed(random.randrange(1 << 31)),
        K.n: ctl.next_in_cluster,
        K.p: lambda: ui.requests.add("screenshot"),
    }
    repeat = (K.left_arrow, K.right_arrow, K.comma, K.period)
    for key, fn in table.items():
        if pressed(key, key in repeat):
            fn()


def handle_camera(app, view) -> None:
    """Left drag orbit, right drag / Shift+left drag pan, wheel zoom - inside the 3D view only."""
    io, ctl = imgui.get_io(), app.ctl
    x0, y0, x1, y1 = view
    mx, my = io.mouse_pos.x, io.mouse_pos.y
    inside = x0 <= mx < x1 and y0 <= my < y1
    st = app.__dict__.setdefault("_drag", {"on": False})
    if io.want_capture_mouse and not st["on"]:
        return
    left, right = imgui.is_mouse_down(0), imgui.is_mouse_down(1)
    if (left or right) and not st["on"] and inside and not io.want_capture_mouse:
        st["on"] = True
    if not (left or right):
        st["on"] = False
    dx, dy = io.mouse_delta.x, io.mouse_delta.y
    if st["on"] and (dx or dy):
        h = max(y1 - y0, 1.0)
        if right or (left and io.key_shift):
            ctl.camera.pan(dx / h, dy / h)
        elif left:
            ctl.camera.orbit(-dx * ORBIT_DEG_PER_PX, dy * ORBIT_DEG_PER_PX)
    if inside and io.mouse_wheel and not io.want_capture_mouse:
        ctl.camera.zoom(io.mouse_wheel)
