"""A synthetic 22-joint humanoid (Bandai-Namco-style names) and a procedural walk cycle.

Y up, metres, the character faces +Z with its left side on +X, about 1.7 m tall, feet on y = 0.
Used by tests and the render benchmark so they need no trained model.
"""

from __future__ import annotations

import numpy as np

JOINT_NAMES = (
    "joint_Root", "Hips", "Spine", "Chest", "Neck", "Head",
    "Shoulder_L", "UpperArm_L", "LowerArm_L", "Hand_L",
    "Shoulder_R", "UpperArm_R", "LowerArm_R", "Hand_R",
    "UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L",
    "UpperLeg_R", "LowerLeg_R", "Foot_R", "Toes_R",
)  # fmt: skip
PARENTS = np.array([-1, 0, 1, 2, 3, 4, 3, 6, 7, 8, 3, 10, 11, 12, 1, 14, 15, 16, 1, 18, 19, 20], np.int64)
FOOT_JOINTS = np.array([JOINT_NAMES.index("Foot_L"), JOINT_NAMES.index("Foot_R")], np.int64)
J = {name: i for i, name in enumerate(JOINT_NAMES)}

HIP_HEIGHT = 0.95
THIGH, SHIN, ANKLE_H = 0.42, 0.40, 0.08
UPPER_ARM, FOREARM = 0.28, 0.25
FOOT_VEC = np.array([0.0, -0.04, 0.13])  # ankle -> toes with a flat foot


def _bump(phase: np.ndarray, centre: float, width: float) -> np.ndarray:
    """Periodic Gaussian bump on a [0, 1) phase."""
    d = (phase - centre + 0.5) % 1.0 - 0.5
    return np.exp(-0.5 * (d / width) ** 2)


def _limb(start: np.ndarray, pitch_rad: np.ndarray, length: float, side_x: float = 0.0) -> np.ndarray:
    """start + length * (side, -cos, sin): a segment pitched forward by ``pitch`` in the sagittal plane."""
    return start + np.stack([np.full_like(pitch_rad, side_x), -np.cos(pitch_rad) * length, np.sin(pitch_rad) * length], -1)


def rest_pose() -> np.ndarray:
    """(22, 3) standing pose (arms down), feet on the ground."""
    return synthetic_walk(n_frames=1, amplitude=0.0, in_place=True)[0]


