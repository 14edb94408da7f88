"""What a frame shows (``SceneFrame``), how it looks (``Look``) and per-skeleton static assets."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import RenderError
from .mannequin import build_mannequin
from .skeleton_pose import BoneLayout

PALETTE = np.array([
    (0.90, 0.45, 0.25), (0.25, 0.55, 0.90), (0.35, 0.72, 0.38), (0.88, 0.70, 0.22),
    (0.62, 0.42, 0.85), (0.22, 0.72, 0.72), (0.90, 0.40, 0.60), (0.60, 0.60, 0.62),
], np.float32)  # fmt: skip


@dataclass
class Look:
    """Colours and sizes of the scene (linear-ish RGB in [0, 1])."""

    zenith: tuple = (0.36, 0.53, 0.78)
    horizon: tuple = (0.80, 0.85, 0.90)
    ground: tuple = (0.66, 0.67, 0.69)
    grid: tuple = (0.44, 0.46, 0.50)
    light_color: tuple = (0.95, 0.92, 0.86)
    ambient_sky: tuple = (0.42, 0.46, 0.52)
    ambient_ground: tuple = (0.26, 0.24, 0.23)
    contact: tuple = (1.0, 0.80, 0.15)
    select: tuple = (1.0, 1.0, 1.0)
    ghost: tuple = (0.85, 0.92, 1.0, 0.38)
    overlay: tuple = (0.0, 0.95, 1.0)  # cyan: unlike the orange default and every palette colour
    bone_radius: float = 0.022
    joint_radius: float = 0.034
    head_radius: float = 0.085
    contact_radius: float = 0.13


@dataclass
class SceneFrame:
    """One frame of N characters sharing a skeleton (metres, Y up)."""

    joints: np.ndarray  # (N, J, 3) float32
    parents: np.ndarray  # (J,)
    style: str = "stick"  # 'stick' | 'skinned'
    colors: np.ndarray | None = None  # (N, 3) in [0, 1]
    contacts: np.ndarray | None = None  # (N, 2) bool or float in [0, 1]
    foot_joints: np.ndarray | None = None  # (2,) joint indices that ``contacts`` refers to
    trail: np.ndarray | None = None  # (N, K, 3) root trail, oldest first
    ghost: np.ndarray | None = None  # (G, J, 3) or (J, 3): overlaid semi-transparent skeletons
    overlay: np.ndarray | None = None  # (K, J, 3) or (J, 3): bright stick figures drawn over everything
    selected: int | None = None
    joint_names: tuple | None = None  # improves the mannequin's proportions (head, hands, torso)
    rest: np.ndarray | None = None  # (J, 3) rest pose for skinning; default: character 0 now

    def checked_joints(self) -> np.ndarray:
        """(N, J, 3) float32 (N may be 0 for an empty scene); RenderError on bad shapes or style."""
        nj = len(self.parents)
        j = np.asarray(self.joints, np.float32)
        if j.ndim == 2:
            j = j[None]
        if j.ndim != 3 or j.shape[2] != 3 or (j.shape[1] != nj and j.shape[0] > 0):
            raise RenderError(f"SceneFrame.joints must be (N, J={nj}, 3), got {np.shape(self.joints)}")
        if not np.all(np.isfinite(j)):
            raise RenderError("SceneFrame.joints contains NaN or inf")
        if self.style not in ("stick", "skinned"):
            raise RenderError(f"SceneFrame.style must be 'stick' or 'skinned', got {self.style!r}")
        return j.reshape(-1, nj, 3)

    def checked_ghost(self) -> np.ndarray:
        """(G, J, 3) float32, G = 0 when there is no ghost."""
        return self._skeletons("ghost")

    def checked_overlay(self) -> np.ndarray:
        """(K, J, 3) float32, K = 0 when there is no overlay."""
        return self._skeletons("overlay")

    def _skeletons(self, name: str) -> np.ndarray:
        value = getattr(self, name)
        if value is None:
            return np.zeros((0, len(self.parents), 3), np.float32)
        g = np.asarray(value, np.float32)
        if g.shape[-2:] != (len(self.parents), 3) or not np.all(np.isfinite(g)):
            raise RenderError(f"SceneFrame.{name} must be finite, (G, J={len(self.parents)}, 3) or (J, 3), got {g.shape}")
        return g.reshape(-1, len(self.parents), 3)

    def rgba(self) -> np.ndarray:
        """(N, 4) per-character colours (default palette), alpha 1."""
        n = len(self.checked_joints())
        rgb = PALETTE[np.arange(n) % len(PALETTE)] if self.colors is None else np.asarray(self.colors, np.float32)
        if rgb.shape != (n, 3):
            raise RenderError(f"SceneFrame.colors must be (N={n}, 3), got {rgb.shape}")
        return np.concatenate([np.clip(rgb, 0, 1), np.ones((n, 1), np.float32)], 1).astype(np.float32)


class SkeletonAssets:
    """Per-skeleton static data: bone layout, mannequin meshes (built lazily), joint sphere sizes."""

    def __init__(self, parents, rest, names, look: "Look"):
        self.parents = np.asarray(parents, np.int64)
        self.rest = np.asarray(rest, np.float32)
        self.names = names
        self.layout = BoneLayout.from_rest(self.parents, self.rest)
        self.meshes = None
        ends = np.zeros(len(self.parents), bool)
        ends[self.layout.bones] = ends[self.layout.bone_parents] = True
        self.joint_mask = ends
        self.joint_radius = np.full(len(self.parents), look.joint_radius, np.float32)
        if names is not None:
            for j, name in enumerate(names):
                if "head" in name.lower() and not np.any(self.parents == j):
                    self.joint_radius[j] = look.head_radius

    def matches(self, parents, joints0, names) -> bool:
        if names != self.names or len(parents) != len(self.parents) or np.any(np.asarray(parents) != self.parents):
            return False
        lb = self.layout
        cur = np.linalg.norm(joints0[lb.bones] - joints0[lb.bone_parents], axis=-1)
        return bool(np.all(np.abs(cur - lb.rest_lengths) <= 0.1 * lb.rest_lengths + 0.01))

    def mannequins(self) -> list:
        """[detailed, low-poly] meshes plus shadow-proxy joint radii (built on first use)."""
        if self.meshes is None:
            args = (self.parents, self.rest, self.names, self.layout)
            self.meshes = [build_mannequin(*args), build_mannequin(*args, segments=6, cap_rings=1, leaf_level=0)]
            r = self.joint_radius.copy()
            lb, br = self.layout, self.meshes[0].bone_radius
            np.maximum.at(r, lb.bones, br)
            np.maximum.at(r, lb.bone_parents, br)
            self.proxy_joint_radius = r
        return self.meshes

    @classmethod
    def for_frame(cls, current: "SkeletonAssets | None", frame: "SceneFrame", poses: np.ndarray,
                  look: "Look") -> "SkeletonAssets":
        """Reuse ``current`` while the skeleton (topology, names, bone lengths within 10 %) is the same;
        otherwise build new assets with rest pose ``frame.rest`` or ``poses[0]``."""
        names = tuple(frame.joint_names) if frame.joint_names is not None else None
        rest_given = frame.rest is not None
        if current is not None and current.matches(frame.parents, poses[0], names) and (
            not rest_given or np.array_equal(np.asarray(frame.rest, np.float32), current.rest)
        ):
            return current
        return cls(frame.parents, frame.rest if rest_given else poses[0], names, look)
