"""Rotation conversions in torch (differentiable, batched) with numpy conveniences.

Conventions
-----------
* Quaternions are ``(w, x, y, z)`` in the last axis, shape ``(..., 4)``.
* Matrices are ``(..., 3, 3)`` acting on column vectors (``v' = R @ v``).
* Euler angles follow BVH: for channel order ``"ZXY"`` with values ``(a, b, c)`` the rotation is
  ``Rz(a) @ Rx(b) @ Ry(c)`` (intrinsic, applied in listed order). Angles in degrees unless
  ``degrees=False``.
"""
from __future__ import annotations

import numpy as np
import torch

_AXIS = {"X": 0, "Y": 1, "Z": 2}


def _as_tensor(x) -> tuple[torch.Tensor, bool]:
    if isinstance(x, torch.Tensor):
        return x, False
    return torch.as_tensor(np.asarray(x, dtype=np.float64)), True


def _back(t: torch.Tensor, was_numpy: bool):
    return t.detach().cpu().numpy() if was_numpy else t


def axis_rotation(axis: str, angle: torch.Tensor) -> torch.Tensor:
    """Rotation matrices about one axis. angle (...,) radians -> (..., 3, 3)."""
    c, s = torch.cos(angle), torch.sin(angle)
    one, zero = torch.ones_like(angle), torch.zeros_like(angle)
    if axis == "X":
        rows = (one, zero, zero, zero, c, -s, zero, s, c)
    elif axis == "Y":
        rows = (c, zero, s, zero, one, zero, -s, zero, c)
    elif axis == "Z":
        rows = (c, -s, zero, s, c, zero, zero, zero, one)
    else:
        raise ValueError(f"unknown axis {axis!r}")
    return torch.stack(rows, dim=-1).reshape(*angle.shape, 3, 3)


def _check_order(order: str) -> str:
    order = order.upper()
    if sorted(order) != ["X", "Y", "Z"]:
        raise ValueError(f"Euler order must be a permutation of XYZ, got {order!r}")
    return order


def euler_to_matrix(angles, order: str, degrees: bool = True):
    """Euler angles (..., 3) in the listed channel ``order`` -> matrices (..., 3, 3)."""
    order = _check_order(order)
    t, np_in = _as_tensor(angles)
    if degrees:
        t = torch.deg2rad(t)
    m = axis_rotation(order[0], t[..., 0])
    m = m @ axis_rotation(order[1], t[..., 1])
    m = m @ axis_rotation(order[2], t[..., 2])
    return _back(m, np_in)


def matrix_to_euler(m, order: str, degrees: bool = True):
    """Inverse of :func:`euler_to_matrix`: (..., 3, 3) -> (..., 3), middle angle in [-90, 90]."""
    order = _check_order(order)
    t, np_in = _as_tensor(m)
    i, j, k = (_AXIS[a] for a in order)
    sign = 1.0 if (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0
    sin_b = (sign * t[..., i, k]).clamp(-1.0, 1.0)
    b = torch.asin(sin_b)
    a = torch.atan2(-sign * t[..., j, k], t[..., k, k])
    c = torch.atan2(-sign * t[..., i, j], t[..., i, i])
    # Gimbal lock (|sin b| ~ 1): put everything into the first angle.
    lock = sin_b.abs() > 1.0 - 1e-9
    if bool(lock.any()):
        a_lock = torch.atan2(sign * t[..., k, j], t[..., j, j])
        a = torch.where(lock, a_lock, a)
        c = torch.where(lock, torch.zeros_like(c), c)
    out = torch.stack([a, b, c], dim=-1)
    if degrees:
        out = torch.rad2deg(out)
    return _back(out, np_in)


def quat_normalize(q, eps: float = 1e-8):
    t, np_in = _as_tensor(q)
    return _back(t / t.norm(dim=-1, keepdim=True).clamp_min(eps), np_in)


def quat_to_matrix(q):
    """Quaternions (..., 4) (normalised here) -> matrices (..., 3, 3)."""
    t, np_in = _as_tensor(q)
    t = t / t.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    w, x, y, z = t.unbind(-1)
    m = torch.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    ).reshape(*t.shape[:-1], 3, 3)
    return _back(m, np_in)


def matrix_to_quat(m):
    """Matrices (..., 3, 3) -> unit quaternions (..., 4) with w >= 0 (Shepperd's method)."""
    t, np_in = _as_tensor(m)
    m00, m01, m02 = t[..., 0, 0], t[..., 0, 1], t[..., 0, 2]
    m10, m11, m12 = t[..., 1, 0], t[..., 1, 1], t[..., 1, 2]
    m20, m21, m22 = t[..., 2, 0], t[..., 2, 1], t[..., 2, 2]
    # Four candidate solutions, each well conditioned where its pivot is large.
    cands = torch.stack(
        [
            torch.stack([1 + m00 + m11 + m22, m21 - m12, m02 - m20, m10 - m01], -1),
            torch.stack([m21 - m12, 1 + m00 - m11 - m22, m01 + m10, m02 + m20], -1),
            torch.stack([m02 - m20, m01 + m10, 1 - m00 + m11 - m22, m12 + m21], -1),
            torch.stack([m10 - m01, m02 + m20, m12 + m21, 1 - m00 - m11 + m22], -1),
        ],
        dim=-2,
    )  # (..., 4 candidates, 4)
    pivots = torch.stack([cands[..., 0, 0], cands[..., 1, 1], cands[..., 2, 2], cands[..., 3, 3]], -1)
    best = pivots.argmax(dim=-1, keepdim=True)
    q = torch.gather(cands, -2, best.unsqueeze(-1).expand(*best.shape[:-1], 1, 4)).squeeze(-2)
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    q = torch.where(q[..., :1] < 0, -q, q)
    return _back(q, np_in)


def quat_mul(a, b):
    """Hamilton product a * b, (..., 4)."""
    ta, np_in = _as_tensor(a)
    tb, _ = _as_tensor(b)
    aw, ax, ay, az = ta.unbind(-1)
    bw, bx, by, bz = tb.unbind(-1)
    out = torch.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        dim=-1,
    )
    return _back(out, np_in)


def quat_conj(q):
    t, np_in = _as_tensor(q)
    return _back(t * t.new_tensor([1.0, -1.0, -1.0, -1.0]), np_in)


def quat_continuity(q: np.ndarray, axis: int = 0) -> np.ndarray:
    """Flip signs along ``axis`` (time) so consecutive quaternions have a non-negative dot product."""
    q = np.moveaxis(np.array(q, dtype=np.float64, copy=True), axis, 0)
    if q.shape[0] > 1:
        dots = np.sum(q[1:] * q[:-1], axis=-1)
        flips = np.cumsum(dots < 0, axis=0) % 2
        q[1:] *= np.where(flips[..., None] == 1, -1.0, 1.0)
    return np.moveaxis(q, 0, axis)


def quat_slerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical interpolation of unit quaternions (..., 4) with weight t broadcastable to (...)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)[..., None]
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0, -b, b)
    dot = np.abs(dot).clip(max=1.0)
    theta = np.arccos(dot)
    sin_t = np.sin(theta)
    small = sin_t < 1e-6
    wa = np.where(small, 1 - t, np.sin((1 - t) * theta) / np.where(small, 1, sin_t))
    wb = np.where(small, t, np.sin(t * theta) / np.where(small, 1, sin_t))
    out = wa * a + wb * b
    return out / np.linalg.norm(out, axis=-1, keepdims=True)
