"""Foot-contact clean-up (paper §4.1): pin each foot where its predicted contact is on, blending in
and out of the pinned position, and solve a two-bone IK on the leg so the ankle reaches it.

The foot keeps its global orientation; the hip and knee rotations change; the root is untouched.
"""
from __future__ import annotations

import numpy as np
import torch

from modi.motion.kinematics import forward_kinematics
from modi.motion.representation import Clip
from modi.motion.rotations import matrix_to_quat, quat_continuity
from modi.motion.skeleton import Skeleton


def _unit(v: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), eps)


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Minimal rotation matrices (..., 3, 3) taking directions a (..., 3) to b (..., 3)."""
    a, b = _unit(a), _unit(b)
    v = np.cross(a, b)
    c = np.sum(a * b, axis=-1)[..., None, None]
    vx = np.zeros(a.shape[:-1] + (3, 3))
    vx[..., 0, 1], vx[..., 0, 2], vx[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    vx[..., 1, 0], vx[..., 2, 0], vx[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    eye = np.broadcast_to(np.eye(3), vx.shape)
    r = eye + vx + vx @ vx / np.maximum(1.0 + c, 1e-9)
    # Opposite vectors: rotate 180 degrees about any perpendicular axis.
    opposite = (c[..., 0, 0] < -1.0 + 1e-9)
    if np.any(opposite):
        perp = _unit(np.cross(a[opposite], np.array([1.0, 0.0, 0.0])))
        bad = np.linalg.norm(perp, axis=-1) < 0.5
        perp[bad] = _unit(np.cross(a[opposite][bad], np.array([0.0, 0.0, 1.0])))
        r[opposite] = 2 * perp[..., :, None] * perp[..., None, :] - np.eye(3)
    return r


def runs_of(flags: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) of each run of True in flags (T,) bool."""
    runs, start = [], None
    for i, on in enumerate(list(flags) + [False]):
        if on and start is None:
            start = i
        elif not on and start is not None:
            runs.append((start, i))
            start = None
    return runs


