"""Per-frame quantities of a motion: joint speeds, root speed, foot heights, and a sliding-window
version of any whole-window score.

Joints are float positions in metres, Y up, sampled at ``fps``: (T, J, 3) or (B, T, J, 3); every
curve keeps the leading axes and has one value per frame (T), so curves line up with the frames
they describe.  Speeds use central differences inside the clip and one-sided ones at its ends
(``numpy.gradient``).

    speed = joint_speed_curve(joints)             # (B, T, J) m/s
    score = sliding_score(my_score, joints, 16)   # (B, T): my_score of the 16 frames around t
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from modi.errors import ModiError

_UP = 1  # Y-up


def _check(joints, min_frames: int = 1) -> np.ndarray:
    """(..., T, J, 3) float64 view of joints; ModiError on a bad shape or too few frames."""
    j = np.asarray(joints, np.float64)
    if j.ndim < 3 or j.shape[-1] != 3:
        raise ModiError(f"joints must be (..., T, J, 3), got shape {np.shape(joints)}")
    if j.shape[-3] < min_frames:
        raise ModiError(f"need at least {min_frames} frames, got {j.shape[-3]}")
    return j


def velocity(positions, fps: float = 30.0) -> np.ndarray:
    """(..., T, K, 3) metres -> (..., T, K, 3) m/s: central differences, one-sided at the ends."""
    p = _check(positions, min_frames=2)
    return np.gradient(p, axis=-3) * float(fps)


def joint_speed_curve(joints, fps: float = 30.0) -> np.ndarray:
    """(..., T, J, 3) metres -> (..., T, J) speed of every joint, m/s."""
    return np.linalg.norm(velocity(joints, fps), axis=-1)


def root_speed_curve(joints, fps: float = 30.0, root: int = 0) -> np.ndarray:
    """(..., T, J, 3) metres -> (..., T) horizontal (X, Z) speed of joint ``root``, m/s."""
    v = velocity(_check(joints, 2)[..., root:root + 1, :], fps)[..., 0, :]
    return np.linalg.norm(v[..., [0, 2]], axis=-1)


def foot_height_curve(joints, feet) -> np.ndarray:
    """(..., T, J, 3) metres -> (..., T, F): the height (Y) of each foot joint in ``feet`` (F indices)."""
    j = _check(joints)
    return j[..., list(feet), _UP]


def window_starts(n_frames: int, window: int) -> np.ndarray:
    """(T,) first frame of the ``window`` frames centred on each frame t, moved inside [0, T − window]
    at the clip's ends (all zero when the clip is shorter than the window)."""
    t = np.arange(int(n_frames))
    return np.clip(t - int(window) // 2, 0, max(int(n_frames) - int(window), 0))


def sliding_score(score: Callable[..., np.ndarray], joints, window: int, contacts=None) -> np.ndarray:
    """Per-frame values of a whole-window score: out[..., t] = score of the ``window`` frames around t
    (``window_starts``; the whole clip when it is shorter).

    score(joints (N, w, J, 3), contacts (N, w, C) or None) -> (N,); joints (B, T, J, 3) or (T, J, 3);
    contacts (B, T, C) / (T, C) or None; returns (B, T) / (T,) float64."""
    j = _check(joints)
    single = j.ndim == 3
    j = j[None] if single else j
    b, t = j.shape[:2]
    w = min(int(window), t)
    if w < 1:
        raise ModiError(f"window must be at least 1 frame, got {window}")
    starts = window_starts(t, w)
    uniq, inverse = np.unique(starts, return_inverse=True)  # near the ends several frames share a window
    idx = uniq[:, None] + np.arange(w)[None]  # (U, w)
    wins = j[:, idx].reshape(b * len(uniq), w, *j.shape[2:])
    c = None
    if contacts is not None:
        c = np.asarray(contacts, np.float64)
        c = c[None] if single else c
        c = c[:, idx].reshape(b * len(uniq), w, *c.shape[2:])
    vals = np.asarray(score(wins, c), np.float64).reshape(b, len(uniq))
    out = vals[:, inverse]
    return out[0] if single else out
