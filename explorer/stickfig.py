"""Small stick figures of a motion (pure numpy): a fixed 3/4 view of joint positions, root-centred in
the ground plane so a walker stays in its box, scaled once per clip so the figure does not pulse.

    fig = figure_frames(joints)        # (T, J, 3) metres -> (T, J, 2) in the unit box, y down
    px = fig[t] * size + (x0, y0)      # a frame in pixels; bones are (j, parents[j]) for parents[j] >= 0
"""

from __future__ import annotations

import numpy as np

YAW_DEG = 35.0  # the 3/4 view: turned this far about the vertical axis
PITCH_DEG = 15.0  # and looking down this far
MARGIN = 0.08  # of the box, on every side


def view_3q(joints, yaw_deg: float = YAW_DEG, pitch_deg: float = PITCH_DEG) -> np.ndarray:
    """(T, J, 3) metres (y up) -> (T, J, 2) view-plane metres (x right, y up), every frame's root
    moved over the origin in x and z (its height is kept)."""
    j = np.array(joints, np.float64)
    j[..., [0, 2]] -= j[:, :1, [0, 2]]
    yaw, pitch = np.radians(yaw_deg), np.radians(pitch_deg)
    x = np.cos(yaw) * j[..., 0] + np.sin(yaw) * j[..., 2]
    depth = -np.sin(yaw) * j[..., 0] + np.cos(yaw) * j[..., 2]
    y = np.cos(pitch) * j[..., 1] + np.sin(pitch) * depth
    return np.stack([x, y], -1)


def fit_unit_box(pts, margin: float = MARGIN) -> np.ndarray:
    """(T, J, 2) view-plane points (y up) -> (T, J, 2) float32 in [margin, 1 − margin]², y down,
    one scale and offset for the whole clip (its extent centred)."""
    p = np.asarray(pts, np.float64)
    lo, hi = p.reshape(-1, 2).min(0), p.reshape(-1, 2).max(0)
    span = float((hi - lo).max())
    scale = (1.0 - 2.0 * margin) / span if span > 0 else 0.0
    out = 0.5 + (p - 0.5 * (lo + hi)) * scale
    out[..., 1] = 1.0 - out[..., 1]
    return out.astype(np.float32)


def figure_frames(joints) -> np.ndarray:
    """(T, J, 3) metres -> (T, J, 2) float32: the 3/4 view in the unit box, y down."""
    return fit_unit_box(view_3q(joints))


def bones(parents) -> np.ndarray:
    """(B, 2) int (child, parent) pairs of a skeleton's ``parents`` (J,) (root: parent < 0)."""
    p = np.asarray(parents).reshape(-1)
    child = np.flatnonzero(p >= 0)
    return np.stack([child, p[child]], 1).astype(np.int64)


def frame_at(t_seconds: float, n_frames: int, fps: float = 30.0) -> int:
    """The frame a looping clip of n_frames shows at time t_seconds."""
    return int(t_seconds * fps) % max(int(n_frames), 1)
