"""State + motion result -> the SceneFrame and camera to draw (shared by the window and headless).

Pure numpy: no GL calls happen here, so the window's 3D view and ``--headless`` screenshots come
from the very same function.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass

import numpy as np

from . import params as P
from .latents import GHOST_ROLES, ORIGINAL_ROLES
from .render.camera import OrbitCamera
from .render.scene import PALETTE, SceneFrame
from .requests import MotionResult
from .state import ExplorerState

TRAIL_FRAMES = 24
FPS = 30.0
# an imported clip's original beside the others: light ivory, like the ghost it is when overlaid and
# unlike every crowd palette colour
ORIGINAL_COLOR = np.array([0.93, 0.90, 0.82], np.float32)


def cluster_colors(k: int) -> np.ndarray:
    """(k, 3) colours: the scene palette, then golden-ratio hues."""
    out = np.zeros((max(k, 1), 3), np.float32)
    for i in range(len(out)):
        out[i] = PALETTE[i] if i < len(PALETTE) else colorsys.hsv_to_rgb((i * 0.618034) % 1.0, 0.55, 0.85)
    return out


def psi_color(psi: float) -> np.ndarray:
    """Blue at ψ = 0 through grey to orange at the largest ψ."""
    u = float(np.clip(psi / P.PSI.hi, 0, 1))
    return (np.array([0.25, 0.5, 0.95]) * (1 - u) + np.array([0.95, 0.5, 0.2]) * u).astype(np.float32)


@dataclass
class Skeleton:
    """What the scene needs of the model's skeleton."""

    names: list
    parents: np.ndarray
    feet: tuple
    rest: np.ndarray | None = None  # (J, 3): fixes bone sizes and the mannequin (else the renderer
    # takes the first pose it sees, so the look would depend on what was shown before)


def wraps(state: ExplorerState, motion: MotionResult) -> bool:
    """Whether frames past the end wrap to the start: looping, unless the motion plays continuously."""
    return state.playback.loop and not motion.endless


def frame_indices(state: ExplorerState, motion: MotionResult) -> np.ndarray:
    """(B,) integer frame per character (playback frame + its offset; wraps when looping)."""
    t = motion.n_frames
    f = int(np.floor(state.playback.frame)) + np.asarray(motion.offsets, np.int64)
    return f % t if wraps(state, motion) else np.clip(f, 0, t - 1)


def placed_joints(motion: MotionResult) -> np.ndarray:
    """(B, T, J, 3) joints moved to each character's layout position."""
    j = np.asarray(motion.joints, np.float32).copy()
    j[..., 0] += motion.positions[:, None, None, 0]
    j[..., 2] += motion.positions[:, None, None, 1]
    return j


FRAME_MARGIN = 1.2  # the automatic camera and F leave this much room around what they frame


WINDOW = 64  # frames the automatic camera frames (a continuous motion's first window)


def shown_frames(state: ExplorerState, motion: MotionResult) -> np.ndarray:
    """(T, B): the frame each character shows at every playback frame 0..T-1 (of the first
    ``WINDOW`` frames when the motion plays continuously)."""
    t = motion.n_frames
    f = np.arange(min(t, WINDOW) if motion.endless else t)[:, None] + np.asarray(motion.offsets, np.int64)[None]
    return f % t if wraps(state, motion) else np.clip(f, 0, t - 1)


def _root_travel(motion: MotionResult, frames) -> np.ndarray:
    """(..., 3) how far the main character's hips have moved along the ground (XZ) at ``frames``."""
    hips = np.asarray(motion.joints[0, :, 0], np.float32)
    d = hips[np.asarray(frames)] - hips[0]
    d[..., 1] = 0.0
    return d


def follow_offset(state: ExplorerState, motion: MotionResult | None) -> np.ndarray:
    """(3,) what ``style.follow`` adds to the camera target now: the main character's travel along
    the ground since the clip's first frame (zero when follow is off)."""
    if not state.style.follow or motion is None:
        return np.zeros(3, np.float32)
    return _root_travel(motion, frame_indices(state, motion)[0])


def framing_points(state: ExplorerState, motion: MotionResult) -> np.ndarray:
    """(N, 3) what the automatic camera and F frame: every joint shown over the whole clip (the
    non-ghost characters when there are several), each frame moved back by its follow offset when
    the camera follows, so they stay in view while it moves."""
    pts = placed_joints(motion)
    main = [i for i, r in enumerate(motion.roles) if r not in GHOST_ROLES]
    sel = np.asarray(main if len(main) > 1 else range(len(motion.roles)))
    if not state.style.follow:
        return (pts[sel, :WINDOW] if motion.endless else pts[sel]).reshape(-1, 3)
    idx = shown_frames(state, motion)  # (T, B)
    seen = pts[sel[None, :], idx[:, sel]]  # (T, S, J, 3): what is on screen at each playback frame
    return (seen - _root_travel(motion, idx[:, 0])[:, None, None, :]).reshape(-1, 3)


def auto_camera(state: ExplorerState, motion: MotionResult, aspect: float) -> OrbitCamera:
    """The default view (before following): a turntable camera framing ``framing_points``; a crowd
    is seen from a little higher."""
    cam = OrbitCamera()
    crowd = [r for r in motion.roles if r not in GHOST_ROLES and r != "original"]
    if len(crowd) > 1 and not in_a_row(motion.roles):
        cam.pitch_deg = 32.0
    cam.frame(framing_points(state, motion), aspect=aspect, margin=FRAME_MARGIN)
    return cam


