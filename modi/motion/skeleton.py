"""The kinematic skeleton a model is trained on, built from any BVH hierarchy.

A root joint with exactly one child (Bandai-Namco's static ``joint_Root`` above ``Hips``) is
folded into that child: the child becomes the root and its global transform absorbs the folded
joint's, so forward kinematics is unchanged and no entity is a constant identity.
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass, field

import numpy as np

from modi.errors import SkeletonError

_LEFT = re.compile(r"(^|[^a-z])(l|left)([^a-z]|$)|^left|left$|_l$|\.l$", re.I)
_RIGHT = re.compile(r"(^|[^a-z])(r|right)([^a-z]|$)|^right|right$|_r$|\.r$", re.I)
_FOOT = re.compile(r"foot|ankle", re.I)
_TOE = re.compile(r"toe", re.I)


def _side(name: str) -> str | None:
    n = name.replace("Left", "left_").replace("Right", "right_")
    if _LEFT.search(n):
        return "L"
    if _RIGHT.search(n):
        return "R"
    return None


def find_feet(names: list[str]) -> tuple[int, int]:
    """Indices of the (left, right) foot joints, found by name (foot/ankle, else toe)."""
    for pattern in (_FOOT, _TOE):
        found: dict[str, int] = {}
        for i, name in enumerate(names):
            if pattern.search(name) and not (pattern is _FOOT and _TOE.search(name)):
                side = _side(name)
                if side and side not in found:
                    found[side] = i
        if "L" in found and "R" in found:
            return found["L"], found["R"]
    raise SkeletonError(
        "could not find a left and a right foot joint by name (looked for 'foot'/'ankle'/'toe' with an "
        f"L/R marker) among: {', '.join(names)}"
    )


@dataclass
class Skeleton:
    """Joint names, parents and offsets (BVH units) of the model's kinematic tree.

    names (J,), parents (J,) with parents[0] = -1 and parents[j] < j, offsets (J, 3) in the
    parent's frame (offsets[0] unused), feet = (left, right) joint indices, rotation_order used
    when writing BVH, unit_to_metre converts BVH units to metres (0.01 for centimetres).
    """

    names: list[str]
    parents: np.ndarray
    offsets: np.ndarray
    feet: tuple[int, int]
    rotation_order: str = "ZXY"
    unit_to_metre: float = 0.01
    end_sites: dict[int, np.ndarray] = field(default_factory=dict)

    def __post_init__(self):
        self.parents = np.asarray(self.parents, dtype=np.int64)
        self.offsets = np.asarray(self.offsets, dtype=np.float64).reshape(-1, 3)
        n = len(self.names)
        if self.parents.shape != (n,) or self.offsets.shape != (n, 3):
            raise SkeletonError(f"skeleton arrays disagree: {n} names, parents {self.parents.shape}, "
                                f"offsets {self.offsets.shape}")
        if n == 0 or self.parents[0] != -1 or any(not 0 <= p < j for j, p in enumerate(self.parents) if j):
            raise SkeletonError("parents must start with -1 and list each parent before its child")
        self.feet = (int(self.feet[0]), int(self.feet[1]))

    @property
    def num_joints(self) -> int:
        return len(self.names)

    def children(self, j: int) -> list[int]:
        return [int(c) for c in np.nonzero(self.parents == j)[0]]

    @property
    def toes(self) -> tuple[int, int]:
        """(left, right) toe joints: each foot's first child, else the foot itself."""
        left, right = (next(iter(self.children(f)), f) for f in self.feet)
        return left, right

    def leg_length(self) -> float:
        """Shin length: the offset of the foot joint (knee to ankle), BVH units, mean of both feet."""
        return float(np.mean([np.linalg.norm(self.offsets[f]) for f in self.feet]))

    def signature(self) -> str:
        """A stable string identifying the topology (names + parents) for compatibility checks."""
        return json.dumps([self.names, self.parents.tolist()])

    def to_dict(self) -> dict:
        return {
            "names": list(self.names),
            "parents": self.parents.tolist(),
            "offsets": self.offsets.tolist(),
            "feet": list(self.feet),
            "rotation_order": self.rotation_order,
            "unit_to_metre": self.unit_to_metre,
            "end_sites": {str(k): np.asarray(v).tolist() for k, v in self.end_sites.items()},
        }

    @classmethod
    def from_dict(cls, d: dict) -> "Skeleton":
        try:
            return cls(
                names=list(d["names"]), parents=d["parents"], offsets=d["offsets"], feet=tuple(d["feet"]),
                rotation_order=d.get("rotation_order", "ZXY"), unit_to_metre=float(d.get("unit_to_metre", 0.01)),
                end_sites={int(k): np.asarray(v, dtype=np.float64) for k, v in d.get("end_sites", {}).items()},
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise SkeletonError(f"malformed skeleton description: {exc}") from exc

    @classmethod
    def from_bvh(cls, data, fold_root: bool = True, unit_to_metre: float | None = None) -> "Skeleton":
        """Build from a :class:`modi.io.bvh.BVHData`; offsets of non-root joints come from their
        translation (position channels where present, else OFFSET), averaged over frames."""
        names = list(data.names)
        parents = np.asarray(data.parents, dtype=np.int64)
        trans = data.positions() if data.num_frames else np.asarray(data.offsets)[None]
        offsets = trans.mean(axis=0)
        start = folded_prefix(parents) if fold_root else 0
        keep = list(range(start, len(names)))
        new_parents = np.array([-1] + [int(parents[j]) - start for j in keep[1:]], dtype=np.int64)
        new_offsets = offsets[keep].copy()
        new_offsets[0] = 0.0
        new_names = [names[j] for j in keep]
        order = next((data.rotation_order(j) for j in keep if data.rotation_order(j)), "ZXY")
        ends = {j - start: np.asarray(v) for j, v in data.end_sites.items() if j >= start}
        if unit_to_metre is None:
            unit_to_metre = guess_unit_to_metre(new_offsets, new_parents)
        return cls(new_names, new_parents, new_offsets, find_feet(new_names), order, unit_to_metre, ends)


def folded_prefix(parents: np.ndarray) -> int:
    """How many leading joints form a single-child chain above the real root (0 or more)."""
    start = 0
    while True:
        kids = np.nonzero(parents == start)[0]
        if len(kids) == 1 and np.any(parents == kids[0]):
            start = int(kids[0])
        else:
            return start


def guess_unit_to_metre(offsets: np.ndarray, parents: np.ndarray) -> float:
    """Guess BVH units from the skeleton size: total bone length ~ 5 m human -> metres, else cm/inch."""
    total = float(np.linalg.norm(offsets[1:], axis=1).sum())
    if total < 20:
        return 1.0
    if total > 2000:
        return 0.001
    return 0.01
