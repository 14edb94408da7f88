"""Left/right mirroring of motions: the joint map from the skeleton's names, checked against its
offsets, and the mirror of MoDi's representation (an exact involution).

World frame: Y up; the mirror is the reflection S = diag(-1, 1, 1) (x -> -x). Any vertical mirror
plane gives the same motions up to a turn about Y, so one fixed plane serves every skeleton.

Joint ``j`` goes to ``perm[j]`` (its left/right counterpart, or itself). BVH skeletons put each
joint's local frame where they like, so mirroring a global rotation G_j needs a per-joint axis
flip A_j (a diagonal reflection) with A_p o_{perm[c]} = o_c for every child c of p (offsets o in
the parent's frame): then G'_{perm[j]} = S G_j A_j gives FK positions P'_{perm[j]} = S P_j, and the
local rotations become L'_{perm[j]} = A_{parent(j)} L_j A_j (root: S L_0 A_0).
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from modi.errors import SkeletonError
from modi.motion.rotations import matrix_to_quat, quat_continuity, quat_to_matrix

S = np.diag([-1.0, 1.0, 1.0])
FLIPS = [np.diag(d) for d in ([-1.0, 1.0, 1.0], [1.0, -1.0, 1.0], [1.0, 1.0, -1.0])]
TOLERANCE = 0.05  # largest offset mismatch accepted, as a share of the bone's length

_SIDE_SWAPS = [(r"_L$", "_R"), (r"_R$", "_L"), (r"\.L$", ".R"), (r"\.R$", ".L"), (r"_l$", "_r"), (r"_r$", "_l"),
               (r"Left", "Right"), (r"Right", "Left"), (r"left", "right"), (r"right", "left"),
               (r"^L(?=[A-Z_])", "R"), (r"^R(?=[A-Z_])", "L"), (r"^l(?=[A-Z_])", "r"), (r"^r(?=[A-Z_])", "l"),
               (r"(?<=:)L(?=[A-Z])", "R"), (r"(?<=:)R(?=[A-Z])", "L")]


def counterpart_names(name: str) -> list[str]:
    """Names the left/right counterpart of ``name`` may have (none for a central joint)."""
    out = []
    for pattern, repl in _SIDE_SWAPS:
        other = re.sub(pattern, repl, name, count=1)
        if other != name and other not in out:
            out.append(other)
    return out


@dataclass(frozen=True)
class MirrorMap:
    """perm (J,) joint -> counterpart; flips (J, 3, 3) axis flips A_j; asymmetry: the largest
    offset mismatch found, as a share of that bone's length."""

    perm: np.ndarray
    flips: np.ndarray
    asymmetry: float

    @property
    def pairs(self) -> list[tuple[int, int]]:
        return [(j, int(k)) for j, k in enumerate(self.perm) if j < k]


def mirror_map(skeleton, tolerance: float = TOLERANCE) -> MirrorMap:
    """The mirror of ``skeleton`` (names paired by their side tokens, the pairing checked against
    the offsets); SkeletonError naming the joint when the names or offsets are not symmetric."""
    names, parents = list(skeleton.names), np.asarray(skeleton.parents)
    index = {n: i for i, n in enumerate(names)}
    perm = np.arange(len(names))
    for j, n in enumerate(names):
        candidates = counterpart_names(n)
        partner = next((index[c] for c in candidates if c in index), None)
        if partner is None and candidates:
            raise SkeletonError(f"{n}: a left/right joint without a pair (looked for {' or '.join(candidates)})")
        if partner is not None:
            perm[j] = partner
    if not np.array_equal(perm[perm], np.arange(len(names))):
        raise SkeletonError(f"{skeleton.signature()}: left/right joint names do not pair up one to one")
    for j in range(1, len(names)):
        if perm[parents[j]] != parents[perm[j]]:
            raise SkeletonError(f"{names[j]} and {names[perm[j]]} have parents that are not mirror images "
                                f"({names[parents[j]]}, {names[parents[perm[j]]]})")
    if perm[skeleton.feet[0]] != skeleton.feet[1]:
        raise SkeletonError(f"the feet {names[skeleton.feet[0]]} and {names[skeleton.feet[1]]} are not a mirror pair")
    children = [[c for c in range(len(names)) if parents[c] == p] for p in range(len(names))]
    ends = {int(k): np.asarray(v, np.float64) for k, v in (skeleton.end_sites or {}).items()}
    flips, worst = np.empty((len(names), 3, 3)), 0.0
    for j in range(len(names)):  # parents first; a pair shares one flip (A² = I serves both sides)
        if perm[j] < j:
            flips[j] = flips[perm[j]]
            continue
        pairs = [(skeleton.offsets[perm[c]], skeleton.offsets[c]) for c in children[j]]
        pairs += [(skeleton.offsets[c], skeleton.offsets[perm[c]]) for c in children[perm[j]]]
        if j in ends and perm[j] in ends:
            pairs += [(ends[perm[j]], ends[j]), (ends[j], ends[perm[j]])]
        tried = ([flips[parents[j]]] if j else []) + FLIPS
        errors = [max((np.linalg.norm(a @ src - dst) / max(np.linalg.norm(dst), 1e-9) for src, dst in pairs),
                      default=0.0) for a in tried]
        choice = next((i for i, e in enumerate(errors) if e <= tolerance), int(np.argmin(errors)))
        if errors[choice] > tolerance:
            raise SkeletonError(f"{names[j]}: its children's offsets are not a mirror image of "
                                f"{names[perm[j]]}'s (mismatch {errors[choice]:.0%} of the bone length)")
        flips[j], worst = tried[choice], max(worst, errors[choice])
    return MirrorMap(perm, flips, float(worst))


def mirror_quats(quats: np.ndarray, parents, mm: MirrorMap) -> np.ndarray:
    """Local rotations (..., T, J, 4) -> the mirrored motion's (..., T, J, 4), continuous in time.

    Each mirrored track keeps the sign of its source track's first w, so mirroring twice gives
    back the input exactly (not only the same rotations)."""
    q = np.asarray(quats, np.float64)
    rot = quat_to_matrix(q)
    left = np.concatenate([S[None], mm.flips[np.asarray(parents)[1:]]])  # (J, 3, 3): S for the root, A_parent
    out = np.empty_like(rot)
    out[..., mm.perm, :, :] = left @ rot @ mm.flips
    mirrored = quat_continuity(matrix_to_quat(out), axis=-3)
    sign = np.where(q[..., :1, :, :1] < 0, -1.0, 1.0)  # (..., 1, J, 1) per source track
    mirrored[..., mm.perm, :] *= sign
    return mirrored.astype(np.asarray(quats).dtype)


def mirror_representation(rep: np.ndarray, skeleton, mm: MirrorMap | None = None) -> np.ndarray:
    """(..., E, 4, T) raw representation (``modi.motion.representation``) -> its mirror image:
    joints and foot contacts swap sides, rotations reflect, the root's x velocity changes sign."""
    mm = mm or mirror_map(skeleton)
    rep = np.asarray(rep)
    j = skeleton.num_joints
    out = rep.copy()
    quats = np.moveaxis(rep[..., :j, :, :], -1, -3)  # (..., T, J, 4)
    out[..., :j, :, :] = np.moveaxis(mirror_quats(quats, skeleton.parents, mm), -3, -1)
    out[..., j, 0, :] = -rep[..., j, 0, :]
    out[..., j + 1, :, :], out[..., j + 2, :, :] = rep[..., j + 2, :, :], rep[..., j + 1, :, :]
    return out
