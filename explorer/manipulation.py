"""Direct manipulation in the 3D view: hover a joint, drag it at the current frame, pin it there.

Geometry (pure numpy, pixels of the view rectangle ``rect = (x0, y0, x1, y1)``, y down):
``project`` world points to the screen, ``pick`` the nearest joint within a radius, ``mouse_ray``
and ``ray_plane`` turn a mouse position into a point on the plane through the joint that faces the
camera (``drag_target``).

Intents (``ctl.pins``): ``hover`` / ``begin`` / ``move`` / ``release`` (or ``pin`` in one call),
``undo`` / ``redo`` / ``clear``. On release the pinned joint's rough edit (``touch_up`` on the shown
motion, IK only, a few ms) is shown as a ghost at once and a ``PinRequest`` goes to the worker's
``pin`` lane; its result becomes the shown latent (the refitted W+ with every pin:
``Latent.pins``) and is shown at once, before the motion job for the new state confirms it.
Targets are stored in the motion's coordinates: the dragged world point less the character's
layout offset (``shift``).
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, replace
from types import SimpleNamespace

import numpy as np

from . import params as P
from .latents import motion_spec
from .requests import PinRequest
from .scene_build import camera_for, frame_indices
from .state import Latent

PICK_PX = 10.0  # a joint is under the mouse within this many pixels
NEAR_FRAMES = 8  # a pin's marker shows while the playhead is this close to its frame


# ------------------------------------------------------------------------------------ geometry
def project(points, view_proj: np.ndarray, rect) -> np.ndarray:
    """World points (N, 3) -> (N, 3): screen x, y (pixels) and clip w (w <= 0: behind the camera)."""
    x0, y0, x1, y1 = rect
    p = np.c_[np.asarray(points, np.float64).reshape(-1, 3), np.ones(len(np.reshape(points, (-1, 3))))]
    clip = p @ np.asarray(view_proj, np.float64).T
    w = clip[:, 3]
    ndc = clip[:, :2] / np.where(np.abs(w) < 1e-9, 1e-9, w)[:, None]
    return np.c_[x0 + (ndc[:, 0] + 1) / 2 * (x1 - x0), y0 + (1 - ndc[:, 1]) / 2 * (y1 - y0), w]


def pick(screen: np.ndarray, mouse, radius: float = PICK_PX, skip=()) -> int | None:
    """Index of the point of ``screen`` (N, 3) (from ``project``) nearest the mouse (2,) within
    ``radius`` pixels and in front of the camera, never one of ``skip``; None when there is none."""
    s = np.asarray(screen, np.float64)
    d = np.hypot(s[:, 0] - mouse[0], s[:, 1] - mouse[1])
    d[s[:, 2] <= 0] = np.inf
    d[list(skip)] = np.inf
    i = int(np.argmin(d)) if len(d) else -1
    return i if i >= 0 and d[i] <= radius else None


def mouse_ray(inv_view_proj: np.ndarray, rect, mouse) -> tuple[np.ndarray, np.ndarray]:
    """(origin (3,), unit direction (3,)) of the ray through the mouse (2,) pixels into the scene."""
    x0, y0, x1, y1 = rect
    nx = (mouse[0] - x0) / max(x1 - x0, 1e-9) * 2 - 1
    ny = 1 - (mouse[1] - y0) / max(y1 - y0, 1e-9) * 2
    inv = np.asarray(inv_view_proj, np.float64)
    near, far = (inv @ np.array([nx, ny, z, 1.0]) for z in (-1.0, 1.0))
    near, far = near[:3] / near[3], far[:3] / far[3]
    d = far - near
    return near, d / max(np.linalg.norm(d), 1e-12)


def ray_plane(origin, direction, point, normal) -> np.ndarray | None:
    """Where the ray meets the plane through ``point`` with ``normal`` (None when parallel or behind)."""
    o, d, p, n = (np.asarray(v, np.float64) for v in (origin, direction, point, normal))
    den = float(d @ n)
    if abs(den) < 1e-9:
        return None
    t = float((p - o) @ n) / den
    return o + t * d if t > 0 else None


def drag_target(cam, rect, mouse, anchor) -> np.ndarray | None:
    """The point under the mouse on the plane through ``anchor`` (3,) facing the camera ``cam``."""
    aspect = (rect[2] - rect[0]) / max(rect[3] - rect[1], 1e-9)
    o, d = mouse_ray(cam.inverse_view_projection(aspect), rect, mouse)
    return ray_plane(o, d, anchor, cam.forward())


def near_weight(frame: float, pin_frame: int, n_frames: int, near: int = NEAR_FRAMES) -> float:
    """1 at the pin's frame, fading to 0 ``near`` frames away (the distance wraps around the window)."""
    d = abs(float(frame) - pin_frame) % n_frames
    d = min(d, n_frames - d)
    return max(0.0, 1.0 - d / max(near, 1))


