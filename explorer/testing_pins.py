"""Scripted steps of direct manipulation for ``explorer.testing`` (input through imgui's queue):

    {"drag_joint": "Hand_R", "by_px": [40, -30], "moves": 12, "shot_before": "drag.png", "timeout": 10}
        hover the joint, press, drag by_px in ``moves`` steps (optionally a screenshot before the
        release, and ``shot_ghost`` one of the rough edit just after it), release, run frames until
        the refit is on screen: release -> result time
    {"key_ctrl": "z"}                     Ctrl + a key (undo / redo)
"""

from __future__ import annotations

import time

import numpy as np
from imgui_bundle import imgui

from .manipulation import project

STEPS = ("drag_joint", "key_ctrl")


def joint_on_screen(app, name: str) -> tuple[float, float]:
    """Where joint ``name`` of the main character is drawn (the camera last drawn)."""
    pins, rect = app.ctl.pins, app.ui.rects["view"]
    aspect = (rect[2] - rect[0]) / max(rect[3] - rect[1], 1)
    p = project(pins.pose()[pins.joint_index(name)][None], app.last_camera.view_projection(aspect), rect)[0]
    return float(p[0]), float(p[1])


def drag_joint(runner, name: str, by_px, n: int, shot: str | None, timeout: float,
               ghost_shot: str | None = None) -> dict:
    app, io = runner.app, imgui.get_io()
    ctl = app.ctl
    x, y = joint_on_screen(app, name)
    io.add_mouse_pos_event(x, y)
    app.frame()
    hovered = ctl.pins.hovered
    camera0 = dict(ctl.state.camera or {})
    io.add_mouse_button_event(0, True)
    app.frame()
    started = ctl.pins.drag is not None
    for k in np.linspace(0, 1, int(n) + 1)[1:]:
        io.add_mouse_pos_event(x + k * by_px[0], y + k * by_px[1])
        app.frame()
    target = None if ctl.pins.drag is None else ctl.pins.drag.target.tolist()
    if shot:
        app.shot_path = shot
        app.ui.requests.add("screenshot")
        app.frame()
    last = ctl.pins.last
    io.add_mouse_button_event(0, False)
    t_release = time.perf_counter()
    app.frame()
    ghost = ctl.pins.rough_pose() is not None
    if ghost_shot and ctl.pins.pending:
        app.shot_path = ghost_shot
        app.ui.requests.add("screenshot")
        app.frame()
    while (ctl.pins.pending or ctl.pins.last is last) and time.perf_counter() - t_release < timeout:
        if ctl.errors:
            break
        app.frame()
    shown_ms = (time.perf_counter() - t_release) * 1000  # the frame that applied the result has drawn it
    res = ctl.pins.last
    out = {"joint": name, "hovered": None if hovered is None else ctl.skeleton.names[hovered],
           "drag_started": started, "camera_unchanged": dict(ctl.state.camera or {}) == camera0,
           "target": target, "ghost_after_release": ghost, "release_to_result_ms": shown_ms,
           "controller_latency_ms": None if ctl.pins.latency_s is None else ctl.pins.latency_s * 1000,
           "pins": len(ctl.state.latent.pins or [])}
    if res is not None and res is not last:
        out.update(errors_cm=res.errors_cm, generator_errors_cm=res.generator_errors_cm,
                   other_change_cm=res.other_change_cm, steps=res.steps, job_s=res.seconds)
    return out


def key_ctrl(runner, name: str) -> None:
    app, io = runner.app, imgui.get_io()
    io.add_key_event(imgui.Key.left_ctrl, True)
    io.add_key_event(imgui.Key.mod_ctrl, True)
    app.frame()
    runner.key(name)
    io.add_key_event(imgui.Key.left_ctrl, False)
    io.add_key_event(imgui.Key.mod_ctrl, False)
    app.frame()


def run_step(runner, s: dict) -> dict:
    if "drag_joint" in s:
        return drag_joint(runner, s["drag_joint"], s.get("by_px", (40, -30)), int(s.get("moves", 12)),
                          s.get("shot_before"), float(s.get("timeout", 10)), s.get("shot_ghost"))
    key_ctrl(runner, s["key_ctrl"])
    return {"pins": len(runner.app.ctl.state.latent.pins or [])}
