"""Scripted map steps (``explorer.testing``): hover, box / lasso selection, a click that waits for
its motion, the gallery; through imgui's input queue like a user, each with its timing.

    {"hover_map_point": 12}                  hover sample 12 ("isolated": the loneliest) until its
                                             tooltip animation is drawn -> hover_to_animation_ms
    {"box_select": [[x0, y0], [x1, y1]]}     Shift+drag a box (map coordinates) -> selected
    {"lasso_select": [[x, y], ...]}          Ctrl+drag through the vertices -> selected
    {"click": "selection_crowd", "until": "motion"}   press a widget, frames until a new motion
                                             is drawn -> click_to_motion_ms
    {"wait": "gallery", "timeout": 30}       until every gallery cell plays its animation
"""

from __future__ import annotations

import itertools
import time

import numpy as np
from imgui_bundle import imgui

STEPS = ("hover_map_point", "box_select", "lasso_select")


def isolated_point(m) -> int:
    """The map sample farthest from its nearest neighbour (unambiguous to hover or click)."""
    _, d = m.nearest(m.coords, 2)
    return int(np.argmax(d[:, 1]))


def hover(runner, i, timeout: float = 10.0) -> dict:
    """Move the mouse onto map sample i; frames until its tooltip animation was drawn."""
    app = runner.app
    i = isolated_point(app.ctl.map) if i == "isolated" else int(i)
    cached = i in app.ctl.previews
    imgui.get_io().add_mouse_pos_event(*runner.map_point_screen(app.ctl.map.coords[i]))
    t0 = time.perf_counter()
    frames = 0
    while True:
        app.ui.preview_drawn = None
        app.frame()
        frames += 1
        hit = app.ctl.state.map.hovered  # (a point lying on top of i is the one hovered)
        if (hit is not None and app.ui.preview_drawn == hit) or time.perf_counter() - t0 > timeout:
            break
    ok = hit is not None and app.ui.preview_drawn == hit
    return {"index": i, "hovered": hit, "was_cached": cached, "drawn": ok, "frames": frames,
            "hover_to_animation_ms": (time.perf_counter() - t0) * 1000 if ok else None}


def _drag_path(runner, pts, modifier, steps_per_edge: int = 6) -> None:
    """Hold ``modifier`` and drag the left button along map points pts (M, 2)."""
    io, app = imgui.get_io(), runner.app
    screen = [runner.map_point_screen(p) for p in pts]
    io.add_key_event(modifier, True)
    io.add_mouse_pos_event(*screen[0])
    app.frame()
    io.add_mouse_button_event(0, True)
    app.frame()
    for a, b in itertools.pairwise(screen):
        for t in np.linspace(0, 1, steps_per_edge + 1)[1:]:
            io.add_mouse_pos_event(a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]))
            app.frame()
    io.add_mouse_button_event(0, False)
    app.frame()
    io.add_key_event(modifier, False)
    app.frame()


def select(runner, kind: str, pts) -> dict:
    t0 = time.perf_counter()
    mod = imgui.Key.mod_shift if kind == "box" else imgui.Key.mod_ctrl
    _drag_path(runner, pts if kind == "box" else list(pts) + [pts[0]], mod)
    sel = runner.app.ctl.state.map.selection or []
    return {"selected": len(sel), "selection": list(sel), "drag_ms": (time.perf_counter() - t0) * 1000}


def click_until_motion(runner, name: str, timeout: float = 10.0) -> dict:
    """Press and release widget ``name``; frames until the motion it asked for is drawn."""
    app = runner.app
    ctl, io = app.ctl, imgui.get_io()
    if name not in app.ui.rects:
        raise KeyError(f"no widget {name!r} on screen (recorded: {sorted(app.ui.rects)})")
    x0, y0, x1, y1 = app.ui.rects[name]
    io.add_mouse_pos_event((x0 + x1) / 2, (y0 + y1) / 2)
    app.frame()
    v0 = ctl._shown_version
    io.add_mouse_button_event(0, True)
    t0 = time.perf_counter()
    app.frame()
    io.add_mouse_button_event(0, False)
    while (ctl._shown_version == v0 or ctl.motion_pending) and time.perf_counter() - t0 < timeout:
        app.frame()
    ms = (time.perf_counter() - t0) * 1000
    return {"click_to_motion_ms": ms, "characters": len(ctl.motion.roles) if ctl.motion is not None else 0}


def gallery_ready(app) -> bool:
    from .previews import GALLERY_MAX

    n = min(len(app.ctl.selection.indices()), GALLERY_MAX)
    return app.ctl.state.map.gallery and n > 0 and app.ui.gallery_drawn == n


def run_step(runner, s: dict) -> dict:
    if "hover_map_point" in s:
        return hover(runner, s["hover_map_point"], float(s.get("timeout", 10)))
    if "box_select" in s:
        return select(runner, "box", s["box_select"])
    return select(runner, "lasso", s["lasso_select"])


def summary(ctl) -> dict:
    """What the report says of the map's selection, filters, gallery and crowd."""
    m, c = ctl.state.map, ctl.state.crowd
    return {"selection": m.selection, "gallery": m.gallery, "filter_actions": m.filter_actions,
            "filter_attribute": m.filter_attribute, "filter_range": m.filter_range, "crowd_members": c.members,
            "preview_seconds": [round(x, 3) for x in ctl.previews.seconds[-20:]]}