def pin_label(label: str, n: int) -> str:
    """'map #12 (seed 12, cluster 3)' -> 'map #12 (seed 12, cluster 3) · 2 pins'."""
    base = label.split(" · ")[0]
    return base if n == 0 else f"{base} · {n} pin{'s' if n > 1 else ''}"


# ------------------------------------------------------------------------------------ intents
@dataclass
class Drag:
    joint: int
    frame: int  # of the motion (the main character's frame when the drag started)
    anchor: np.ndarray  # (3,) world: the joint where the drag started
    target: np.ndarray  # (3,) world: where it is now
    shift: np.ndarray  # (3,) the character's layout offset (world = motion + shift)


class PinIntents:
    """Hover, drag, pin, undo / redo / clear (see the module docstring); ``host`` is the controller."""

    def __init__(self, host):
        self.host = host
        self.hovered: int | None = None
        self.drag: Drag | None = None
        self.rough: np.ndarray | None = None  # (T, J, 3) world: the IK-only edit shown until the result
        self.pending = 0  # version of the pin job in flight
        self.t_release: float | None = None
        self.latency_s: float | None = None  # release -> result shown, the last pin
        self.last = None  # the last PinJobResult
        self.history: list = []  # (latent before, latent after) per pin or clear
        self.future: list = []  # undone steps, for redo
        self.steps = P.PIN_STEPS.default

    def warm(self) -> None:
        """A pin request without pins: the worker warms the refit up and times it (no result)."""
        if self.host.worker is not None:
            self.host.worker.submit_request(PinRequest(np.zeros((0,), np.float32), (), 0, {}))

    # --- what is shown
    def why_not_shown(self) -> str:
        """'' when the shown motion's main character takes pins (at some frame), else why not."""
        h = self.host
        st, m = h.state, h.motion
        if m is None or h.skeleton is None or h.model_info is None or h.model_info.offsets is None:
            return "no motion yet"
        if st.view != "single" or st.crowd.members or not m.roles or m.roles[0] != "main":
            return "pins work on the current motion in the single view (1)"
        if m.batch is None:
            return "no motion data to pin"
        return ""

    def why_not(self) -> str:
        """'' when a joint of the shown motion can be pinned now (at the playhead), else why not."""
        why = self.why_not_shown()
        if why:
            return why
        if self.frame() >= self.window():
            return "pins apply to the first frames of the generated window: press E (loop) to pin here"
        return ""

    def window(self) -> int:
        """Frames of the shown motion that come from its W+ (an endless motion's later ones do not)."""
        from modi import MotionStream

        m = self.host.motion
        return MotionStream.KEPT if m.endless else min(m.n_frames, int(m.batch.quats.shape[1]))

    def frame(self) -> int:
        """The main character's frame of the motion at the playhead."""
        return int(frame_indices(self.host.state, self.host.motion)[0])

    def shift(self) -> np.ndarray:
        """(3,) the main character's layout offset (its motion's joints + shift = where it is drawn)."""
        pos = np.asarray(self.host.motion.positions[0], np.float64)
        return np.array([pos[0], 0.0, pos[1]])

    def pose(self) -> np.ndarray:
        """(J, 3) world joints of the main character at the playhead."""
        return np.asarray(self.host.motion.joints[0, self.frame()], np.float64) + self.shift()

    def camera(self):
        return camera_for(self.host.state, self.host.motion, self.host.aspect)

    def pinnable(self) -> list[int]:
        """Joints IK can move (those with a parent and a grandparent)."""
        par = np.asarray(self.host.skeleton.parents)
        return [j for j in range(len(par)) if par[j] >= 0 and par[par[j]] >= 0]

    def pins(self) -> list[dict]:
        return list(self.host.state.latent.pins or [])

    # --- hover and drag
    def hover(self, joint: int | None) -> None:
        self.hovered = None if joint is None else int(joint)

    def joint_index(self, joint) -> int:
        names = list(self.host.skeleton.names)
        if isinstance(joint, str):
            if joint not in names:
                raise KeyError(f"no joint {joint!r} (joints: {', '.join(names)})")
            return names.index(joint)
        return int(joint)

    def begin(self, joint) -> bool:
        """Start dragging ``joint`` (name or index) at the current frame; playback pauses."""
        why = self.why_not()
        j = self.joint_index(joint) if not why else -1
        if not why and j not in self.pinnable():
            why = f"{self.host.skeleton.names[j]} is too close to the root to be pinned"
        if why:
            self.host.error(f"pin: {why}")
            return False
        self.host.state.playback.playing = False
        p = self.pose()[j]
        self.drag = Drag(j, self.frame(), p.copy(), p.copy(), self.shift())
        return True

    def move(self, target) -> None:
        if self.drag is not None and target is not None and np.all(np.isfinite(target)):
            self.drag.target = np.asarray(target, np.float64).reshape(3).copy()

    def cancel(self) -> None:
        self.drag = None

    def release(self) -> int:
        """Pin the dragged joint at its target: the rough ghost now, the refit from the worker; returns
        the job's version (0 when nothing moved or nothing was submitted)."""
        d, self.drag = self.drag, None
        h = self.host
        if d is None or h.worker is None or np.linalg.norm(d.target - d.anchor) < 1e-4:
            return 0
        name = h.skeleton.names[d.joint]
        target = [round(float(v), 5) for v in d.target - d.shift]
        pins = [p for p in self.pins() if not (p["joint"] == name and p["frame"] == d.frame)]
        pins.append({"frame": d.frame, "joint": name, "target": target})
        pins = pins[-P.PINS.hi:]
        self.rough = self._rough(pins)
        m = h.motion
        req = PinRequest(np.asarray(m.w_plus[0], np.float32), tuple(pins), self.steps, motion_spec(h.state))
        self.pending = h.worker.submit_request(req)
        self.t_release, self.latency_s = time.perf_counter(), None
        h.note(f"pinning {name} at frame {d.frame}: refitting W+")
        return self.pending

    def pin(self, joint, target, world: bool = True) -> int:
        """One pin at the current frame in one call (scripts, tests): ``target`` (3,) in world
        coordinates, or the motion's (``world=False``)."""
        if not self.begin(joint):
            return 0
        t = np.asarray(target, np.float64) + (0 if world else self.drag.shift)
        self.move(t)
        return self.release()

    def _rough(self, pins: list[dict]) -> np.ndarray | None:
        """(T, J, 3) world: the shown motion with every pin met by IK alone (no refit)."""
        from modi.apps import pinning

        from .pin_jobs import fk_metres, joint_pins

        info, b = self.host.model_info, self.host.motion.batch
        sk = SimpleNamespace(names=info.names, parents=np.asarray(info.parents), offsets=info.offsets,
                             unit_to_metre=info.unit_to_metre)
        q = pinning.touch_up(b.quats[0], b.root[0], sk, joint_pins(pins, sk))
        return fk_metres(q, b.root[0], sk) + self.shift().astype(np.float32)

    def rough_pose(self) -> np.ndarray | None:
        """(J, 3) world of the rough edit at the playhead while the refit is pending, else None."""
        if self.rough is None or not self.pending:
            return None
        return self.rough[min(self.frame(), len(self.rough) - 1)]

    # --- results
    def on_result(self, r) -> None:
        """The refit arrived: it becomes the shown latent (undoable) and is shown at once."""
        if r.version != self.pending:
            return
        self.pending, self.rough = 0, None
        if r.error:
            self.host.error(r.error)
            return
        res = self.last = r.value
        before = self.host.state.latent
        after = Latent(seed=None, w=res.w, map_xy=before.map_xy, cluster=before.cluster,
                       label=pin_label(before.label, len(res.pins)), pins=[dict(p) for p in res.pins])
        self._push(before, after)
        self._show(res)
        self.latency_s = time.perf_counter() - self.t_release if self.t_release else None
        self.host.note(self.summary(res))

    def summary(self, res) -> str:
        """The status line of a pin: constraint error, the generator's own, the other joints' change."""
        took = f", on screen {self.latency_s:.2f} s after release" if self.latency_s is not None else ""
        return (f"pinned {res.pins[-1]['joint']} at frame {res.pins[-1]['frame']}: constraint error "
                f"{max(res.errors_cm):.1f} cm (generator alone {res.generator_errors_cm[-1]:.1f} cm), other joints "
                f"moved {res.other_change_cm:.1f} cm on average; {res.steps} refit steps, {res.seconds:.2f} s{took}")

    def _show(self, res) -> None:
        """The result's main character in place of the shown one until the motion job confirms it."""
        h = self.host
        m, t = h.motion, len(res.joints)
        joints, w_plus = np.array(m.joints[:, :t], np.float32), np.array(m.w_plus, np.float32)
        joints[0] = res.joints
        if res.w_plus is not None:
            w_plus[0] = res.w_plus  # the next pin, before the motion job confirms this one, starts here
        h.show_interim(replace(m, joints=joints, contacts=np.array(m.contacts[:, :t]), w_plus=w_plus,
                               spec=motion_spec(h.state), endless=False))

    # --- undo, redo, clear
    def _push(self, before: Latent, after: Latent) -> None:
        self.history.append((copy.deepcopy(before), copy.deepcopy(after)))
        self.future.clear()
        self.host.state.latent = after

    def _fresh(self) -> bool:
        """Whether the history still describes the shown latent (a map click or a new seed ends it)."""
        return bool(self.history) and self.history[-1][1] == self.host.state.latent

    def undo(self) -> bool:
        """Ctrl+Z: the latent (and pins) before the last pin or clear."""
        if not self._fresh():
            self.history.clear()
            self.host.note("nothing to undo")
            return False
        before, after = self.history.pop()
        self.future.append((before, after))
        self.host.state.latent = copy.deepcopy(before)
        self.host.note(f"undone: now {len(before.pins or [])} pins")
        return True

    def redo(self) -> bool:
        """Ctrl+Y: the step undone last."""
        if not self.future or self.future[-1][0] != self.host.state.latent:
            self.future.clear()
            self.host.note("nothing to redo")
            return False
        before, after = self.future.pop()
        self.history.append((before, after))
        self.host.state.latent = copy.deepcopy(after)
        self.host.note(f"redone: now {len(after.pins or [])} pins")
        return True

    def clear(self) -> None:
        """Drop every pin: back to the latent before the first of them when this history knows it,
        else the same W+ without its pins (undoable)."""
        lat = self.host.state.latent
        if not lat.pins:
            return
        start = None
        if self._fresh():
            start = next((b for b, _ in reversed(self.history) if not b.pins), None)
        after = copy.deepcopy(start) if start is not None else replace(lat, pins=None, label=pin_label(lat.label, 0))
        self.history.append((copy.deepcopy(lat), copy.deepcopy(after)))
        self.future.clear()
        self.host.state.latent = after
        self.host.note("pins cleared")
