"""MoDi's motion representation (paper §3.1) and its exact inverse.

A clip of T frames becomes an array ``(E, K=4, T)`` with ``E = J + 3`` entities:

* entities ``0..J-1``: unit quaternions (w, x, y, z); entity 0 is the root's *global* rotation,
  the others local rotations, made continuous in time (no hemisphere flips);
* entity ``J``: root displacement ``(vx, y, vz, 0)``: per-frame world velocity on the ground
  plane (frame 0 is 0) and the absolute root height (so characters keep their feet on the floor);
* entities ``J+1, J+2``: left / right foot contact (0 or 1) in feature 0, zeros elsewhere.

Units are the skeleton's BVH units; frame rate is 30 fps (other rates are resampled).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from modi.errors import SkeletonError
from modi.motion.kinematics import forward_kinematics
from modi.motion.retarget import JointMap, bvh_globals, map_joints, retarget_bvh
from modi.motion.rotations import matrix_to_euler, matrix_to_quat, quat_continuity, quat_slerp
from modi.motion.skeleton import Skeleton

FPS = 30.0
K = 4
CONTACT_SPEED = 0.05    # x shin length per two frames (reference §1.5)
CONTACT_HEIGHT = 0.35   # x shin length above the clip's floor


@dataclass
class Clip:
    """quats (T, J, 4) unit, root_pos (T, 3) BVH units, contacts (T, 2) in [0, 1]."""

    quats: np.ndarray
    root_pos: np.ndarray
    contacts: np.ndarray
    fps: float = FPS

    @property
    def num_frames(self) -> int:
        return int(self.quats.shape[0])


def _source_globals(data) -> tuple[np.ndarray, np.ndarray]:
    """Global rotations (F, J, 3, 3) and positions (F, J, 3) of every joint of a BVHData."""
    return bvh_globals(data)


def bvh_to_clip(data, skeleton: Skeleton, mapping=None) -> Clip:
    """Convert a parsed BVH to a :class:`Clip` on ``skeleton``.

    A file with every skeleton joint (by name) is copied exactly: source joints the skeleton
    lacks are absorbed, each skeleton joint's local rotation being taken relative to its skeleton
    parent's global rotation. Any other file, or one given a ``mapping`` (a
    :class:`~modi.motion.retarget.JointMap` or {model joint: file joint} overrides), is retargeted
    (:func:`~modi.motion.retarget.retarget_bvh`; SkeletonError when a limb cannot be mapped).
    Other frame rates are resampled.
    """
    jm = mapping if isinstance(mapping, JointMap) else map_joints(data, skeleton, mapping)
    if data.num_frames == 0:
        raise SkeletonError(f"{data.source}: the file has no frames")
    if jm.exact:
        g_rot, g_pos = bvh_globals(data)
        src = list(jm.source)
        rot = g_rot[:, src]
        local = rot.copy()
        par = skeleton.parents
        local[:, 1:] = np.swapaxes(rot[:, par[1:]], -1, -2) @ rot[:, 1:]
        quats = quat_continuity(matrix_to_quat(local), axis=0)
        root = g_pos[:, src[0]]
    else:
        quats, root, _ = retarget_bvh(data, skeleton, jm)
    if abs(data.fps - FPS) > 1e-3:
        check_resampled_length(data)
        quats, root = resample(quats, root, data.fps, FPS)
    contacts = foot_contacts(quats, root, skeleton)
    return Clip(quats.astype(np.float64), root.astype(np.float64), contacts)


MAX_SECONDS = 3600.0  # of motion read from one file (the 30 fps copy is allocated from the header's numbers)
MIN_FPS = 7.5         # at most 4 output frames per input frame


def check_resampled_length(data) -> None:
    """SkeletonError naming the file when its frame rate is under MIN_FPS or its frames last over
    an hour: a damaged header, and the 30 fps copy would be allocated from it."""
    duration = (data.num_frames - 1) / data.fps
    if not data.fps >= MIN_FPS:
        raise SkeletonError(f"{data.source}: Frame Time {1 / data.fps:g} s is {data.fps:g} fps, under "
                            f"{MIN_FPS:g}: is the header right?")
    if not duration <= MAX_SECONDS:
        raise SkeletonError(f"{data.source}: {data.num_frames} frames at {data.fps:g} fps last {duration:g} s, "
                            f"more than {MAX_SECONDS / 3600:g} hour: split the file or check its Frame Time")


def resample(quats: np.ndarray, root: np.ndarray, fps_in: float, fps_out: float):
    """Resample quats (T, J, 4) by slerp and root (T, 3) linearly to ``fps_out``."""
    n_in = quats.shape[0]
    duration = (n_in - 1) / fps_in
    n_out = int(np.floor(duration * fps_out + 1e-6)) + 1
    t = np.arange(n_out) * fps_in / fps_out
    i0 = np.clip(np.floor(t).astype(int), 0, n_in - 1)
    i1 = np.clip(i0 + 1, 0, n_in - 1)
    w = t - i0
    q = quat_slerp(quats[i0], quats[i1], np.repeat(w[:, None], quats.shape[1], axis=1))
    r = root[i0] * (1 - w[:, None]) + root[i1] * w[:, None]
    return quat_continuity(q, axis=0), r


def clip_fk(quats, root_pos, skeleton: Skeleton) -> torch.Tensor:
    """Joint positions (..., T, J, 3) from quats (..., T, J, 4) and root (..., T, 3); torch in/out."""
    quats = torch.as_tensor(quats)
    offsets = torch.as_tensor(skeleton.offsets, dtype=quats.dtype)
    pos, _ = forward_kinematics(quats, offsets, torch.as_tensor(root_pos, dtype=quats.dtype), skeleton.parents)
    return pos


def planted(pos: np.ndarray, shin: float) -> np.ndarray:
    """(T, F) bool: joints pos (T, F, 3) that move less than CONTACT_SPEED shins over two frames
    and are within CONTACT_HEIGHT shins of the floor (5th percentile of the lowest one's height)."""
    padded = np.concatenate([pos[:1], pos, pos[-1:]], axis=0)
    speed = np.linalg.norm(padded[2:] - padded[:-2], axis=-1)
    height = pos[..., 1]
    floor = np.percentile(height.min(axis=1), 5)
    return (speed < CONTACT_SPEED * shin) & (height < floor + CONTACT_HEIGHT * shin)


def foot_contacts(quats: np.ndarray, root: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """Contact labels (T, 2): the ankle or the toe of each foot is planted (``planted``), so the
    toe-only frames of a stance, after the heel lifts, count as contact too."""
    pos = clip_fk(quats, root, skeleton).numpy()
    shin = skeleton.leg_length()
    ankle = planted(pos[:, list(skeleton.feet)], shin)
    toe = planted(pos[:, list(skeleton.toes)], shin)
    return (ankle | toe).astype(np.float64)


def clip_to_representation(clip: Clip) -> np.ndarray:
    """Clip -> (E, 4, T) float32."""
    t, j = clip.quats.shape[:2]
    rep = np.zeros((j + 3, K, t), dtype=np.float64)
    rep[:j] = np.transpose(clip.quats, (1, 2, 0))
    vel = np.zeros((t, 3))
    vel[1:] = np.diff(clip.root_pos, axis=0)
    rep[j, 0] = vel[:, 0]
    rep[j, 1] = clip.root_pos[:, 1]
    rep[j, 2] = vel[:, 2]
    rep[j + 1, 0] = clip.contacts[:, 0]
    rep[j + 2, 0] = clip.contacts[:, 1]
    return rep.astype(np.float32)


def live_feature_mask(n_joints: int) -> np.ndarray:
    """(E, K) bool: the features the representation uses. The root entity's 4th feature and the
    contact entities' features 1-3 are always 0 (``clip_to_representation``)."""
    live = np.ones((n_joints + 3, K), dtype=bool)
    live[n_joints, 3] = False
    live[n_joints + 1:, 1:] = False
    return live


def split_representation(rep: torch.Tensor, n_joints: int):
    """(..., E, 4, T) un-normalised -> quats (..., T, J, 4) unit, root_pos (..., T, 3), contacts (..., T, 2).

    Differentiable; the root trajectory starts at x = z = 0.
    """
    quats = rep[..., :n_joints, :, :].movedim(-1, -3)
    quats = quats / quats.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    root_ent = rep[..., n_joints, :, :]
    vx = torch.cumsum(root_ent[..., 0, :], dim=-1)
    vz = torch.cumsum(root_ent[..., 2, :], dim=-1)
    root = torch.stack([vx, root_ent[..., 1, :], vz], dim=-1)
    contacts = torch.stack([rep[..., n_joints + 1, 0, :], rep[..., n_joints + 2, 0, :]], dim=-1)
    return quats, root, contacts


def representation_to_clip(rep: np.ndarray, skeleton: Skeleton) -> Clip:
    """Exact inverse of :func:`clip_to_representation` (up to the first-frame ground offset)."""
    q, r, c = split_representation(torch.as_tensor(np.asarray(rep, dtype=np.float64)), skeleton.num_joints)
    return Clip(q.numpy(), r.numpy(), c.numpy())


def representation_to_joints(rep: torch.Tensor, skeleton: Skeleton) -> torch.Tensor:
    """(..., E, 4, T) un-normalised -> FK joint positions (..., T, J, 3) in BVH units (differentiable)."""
    q, r, _ = split_representation(rep, skeleton.num_joints)
    return clip_fk(q, r, skeleton)


def clip_to_bvh(clip: Clip, skeleton: Skeleton):
    """Clip -> :class:`modi.io.bvh.BVHData` (root translation + rotations in the skeleton's order)."""
    from modi.io.bvh import BVHData
    from modi.motion.rotations import quat_to_matrix

    mats = quat_to_matrix(clip.quats)
    angles = matrix_to_euler(mats, skeleton.rotation_order)
    offsets = skeleton.offsets.copy()
    offsets[0] = clip.root_pos[0]
    return BVHData.from_arrays(
        names=list(skeleton.names), parents=skeleton.parents, offsets=offsets, rotations_deg=angles,
        rotation_orders=skeleton.rotation_order, root_positions=clip.root_pos, frame_time=1.0 / clip.fps,
        end_sites=dict(skeleton.end_sites),
    )


def windows(rep: np.ndarray, length: int = 64, stride: int = 32) -> np.ndarray:
    """Fixed-length windows (N, E, 4, length) starting at multiples of ``stride``; partial tail dropped."""
    t = rep.shape[-1]
    starts = list(range(0, t - length + 1, stride))
    if not starts:
        return np.zeros((0,) + rep.shape[:-1] + (length,), dtype=rep.dtype)
    return np.stack([rep[..., s:s + length] for s in starts])


def window_start_frames(n_frames: int, length: int = 64, stride: int = 32) -> list[int]:
    return list(range(0, n_frames - length + 1, stride))


def rebase_window(win: np.ndarray, n_joints: int) -> np.ndarray:
    """A window's root entity starts with zero velocity (its trajectory is relative to frame 0)."""
    out = win.copy()
    out[..., n_joints, 0, 0] = 0.0
    out[..., n_joints, 2, 0] = 0.0
    return out
