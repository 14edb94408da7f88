"""Synthesised BVH data (tests, benchmarks, demos without data): a 22-joint humanoid shaped like the Bandai-Namco skeleton
(static ``joint_Root`` above ``Hips``, Y-up, centimetres) doing a procedural walk."""
from __future__ import annotations

import numpy as np

from modi.io.bvh import BVHData, format_bvh

NAMES = ["joint_Root", "Hips", "Spine", "Chest", "Neck", "Head",
         "Shoulder_L", "UpperArm_L", "LowerArm_L", "Hand_L",
         "Shoulder_R", "UpperArm_R", "LowerArm_R", "Hand_R",
         "UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L",
         "UpperLeg_R", "LowerLeg_R", "Foot_R", "Toes_R"]
PARENTS = [-1, 0, 1, 2, 3, 4, 3, 6, 7, 8, 3, 10, 11, 12, 1, 14, 15, 16, 1, 18, 19, 20]
OFFSETS = np.array([
    [0, 0, 0], [0, 0, 0], [0, 10, 0], [0, 15, 0], [0, 22, 0], [0, 10, 0],
    [6, 18, 0], [12, 0, 0], [26, 0, 0], [22, 0, 0],
    [-6, 18, 0], [-12, 0, 0], [-26, 0, 0], [-22, 0, 0],
    [9, -6, 0], [0, -41, 0], [0, -41, 0], [0, -8, 12],
    [-9, -6, 0], [0, -41, 0], [0, -41, 0], [0, -8, 12],
], dtype=np.float64)
HIP_HEIGHT = 94.0


def walk_arrays(n_frames: int = 96, fps: float = 30.0, speed: float = 120.0, seed: int = 0, turn: float = 0.0):
    """Euler angles (F, 22, 3) in ZXY degrees and root positions (F, 3) cm of a walk cycle."""
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames) / fps
    phase = 2 * np.pi * 1.0 * t + rng.uniform(0, 2 * np.pi)
    ang = np.zeros((n_frames, len(NAMES), 3))
    swing = 25 * np.sin(phase)
    ang[:, 14, 1] = swing            # UpperLeg_L about X
    ang[:, 18, 1] = -swing
    ang[:, 15, 1] = 20 * np.clip(-np.cos(phase), 0, None)   # knees bend forward (negative X = back)
    ang[:, 19, 1] = 20 * np.clip(np.cos(phase), 0, None)
    ang[:, 7, 0] = -70 + 10 * np.sin(phase)                  # arms down (about Z), swinging
    ang[:, 11, 0] = 70 - 10 * np.sin(phase)
    ang[:, 7, 1] = -15 * np.sin(phase)
    ang[:, 11, 1] = 15 * np.sin(phase)
    ang[:, 8, 1] = -10
    ang[:, 12, 1] = -10
    heading = turn * t
    ang[:, 1, 2] = np.degrees(heading)  # Hips yaw (Y channel is the third in ZXY)
    ang[:, 2:6] += rng.normal(0, 1.0, (n_frames, 4, 3))
    root = np.zeros((n_frames, 3))
    step = speed / fps
    root[:, 0] = np.cumsum(step * np.sin(heading))
    root[:, 2] = np.cumsum(step * np.cos(heading))
    root[:, 1] = HIP_HEIGHT + 1.5 * np.cos(2 * phase)
    return ang, root


def walk_bvh(n_frames: int = 96, fps: float = 30.0, seed: int = 0, **kw) -> BVHData:
    """A BVHData with the joint_Root (6 zero channels) + Hips (6 channels) layout of the real data."""
    ang, root = walk_arrays(n_frames, fps, seed=seed, **kw)
    offsets = OFFSETS.copy()
    offsets[1] = [0.0, HIP_HEIGHT, 0.0]
    data = BVHData.from_arrays(names=list(NAMES), parents=np.array(PARENTS), offsets=offsets, rotations_deg=ang,
                               rotation_orders="ZXY", root_positions=np.zeros((n_frames, 3)),
                               frame_time=1.0 / fps, position_joints=(0, 1),
                               end_sites={5: np.array([0, 8.0, 0]), 9: np.array([8.0, 0, 0]),
                                          13: np.array([-8.0, 0, 0]), 17: np.array([0, 0, 4.0]),
                                          21: np.array([0, 0, 4.0])})
    hips = 6  # joint_Root has 6 channels; Hips' X/Y/Zposition follow
    assert data.channels[1][:3] == ("Xposition", "Yposition", "Zposition")
    data.motion[:, hips:hips + 3] = root
    return data


def walk_text(**kw) -> str:
    return format_bvh(walk_bvh(**kw))


def walk_dataset(root, n_clips: int, n_frames: int, turn_step: float = 0.0, prefix: str = "walk_"):
    """Write ``n_clips`` synthetic walks (clip i: seed i, turn i * turn_step) under root/clips and
    prepare them into root/<prefix>data.npz; returns that dataset path."""
    from modi.data.dataset import prepare_dataset

    src = root / "clips"
    src.mkdir()
    for i in range(n_clips):
        (src / f"{prefix}{i}.bvh").write_text(walk_text(n_frames=n_frames, seed=i, turn=turn_step * i))
    out = root / f"{prefix}data.npz"
    prepare_dataset([str(src)], str(out), workers=1, progress=False)
    return out


def synthetic_dataset(n_clips: int = 8, n_frames: int = 160):
    """An in-memory :class:`modi.data.dataset.Dataset` of procedural walks (for benchmarks and demos)."""
    from modi.data.dataset import Dataset
    from modi.motion.normalization import Normalizer
    from modi.motion.representation import bvh_to_clip, clip_to_representation, rebase_window, windows
    from modi.motion.skeleton import Skeleton

    datas = [walk_bvh(n_frames=n_frames, seed=i, turn=0.2 * i) for i in range(n_clips)]
    skeleton = Skeleton.from_bvh(datas[0])
    wins = [rebase_window(windows(clip_to_representation(bvh_to_clip(d, skeleton))), skeleton.num_joints)
            for d in datas]
    train = np.concatenate(wins)
    clip_idx = np.concatenate([np.full(len(w), i, np.int32) for i, w in enumerate(wins)])
    norm = Normalizer.fit(train, skeleton.num_joints)
    return Dataset(train, train[:0], skeleton, norm, {"content_names": []}, clip_idx, clip_idx[:0],
                   np.array([f"walk_{i}" for i in range(n_clips)]), np.zeros(n_clips, np.int32),
                   np.zeros(n_clips, np.int32))
