"""Per-bone 4x4 frames from joint positions (pure numpy, vectorised over characters and bones).

A *bone* runs from joint ``parents[j]`` to joint ``j`` and is named by its child ``j``.
The bone frame has its origin at the parent joint and its local +Y along the bone.
Joint positions carry no twist, so the frame is built twist-free:

    R_bone = R_min(H @ d_ref -> d) @ H @ B_ref

* ``H`` is the character's heading (rotation about world Y, from the left/right hip pair),
* ``d_ref`` is the bone direction in the rest pose with the rest heading removed,
* ``B_ref`` is a fixed orthonormal basis whose Y column is ``d_ref``,
* ``R_min(a -> b)`` is the smallest rotation taking a onto b.

So ``F_cur @ inv(F_rest) = T(p_cur) R_min(H_cur d_ref -> d_cur) H_cur H_rest^T T(-p_rest)``: bones turn
with the body and never spin about themselves (no candy-wrapper when skinning).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

EPS = 1e-8


def drawable_bones(parents) -> np.ndarray:
    """Child-joint indices of the bones to draw: every joint with a parent, except the bone out of a
    root that has a single child (a ground-projected 'joint_Root' carrier would be a pole)."""
    parents = np.asarray(parents, np.int64)
    children = np.nonzero(parents >= 0)[0]
    keep = []
    for j in children:
        p = parents[j]
        if parents[p] < 0 and np.count_nonzero(parents == p) == 1:
            continue
        keep.append(j)
    return np.asarray(keep, np.int64)


def find_lateral_pair(parents, rest: np.ndarray) -> tuple[int, int] | None:
    """Two sibling joints that point most opposite sideways (e.g. the hip joints), nearest the root."""
    parents = np.asarray(parents, np.int64)
    rest = np.asarray(rest, np.float64)
    depth = np.zeros(len(parents), np.int64)
    for j, p in enumerate(parents):  # parents come before children in every skeleton we load
        depth[j] = 0 if p < 0 else depth[p] + 1
    best, best_score = None, 0.0
    for p in np.argsort(depth, kind="stable"):
        kids = np.nonzero(parents == p)[0]
        if len(kids) < 2:
            continue
        off = rest[kids] - rest[p]
        off[:, 1] = 0.0
        for a in range(len(kids)):
            for b in range(a + 1, len(kids)):
                score = -float(off[a] @ off[b])
                if score > best_score + 1e-9:
                    best, best_score = (int(kids[a]), int(kids[b])), score
        if best is not None:
            return best
    return None


def headings(joints: np.ndarray, lateral: tuple[int, int] | None) -> np.ndarray:
    """(..., 3, 3) rotations about +Y taking the canonical frame (left = +X, forward = +Z) to the body."""
    joints = np.asarray(joints, np.float32)
    shape = joints.shape[:-2]
    if lateral is None:
        return np.broadcast_to(np.eye(3, dtype=np.float32), shape + (3, 3)).copy()
    side = joints[..., lateral[0], :] - joints[..., lateral[1], :]
    x, z = side[..., 0], side[..., 2]
    n = np.sqrt(x * x + z * z)
    ok = n > 1e-6
    c = np.where(ok, x / np.where(ok, n, 1.0), 1.0)  # cos(yaw): lateral = (cos, 0, -sin)
    s = np.where(ok, -z / np.where(ok, n, 1.0), 0.0)
    h = np.zeros(shape + (3, 3), np.float32)
    h[..., 0, 0], h[..., 0, 2] = c, s
    h[..., 1, 1] = 1.0
    h[..., 2, 0], h[..., 2, 2] = -s, c
    return h


def min_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(..., 3, 3) smallest rotations taking unit vectors a onto unit vectors b."""
    a = np.asarray(a, np.float32)
    b = np.asarray(b, np.float32)
    v = np.cross(a, b)
    c = np.sum(a * b, axis=-1)
    k = 1.0 / np.maximum(1.0 + c, 1e-6)
    vx, vy, vz = v[..., 0], v[..., 1], v[..., 2]
    r = np.empty(a.shape[:-1] + (3, 3), np.float32)
    r[..., 0, 0] = 1.0 - (vy * vy + vz * vz) * k
    r[..., 0, 1] = -vz + vx * vy * k
    r[..., 0, 2] = vy + vx * vz * k
    r[..., 1, 0] = vz + vx * vy * k
    r[..., 1, 1] = 1.0 - (vx * vx + vz * vz) * k
    r[..., 1, 2] = -vx + vy * vz * k
    r[..., 2, 0] = -vy + vx * vz * k
    r[..., 2, 1] = vx + vy * vz * k
    r[..., 2, 2] = 1.0 - (vx * vx + vy * vy) * k
    flip = c < -0.9999  # antiparallel: half turn about an axis perpendicular to a
    if np.any(flip):
        af = a[flip]
        helper = np.where(np.abs(af[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
        ax = np.cross(af, helper)
        ax /= np.linalg.norm(ax, axis=-1, keepdims=True)
        r[flip] = 2.0 * ax[:, :, None] * ax[:, None, :] - np.eye(3, dtype=np.float32)
    return r


def basis_with_y(d: np.ndarray) -> np.ndarray:
    """(..., 3, 3) orthonormal bases with column 1 = d; column 0 is as close to world X as possible."""
    d = np.asarray(d, np.float32)
    helper = np.where(np.abs(d[..., 2:3]) < 0.95, np.array([0, 0, 1.0], np.float32), np.array([1.0, 0, 0], np.float32))
    x = np.cross(d, helper)
    x /= np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), EPS)
    x *= np.where(x[..., :1] < 0, -1.0, 1.0)
    z = np.cross(x, d)
    return np.stack([x, d, z], axis=-1).astype(np.float32)


@dataclass
class BoneLayout:
    """Static description of the drawn bones of one skeleton."""

    parents: np.ndarray  # (J,)
    bones: np.ndarray  # (B,) child joint of each bone
    bone_parents: np.ndarray  # (B,) parent joint of each bone
    parent_bone: np.ndarray  # (B,) index of the bone that ends at this bone's parent joint, or -1
    lateral: tuple[int, int] | None
    ref_dirs: np.ndarray  # (B, 3) rest directions with the rest heading removed
    ref_basis: np.ndarray  # (B, 3, 3)
    rest_lengths: np.ndarray  # (B,)

    @classmethod
    def from_rest(cls, parents, rest: np.ndarray, lateral: tuple[int, int] | None = None) -> "BoneLayout":
        parents = np.asarray(parents, np.int64)
        rest = np.asarray(rest, np.float32).reshape(len(parents), 3)
        bones = drawable_bones(parents)
        bone_parents = parents[bones]
        index_of_child = {int(j): i for i, j in enumerate(bones)}
        parent_bone = np.array([index_of_child.get(int(p), -1) for p in bone_parents], np.int64)
        if lateral is None:
            lateral = find_lateral_pair(parents, rest)
        vec = rest[bones] - rest[bone_parents]
        lengths = np.linalg.norm(vec, axis=-1)
        d = np.where(lengths[:, None] > 1e-6, vec / np.maximum(lengths[:, None], EPS), np.array([0, 1.0, 0]))
        h_rest = headings(rest[None], lateral)[0]
        d_ref = (d @ h_rest).astype(np.float32)  # H^T d for every row
        return cls(parents, bones, bone_parents, parent_bone, lateral, d_ref, basis_with_y(d_ref), lengths)

    @property
    def n_bones(self) -> int:
        return len(self.bones)


def bone_frames(layout: BoneLayout, joints: np.ndarray) -> np.ndarray:
    """(N, B, 4, 4) float32 rigid bone frames for joints (N, J, 3) (or (J, 3) -> N = 1)."""
    joints = np.asarray(joints, np.float32)
    if joints.ndim == 2:
        joints = joints[None]
    p = joints[:, layout.bone_parents]
    vec = joints[:, layout.bones] - p
    length = np.linalg.norm(vec, axis=-1, keepdims=True)
    h = headings(joints, layout.lateral)  # (N, 3, 3)
    a = np.einsum("nij,bj->nbi", h, layout.ref_dirs)
    d = np.where(length > 1e-6, vec / np.maximum(length, EPS), a)
    r = min_rotation(a, d) @ h[:, None] @ layout.ref_basis[None]
    out = np.zeros(r.shape[:2] + (4, 4), np.float32)
    out[..., :3, :3] = r
    out[..., :3, 3] = p
    out[..., 3, 3] = 1.0
    return out


def stick_matrices(layout: BoneLayout, joints: np.ndarray, radius: float | np.ndarray) -> np.ndarray:
    """(N, B, 4, 4) instance matrices for a unit shape along +Y (0..1, radius 1): scaled to each
    bone's current length and to ``radius`` (scalar or (B,))."""
    joints = np.asarray(joints, np.float32)
    if joints.ndim == 2:
        joints = joints[None]
    f = bone_frames(layout, joints)
    length = np.linalg.norm(joints[:, layout.bones] - joints[:, layout.bone_parents], axis=-1)
    rad = np.broadcast_to(np.asarray(radius, np.float32), (layout.n_bones,))
    f[..., :3, 0] *= rad[None, :, None]
    f[..., :3, 2] *= rad[None, :, None]
    f[..., :3, 1] *= length[..., None]
    return f


def rigid_inverse(m: np.ndarray) -> np.ndarray:
    """Inverse of rigid 4x4 transforms (..., 4, 4)."""
    out = np.zeros_like(m)
    rt = np.swapaxes(m[..., :3, :3], -1, -2)
    out[..., :3, :3] = rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", rt, m[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def skinning_matrices(layout: BoneLayout, joints: np.ndarray, rest_inverse: np.ndarray) -> np.ndarray:
    """(N, B, 4, 4) ``F_cur @ inv(F_rest)``; ``rest_inverse`` = rigid_inverse(bone_frames(layout, rest))[0]."""
    return np.matmul(bone_frames(layout, joints), rest_inverse[None])