def contact_targets(foot: np.ndarray, contact: np.ndarray, blend: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Pinned positions and blend weights for one foot: foot (T, 3), contact (T,) bool.

    Each contact run is pinned at its mean position; weights ramp smoothly over ``blend`` frames
    before and after the run. Returns targets (T, 3) and weights (T,) in [0, 1].
    """
    t = len(contact)
    target = foot.copy()
    weight = np.zeros(t)
    for a, b in runs_of(contact):
        pin = foot[a:b].mean(axis=0)
        lo, hi = max(0, a - blend), min(t, b + blend)
        for i in range(lo, hi):
            if a <= i < b:
                w = 1.0
            else:
                dist = a - i if i < a else i - b + 1
                x = 1.0 - dist / (blend + 1)
                w = x * x * (3 - 2 * x)
            if w >= weight[i]:
                weight[i] = w
                target[i] = pin
    return target, weight


def heel_off_frame(ankle: np.ndarray, toe: np.ndarray) -> int:
    """Frame k of one contact run (ankle, toe (n, 3)) that splits it into a heel part [0, k), where
    the ankle is pinned, and a toe part [k, n), where the toe is: the split whose two pins move the
    anchors least (squared distances to each part's mean) without a jump at the hand-over (the
    ankle where the toe pin puts it at frame k against the ankle pin, weighted by n). k = n keeps
    the ankle throughout."""
    n = len(ankle)
    ankle = np.asarray(ankle, np.float64) - ankle.mean(axis=0)  # centred: the sums below lose less
    toe = np.asarray(toe, np.float64) - toe.mean(axis=0)
    k = np.arange(n + 1)
    zero = np.zeros((1, 3))
    s_a = np.concatenate([zero, np.cumsum(ankle, axis=0)])          # (n+1, 3) sum of ankle[:k]
    q_a = np.concatenate([[0.0], np.cumsum((ankle ** 2).sum(-1))])  # (n+1,) sum of |ankle[:k]|²
    s_t = np.concatenate([zero, np.cumsum(toe, axis=0)])
    q_t = np.concatenate([[0.0], np.cumsum((toe ** 2).sum(-1))])
    head = np.maximum(k, 1)[:, None]
    tail = np.maximum(n - k, 1)[:, None]
    spread_ankle = q_a - (s_a ** 2).sum(-1) / head[:, 0]                        # ankle[:k] about its mean
    spread_toe = (q_t[n] - q_t) - ((s_t[n] - s_t) ** 2).sum(-1) / tail[:, 0]   # toe[k:] about its mean
    handover = np.zeros(n + 1)
    if n > 1:
        mid = k[1:n]
        ankle_from_toe = (s_t[n] - s_t[mid]) / tail[mid] - (toe[mid] - ankle[mid])
        handover[1:n] = n * ((ankle_from_toe - s_a[mid] / head[mid]) ** 2).sum(-1)
    # rounded so that splits equal up to float noise tie, and ties go to the latest split
    costs = np.round(np.maximum(spread_ankle, 0.0) + np.maximum(spread_toe, 0.0) + handover, 12)
    return n - int(np.argmin(costs[::-1]))  # ties go to the latest split: the ankle stays pinned longest


def pinned_ankle_goal(ankle: np.ndarray, toe: np.ndarray, contact: np.ndarray, blend: int = 4) -> np.ndarray:
    """Where the ankle (T, 3) should be so the foot's planted point stays put while ``contact`` (T,).

    A stance rolls from heel to toe: each contact run pins the ankle until its heel-off frame
    (``heel_off_frame``) and the toe (T, 3) after it, the ankle following the pinned toe (the foot
    keeps its global orientation). Outside contact, where two pins' blends overlap, they are averaged.
    """
    on_ankle, on_toe = contact.copy(), np.zeros_like(contact)
    if toe is not ankle:
        for a, b in runs_of(contact):
            k = a + heel_off_frame(ankle[a:b], toe[a:b])
            on_ankle[k:b], on_toe[k:b] = False, True
    target_a, w_a = contact_targets(ankle, on_ankle, blend)
    target_t, w_t = contact_targets(toe, on_toe, blend)
    w_a[on_toe], w_t[on_ankle] = 0.0, 0.0   # in contact, one anchor holds; blends only outside it
    shift = w_a[:, None] * (target_a - ankle) + w_t[:, None] * (target_t - toe)
    return ankle + shift / np.maximum(w_a + w_t, 1.0)[:, None]


def two_bone_positions(a: np.ndarray, b: np.ndarray, c: np.ndarray, target: np.ndarray):
    """Where knee and ankle go when the ankle of the chain hip a, knee b, ankle c (..., 3) reaches
    ``target`` (..., 3): bone lengths kept, the knee bending in the plane it bent in (the target
    clamped to the reachable shell). Returns (knee, ankle) (..., 3)."""
    l1 = np.linalg.norm(b - a, axis=-1)
    l2 = np.linalg.norm(c - b, axis=-1)
    to_t = target - a
    d = np.clip(np.linalg.norm(to_t, axis=-1), np.abs(l1 - l2) + 1e-4, l1 + l2 - 1e-4)
    u = _unit(to_t)
    bend = (b - a) - np.sum((b - a) * u, axis=-1, keepdims=True) * u
    fallback = (b - a) - np.sum((b - a) * _unit(c - a), axis=-1, keepdims=True) * _unit(c - a)
    small = np.linalg.norm(bend, axis=-1) < 1e-6
    bend[small] = fallback[small]
    v = _unit(bend)
    x = (l1 ** 2 - l2 ** 2 + d ** 2) / (2 * d)
    h = np.sqrt(np.maximum(l1 ** 2 - x ** 2, 0.0))
    return a + x[..., None] * u + h[..., None] * v, a + d[..., None] * u


def two_bone_ik(glob_rot: np.ndarray, pos: np.ndarray, chain: tuple[int, int, int], target: np.ndarray) -> None:
    """Rotate hip and knee (global rotations, in place) so the ankle reaches ``target`` (T, 3).

    glob_rot (T, J, 3, 3), pos (T, J, 3); chain = (hip, knee, ankle) joint indices.
    """
    a, b, c = (pos[:, j] for j in chain)
    knee, ankle = two_bone_positions(a, b, c, target)
    r_hip = rotation_between(b - a, knee - a)
    r_knee = rotation_between(np.einsum("tij,tj->ti", r_hip, c - b), ankle - knee)
    hip, kn, _ = chain
    glob_rot[:, hip] = r_hip @ glob_rot[:, hip]
    glob_rot[:, kn] = r_knee @ r_hip @ glob_rot[:, kn]


def clean_feet(clip: Clip, skeleton: Skeleton, blend: int = 4, threshold: float = 0.5) -> Clip:
    """A copy of ``clip`` whose feet stay planted while their contact is on (IK on both legs)."""
    quats = torch.as_tensor(clip.quats, dtype=torch.float64)
    offsets = torch.as_tensor(skeleton.offsets, dtype=torch.float64)
    root = torch.as_tensor(clip.root_pos, dtype=torch.float64)
    pos, glob = forward_kinematics(quats, offsets, root, skeleton.parents)
    pos, glob = pos.numpy(), glob.numpy().copy()
    original = glob.copy()
    par = skeleton.parents
    for side, ankle in enumerate(skeleton.feet):
        knee = int(par[ankle])
        hip = int(par[knee])
        if hip < 0:
            continue
        goal = pinned_ankle_goal(pos[:, ankle], pos[:, skeleton.toes[side]], clip.contacts[:, side] > threshold, blend)
        two_bone_ik(glob, pos, (hip, knee, ankle), goal)
        glob[:, ankle] = original[:, ankle]  # the foot keeps its global orientation
    local = glob.copy()
    local[:, 1:] = np.swapaxes(glob[:, par[1:]], -1, -2) @ glob[:, 1:]
    new_q = quat_continuity(matrix_to_quat(local), axis=0)
    return Clip(new_q, clip.root_pos.copy(), clip.contacts.copy(), clip.fps)


def clean_batch(model, batch):
    """Apply :func:`clean_feet` to every motion of a ``MotionBatch``; returns a new MotionBatch."""
    from modi.model import MotionBatch

    clips = [clean_feet(model.clip(batch, i), model.skeleton) for i in range(len(batch))]
    quats = np.stack([c.quats for c in clips])
    from modi.motion.representation import clip_fk

    joints = clip_fk(torch.as_tensor(quats), torch.as_tensor(batch.root), model.skeleton).numpy()
    return MotionBatch(batch.raw, quats, batch.root, batch.contacts,
                       (joints * model.skeleton.unit_to_metre).astype(np.float32))
