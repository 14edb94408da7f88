"""Batched forward kinematics in torch (differentiable) with a numpy convenience."""
from __future__ import annotations

import numpy as np
import torch

from modi.motion.rotations import quat_to_matrix


def forward_kinematics(
    local_rot: torch.Tensor,
    offsets: torch.Tensor,
    root_pos: torch.Tensor,
    parents,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Global joint positions and rotations.

    local_rot: (..., J, 3, 3) local rotation matrices, or (..., J, 4) quaternions (w, x, y, z).
    offsets:   (J, 3) or (..., J, 3) joint offsets in the parent's frame (the root's is ignored).
    root_pos:  (..., 3) world position of joint 0.
    parents:   length-J sequence, parents[j] < j, parents[0] = -1.
    Returns positions (..., J, 3) and global rotations (..., J, 3, 3).
    """
    if local_rot.shape[-1] == 4:
        local_rot = quat_to_matrix(local_rot)
    parents = [int(p) for p in parents]
    n = len(parents)
    offsets = offsets.to(local_rot.dtype)
    glob_rot: list[torch.Tensor] = [local_rot[..., 0, :, :]]
    glob_pos: list[torch.Tensor] = [root_pos.to(local_rot.dtype)]
    for j in range(1, n):
        p = parents[j]
        if not 0 <= p < j:
            raise ValueError(f"parents must list each parent before its child (joint {j}, parent {p})")
        off = offsets[..., j, :]
        glob_pos.append(glob_pos[p] + (glob_rot[p] @ off.unsqueeze(-1)).squeeze(-1))
        glob_rot.append(glob_rot[p] @ local_rot[..., j, :, :])
    return torch.stack(glob_pos, dim=-2), torch.stack(glob_rot, dim=-3)


def fk_numpy(local_rot: np.ndarray, offsets: np.ndarray, root_pos: np.ndarray, parents) -> np.ndarray:
    """numpy wrapper of :func:`forward_kinematics` returning positions (..., J, 3) float64."""
    pos, _ = forward_kinematics(
        torch.as_tensor(np.asarray(local_rot, dtype=np.float64)),
        torch.as_tensor(np.asarray(offsets, dtype=np.float64)),
        torch.as_tensor(np.asarray(root_pos, dtype=np.float64)),
        parents,
    )
    return pos.numpy()
