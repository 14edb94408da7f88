"""How well foot-contact labels cover the stance phase of real motion.

A foot-frame is *stance* when its ankle (near the window's floor) or its toe (nearer still) moves
horizontally slower than a speed threshold: a definition independent of the labels' own rule
(``modi.motion.representation.foot_contacts``), so their coverage can be checked against it.
"""
from __future__ import annotations

import numpy as np

ANKLE_NEAR_FLOOR_M = 0.08
TOE_NEAR_FLOOR_M = 0.05


def horizontal_speed(pos: np.ndarray, fps: float) -> np.ndarray:
    """(N, T, F) m/s central-difference horizontal speed of pos (N, T, F, 3) metres, Y-up."""
    padded = np.concatenate([pos[:, :1], pos, pos[:, -1:]], axis=1)
    step = padded[:, 2:, :, [0, 2]] - padded[:, :-2, :, [0, 2]]
    return np.linalg.norm(step, axis=-1) * fps / 2


def stance_frames(feet: np.ndarray, toes: np.ndarray, speed_m_s: float, fps: float = 30.0) -> np.ndarray:
    """(N, T, 2) bool stance of each foot from ankles and toes (N, T, 2, 3) metres, Y-up."""
    def down(pos, near):
        floor = pos[..., 1].min(axis=(1, 2), keepdims=True)
        return (pos[..., 1] < floor + near) & (horizontal_speed(pos, fps) < speed_m_s)
    return down(feet, ANKLE_NEAR_FLOOR_M) | down(toes, TOE_NEAR_FLOOR_M)


def label_coverage(feet: np.ndarray, toes: np.ndarray, contacts: np.ndarray, speed_m_s: float = 0.2,
                   fps: float = 30.0) -> dict[str, float]:
    """Stance share of foot-frames, the share of stance frames labelled in contact (> 0.5) and the
    share of non-stance frames labelled in contact; contacts (N, T, 2)."""
    stance = stance_frames(feet, toes, speed_m_s, fps)
    on = np.asarray(contacts) > 0.5
    return {"stance_share": float(stance.mean()),
            "stance_labelled": float(on[stance].mean()) if stance.any() else float("nan"),
            "outside_labelled": float(on[~stance].mean()) if (~stance).any() else float("nan")}
