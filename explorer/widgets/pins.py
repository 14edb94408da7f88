"""Direct manipulation in the window: the mouse on the 3D view (hover, drag, release), what is drawn
over it (the hovered joint, the dragged target and its line, pin markers near the playhead, the
rough edit as a ghost) and the "Pins" panel (undo, redo, clear, the last result)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from imgui_bundle import imgui

from ..manipulation import PICK_PX, drag_target, near_weight, pick, project
from .common import UI, dim_wrapped, record, tip

HOVER = (1.0, 0.85, 0.2)
TARGET = (0.2, 1.0, 0.6)
MARKER = (1.0, 0.35, 0.85)


def _aspect(rect) -> float:
    return (rect[2] - rect[0]) / max(rect[3] - rect[1], 1.0)


def _screen(app, points, rect) -> np.ndarray:
    """World points (N, 3) -> (N, 3) screen x, y, w with the camera last drawn."""
    return project(points, app.last_camera.view_projection(_aspect(rect)), rect)


def handle_mouse(app, rect) -> bool:
    """Hover / drag / release a joint; True while the pins own the left button (no camera orbit)."""
    io, pins = imgui.get_io(), app.ctl.pins
    mouse = (io.mouse_pos.x, io.mouse_pos.y)
    if pins.drag is not None:
        if imgui.is_mouse_down(0):
            pins.move(drag_target(app.last_camera, rect, mouse, pins.drag.anchor))
        else:
            pins.release()
        return True
    pins.hover(None)
    inside = rect[0] <= mouse[0] < rect[2] and rect[1] <= mouse[1] < rect[3]
    orbiting = app.__dict__.get("_drag", {}).get("on", False)
    pressed_elsewhere = imgui.is_any_mouse_down() and not imgui.is_mouse_clicked(0)
    if (getattr(app, "last_camera", None) is None or io.want_capture_mouse or not inside or orbiting
            or pressed_elsewhere or pins.why_not_shown()):
        return False
    movable = set(pins.pinnable())
    skip = [j for j in range(len(app.ctl.skeleton.names)) if j not in movable]
    j = pick(_screen(app, pins.pose(), rect), mouse, PICK_PX * app.content_scale, skip)
    pins.hover(j)
    if j is not None and imgui.is_mouse_clicked(0) and not io.key_shift and not pins.why_not():
        return pins.begin(j)
    return False


def with_rough_ghost(frame, ctl):
    """The SceneFrame with the pending pin's rough edit added as a ghost skeleton."""
    pose = ctl.pins.rough_pose()
    if pose is None:
        return frame
    g = np.asarray(pose, np.float32)[None]
    if frame.ghost is not None:
        g = np.concatenate([np.asarray(frame.ghost, np.float32).reshape(-1, *g.shape[1:]), g])
    return replace(frame, ghost=g)


def draw_overlay(app, dl, rect) -> None:
    """Over the 3D view: pins near the playhead, the hovered joint and its name, the dragged target."""
    ctl = app.ctl
    pins = ctl.pins
    if getattr(app, "last_camera", None) is None or pins.why_not_shown():
        return
    s = max(app.content_scale, 1.0)
    _pin_markers(app, dl, rect, s)
    names = ctl.skeleton.names
    if pins.drag is not None:
        d = pins.drag
        a, t = _screen(app, np.stack([d.anchor, d.target]), rect)[:, :2]
        dl.add_line(imgui.ImVec2(*a), imgui.ImVec2(*t), _u32(TARGET, 0.9), 2.0 * s)
        dl.add_circle(imgui.ImVec2(*a), 6 * s, _u32(HOVER), 0, 2.0 * s)
        dl.add_circle_filled(imgui.ImVec2(*t), 6 * s, _u32(TARGET, 0.9))
        cm = np.linalg.norm(d.target - d.anchor) * 100
        imgui.set_tooltip(f"{names[d.joint]} at frame {d.frame}: {cm:.0f} cm")
    elif pins.hovered is not None:
        p = _screen(app, pins.pose()[pins.hovered][None], rect)[0]
        dl.add_circle(imgui.ImVec2(p[0], p[1]), 8 * s, _u32(HOVER), 0, 2.5 * s)
        imgui.set_tooltip(names[pins.hovered] + ("" if not pins.why_not() else " (press E to pin here)"))


def _pin_markers(app, dl, rect, s: float) -> None:
    """Each pin whose frame is near the playhead: a diamond at its target, fading with the distance."""
    ctl = app.ctl
    pins = ctl.pins.pins()
    if ctl.pins.pending and ctl.pins.rough is not None:
        pins = []  # the ghost shows the pending set
    if not pins:
        return
    f, n = ctl.pins.frame(), ctl.motion.n_frames
    shift = ctl.pins.shift()
    pts = _screen(app, np.array([p["target"] for p in pins], np.float64) + shift, rect)
    for p, (x, y, w) in zip(pins, pts):
        a = near_weight(f, int(p["frame"]), n)
        if a > 0 and w > 0:
            r = 5 * s
            dl.add_quad_filled(imgui.ImVec2(x, y - r), imgui.ImVec2(x + r, y), imgui.ImVec2(x, y + r),
                               imgui.ImVec2(x - r, y), _u32(MARKER, 0.3 + 0.7 * a))


def _u32(c, a: float = 1.0) -> int:
    return imgui.color_convert_float4_to_u32(imgui.ImVec4(c[0], c[1], c[2], a))


def draw(ui: UI) -> None:
    """The Pins panel: the pins of the shown latent, undo / redo / clear, the last result."""
    ctl = ui.ctl
    pins = ctl.pins
    dim_wrapped("Drag a joint in the 3D view (single view, paused there) to pin it at that frame.")
    if imgui.button("Undo"):
        pins.undo()
    tip("Ctrl+Z: the latent and pins before the last pin")
    imgui.same_line()
    if imgui.button("Redo"):
        pins.redo()
    tip("Ctrl+Y")
    imgui.same_line()
    if imgui.button("Clear pins"):
        pins.clear()
    record(ui, "clear_pins")
    for p in pins.pins():
        imgui.bullet_text(f"{p['joint']} @ frame {p['frame']}")
    if pins.pending:
        imgui.text_colored(imgui.ImVec4(1, 0.8, 0.3, 1), "refitting...")
    elif pins.last is not None:
        dim_wrapped(pins.summary(pins.last))