def reference_camera(state: ExplorerState, motion: MotionResult | None, aspect: float) -> OrbitCamera:
    """The stored camera, else the automatic one (else a default): what the user orbits, pans and
    zooms; ``camera_for`` adds the follow offset to it."""
    if state.camera is not None:
        return OrbitCamera.from_dict(state.camera)
    return auto_camera(state, motion, aspect) if motion is not None else OrbitCamera()


def camera_for(state: ExplorerState, motion: MotionResult | None, aspect: float) -> OrbitCamera:
    """The camera to draw with: ``reference_camera`` moved along with the main character when
    style.follow is on."""
    cam = reference_camera(state, motion, aspect)
    cam.target = (cam.target + follow_offset(state, motion)).astype(np.float32)
    return cam


def in_a_row(roles) -> bool:
    """The ψ strip and the compare view: characters side by side, none singled out."""
    return bool(roles) and (roles[0].startswith("psi=") or any(r.startswith("pin ") for r in roles))


def character_colors(state: ExplorerState, motion: MotionResult) -> np.ndarray:
    """(B, 3) each character's colour: the palette in order; a ψ strip from blue to orange; a single
    character picked on the map wears its cluster's colour; an imported original is ivory."""
    roles = list(motion.roles)
    colors = PALETTE[np.arange(len(roles)) % len(PALETTE)].copy()
    if roles and roles[0].startswith("psi="):
        for i, r in enumerate(roles):
            colors[i] = psi_color(float(r[4:]))
    elif state.crowd.n == 1:
        c = state.latent.cluster
        if c is not None and state.view == "single":
            colors[0] = cluster_colors(max(state.map.k, c + 1))[c]
    for i, r in enumerate(roles):
        if r == "original":
            colors[i] = ORIGINAL_COLOR
    return colors


def character_names(state: ExplorerState, roles) -> list[str]:
    """Short names of the characters for labels and legends ('' where there is none): in the compare
    view 'current · <label>' and '<k> · <label>' for pinned latent k."""
    pinned = state.compare.pinned
    out = []
    for r in roles:
        if r == "main" and state.view == "compare":
            out.append(f"current · {state.latent.label}")
        elif r.startswith("pin ") and 0 < int(r[4:]) <= len(pinned):
            out.append(f"{r[4:]} · {pinned[int(r[4:]) - 1].label}")
        else:
            out.append("")
    return out


def build_scene(state: ExplorerState, motion: MotionResult, skeleton: Skeleton,
                aspect: float = 16 / 9) -> tuple[SceneFrame, OrbitCamera, list]:
    """-> (SceneFrame, camera, labels): labels are (world xyz, text) for an on-screen overlay.
    A single character picked on the map wears its cluster's colour."""
    joints_all = np.asarray(motion.joints, np.float32)  # placed below, only at the frames drawn
    shift = np.zeros((len(motion.positions), 1, 3), np.float32)
    shift[:, 0, [0, 2]] = motion.positions
    fi = frame_indices(state, motion)
    b = np.arange(len(fi))
    pose = joints_all[b, fi] + shift
    roles = list(motion.roles)
    body = np.array([r not in GHOST_ROLES for r in roles])
    colors = character_colors(state, motion)
    labels = []

    def above(i):
        return pose[i].max(0) * [0, 1, 0] + pose[i, 0] * [1, 0, 1] + [0, 0.25, 0]

    if roles and roles[0].startswith("psi="):
        labels += [(above(i), f"ψ {r[4:]}") for i, r in enumerate(roles)]
    labels += [(above(i), name) for i, name in enumerate(character_names(state, roles)) if name]
    for i, r in enumerate(roles):
        if r in ("ghost A", "ghost B"):
            labels.append((above(i), r[-1]))
    if any(r in ORIGINAL_ROLES for r in roles):
        im = state.imported
        recon = im is not None and state.latent.w is not None and state.latent.w == im.w and state.view == "single"
        what = "reconstruction" if recon else "current"
        if state.edit.steps and recon:
            what = "edited reconstruction"
        for i, r in enumerate(roles):
            if r == "original":
                labels.append((above(i), "original"))
        if roles[0] == "main":
            text = what if "original" in roles else f"{what} · original: cyan sticks"
            labels.append((above(0), text))
    n_crowd = sum(1 for r in roles if r not in GHOST_ROLES and r != "original")
    main = np.flatnonzero(body)
    contacts = None
    if state.style.show_contacts:
        contacts = np.asarray(motion.contacts, np.float32)[b, fi][main]
    trail = None
    if state.style.show_trail:
        k = np.arange(TRAIL_FRAMES)[::-1]
        if wraps(state, motion):
            idx = fi[:, None] - k[None]
            idx = np.where(idx < 0, 0, idx)  # trails do not wrap back through the clip end
        else:
            idx = np.clip(fi[:, None] - k[None], 0, motion.n_frames - 1)
        trail = (joints_all[b[:, None], idx, 0] + shift)[main]
    on_top = np.array([r == "ghost original" for r in roles])  # the original over its reconstruction
    ghost = pose[~body & ~on_top] if (~body & ~on_top).any() else None
    frame = SceneFrame(
        joints=pose[main], parents=np.asarray(skeleton.parents), style=state.style.shape,
        colors=colors[main], contacts=contacts, foot_joints=np.asarray(skeleton.feet, np.int64),
        trail=trail, ghost=ghost, overlay=pose[on_top] if on_top.any() else None,
        selected=0 if n_crowd > 1 and not in_a_row(roles) else None,
        joint_names=tuple(skeleton.names), rest=skeleton.rest,
    )
    return frame, camera_for(state, motion, aspect), labels