def synthetic_walk(
    n_frames: int = 64,
    fps: float = 30.0,
    period_s: float = 1.1,
    amplitude: float = 1.0,
    in_place: bool = False,
    phase_offset: float = 0.0,
) -> np.ndarray:
    """(T, 22, 3) float32 joint positions of a walk along +Z (stance foot does not slide)."""
    t = np.arange(n_frames, dtype=np.float64) / fps
    phase = (t / period_s + phase_offset) % 1.0
    a = amplitude
    out = np.zeros((n_frames, len(JOINT_NAMES), 3), np.float64)
    hips = np.zeros((n_frames, 3))
    hips[:, 1] = HIP_HEIGHT
    hips[:, 0] = 0.02 * a * np.sin(2 * np.pi * phase)  # weight shift over the stance leg
    out[:, J["Hips"]] = hips
    lean = np.radians(4.0 * a)
    spine = hips + [0, 0.10, 0]
    chest = spine + np.array([0, 0.20 * np.cos(lean), 0.20 * np.sin(lean)])
    neck = chest + np.array([0, 0.20 * np.cos(lean), 0.20 * np.sin(lean)])
    out[:, J["Spine"]], out[:, J["Chest"]], out[:, J["Neck"]] = spine, chest, neck
    out[:, J["Head"]] = neck + [0, 0.12, 0.015]
    for side, sx, ph in (("L", 1.0, phase), ("R", -1.0, (phase + 0.5) % 1.0)):
        # legs: absolute pitch angles of thigh, shin and foot
        thigh = np.radians(a * (6.0 + 20.0 * np.cos(2 * np.pi * ph)))
        knee = np.radians(a * (14.0 * _bump(ph, 0.12, 0.07) + 58.0 * _bump(ph, 0.73, 0.09)) + 3.0)
        shin = thigh - knee
        foot = np.radians(a * (24.0 * _bump(ph, 0.60, 0.06) - 6.0 * _bump(ph, 0.85, 0.08)))
        hip_j = hips + [sx * 0.09, -0.05, 0.0]
        knee_j = _limb(hip_j, thigh, THIGH)
        ankle_j = _limb(knee_j, shin, SHIN)
        c, s = np.cos(foot), np.sin(foot)
        toes_j = ankle_j + np.stack([np.zeros_like(c), FOOT_VEC[1] * c - FOOT_VEC[2] * s, FOOT_VEC[1] * s + FOOT_VEC[2] * c], -1)
        out[:, J[f"UpperLeg_{side}"]], out[:, J[f"LowerLeg_{side}"]] = hip_j, knee_j
        out[:, J[f"Foot_{side}"]], out[:, J[f"Toes_{side}"]] = ankle_j, toes_j
        # arms swing against the leg of the same side
        sh = chest + [sx * 0.03, 0.17, -0.01]
        up = sh + [sx * 0.15, 0.0, 0.0]
        arm = np.radians(a * -18.0 * np.cos(2 * np.pi * ph))
        fore = arm + np.radians(12.0 + a * 12.0 * (0.5 - 0.5 * np.cos(2 * np.pi * ph)))
        elbow = _limb(up, arm, UPPER_ARM, sx * 0.03)
        out[:, J[f"Shoulder_{side}"]], out[:, J[f"UpperArm_{side}"]] = sh, up
        out[:, J[f"LowerArm_{side}"]], out[:, J[f"Hand_{side}"]] = elbow, _limb(elbow, fore, FOREARM, sx * 0.02)
    # plant the lowest foot point on y = 0 (gives the pelvis bob for free)
    clear = np.stack(
        [np.minimum(out[:, J[f"Foot_{s}"], 1] - ANKLE_H, out[:, J[f"Toes_{s}"], 1] - 0.04) for s in "LR"], -1
    )  # (T, 2)
    out[:, 1:, 1] -= clear.min(-1)[:, None]
    out[:, J["joint_Root"]] = out[:, J["Hips"]] * [1, 0, 1]
    if not in_place and n_frames > 1:
        # advance the body so the stance foot stays put
        stance = np.argmin(clear, -1)
        foot_z = np.stack([out[:, J["Foot_L"], 2], out[:, J["Foot_R"], 2]], -1)
        dz = np.zeros(n_frames)
        idx = np.arange(1, n_frames)
        dz[1:] = -(foot_z[idx, stance[idx]] - foot_z[idx - 1, stance[idx]])
        out[:, :, 2] += np.cumsum(np.maximum(dz, 0.0))[:, None]
    return out.astype(np.float32)


def foot_contacts(joints: np.ndarray, foot_joints=FOOT_JOINTS, threshold: float = ANKLE_H + 0.025) -> np.ndarray:
    """(..., 2) bool: foot joint height below ``threshold`` (metres)."""
    return np.asarray(joints)[..., foot_joints, 1] < threshold


def crowd_grid(n: int, spacing: float = 1.5) -> np.ndarray:
    """(n, 3) positions on a centred square-ish grid in the XZ plane."""
    cols = int(np.ceil(np.sqrt(n)))
    rows = int(np.ceil(n / cols))
    i = np.arange(n)
    x = (i % cols - (cols - 1) / 2.0) * spacing
    z = (i // cols - (rows - 1) / 2.0) * spacing
    return np.stack([x, np.zeros(n), z], -1).astype(np.float32)


def crowd_frames(walk: np.ndarray, n: int, frame: int, spacing: float = 1.5, offsets=None) -> np.ndarray:
    """(n, 22, 3) crowd pose at animation ``frame``: character i plays ``walk`` from frame + offsets[i]
    (default 7 * i) in place, standing on ``crowd_grid(n, spacing)``."""
    offsets = np.arange(n) * 7 if offsets is None else np.asarray(offsets)
    idx = (frame + offsets) % len(walk)
    poses = walk[idx].copy()
    poses[..., [0, 2]] -= walk[idx][:, :1, [0, 2]]  # centre each on its root
    return poses + crowd_grid(n, spacing)[:, None, :]
