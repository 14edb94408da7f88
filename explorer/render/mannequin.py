"""Low-poly indexed meshes (pure numpy): unit shapes for instancing and a skinned capsule mannequin.

Every builder returns float32 positions/normals and uint32 triangle indices (counter-clockwise
seen from outside).  The mannequin lives in the rest pose's world space; each vertex has two bone
indices (into ``BoneLayout.bones``) and weights for linear-blend skinning: vertices near a bone's
start blend with the bone that ends at that joint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .skeleton_pose import BoneLayout


# ----------------------------------------------------------------------------- unit shapes
def icosphere(level: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Unit sphere: level 0 = 12 vertices / 20 triangles, level 1 = 42 / 80. Normals = positions."""
    t = (1.0 + 5.0**0.5) / 2.0
    v = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t),
         (0, -1, -t), (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]  # fmt: skip
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2),
         (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5),
         (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]  # fmt: skip
    verts = [np.array(p, np.float64) / np.linalg.norm(p) for p in v]
    for _ in range(level):
        cache: dict[tuple[int, int], int] = {}

        def mid(a: int, b: int) -> int:
            key = (min(a, b), max(a, b))
            if key not in cache:
                m = verts[a] + verts[b]
                verts.append(m / np.linalg.norm(m))
                cache[key] = len(verts) - 1
            return cache[key]

        f = [tri for a, b, c in f for tri in ((a, mid(a, b), mid(c, a)), (b, mid(b, c), mid(a, b)),
                                               (c, mid(c, a), mid(b, c)), (mid(a, b), mid(b, c), mid(c, a)))]  # fmt: skip
    return np.asarray(verts, np.float32), np.asarray(f, np.uint32)


def octahedron() -> tuple[np.ndarray, np.ndarray]:
    """Unit octahedron (6 vertices, 8 triangles): the cheapest 'sphere' for distant joints."""
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float32)
    f = [(0, 2, 4), (4, 2, 1), (1, 2, 5), (5, 2, 0), (4, 3, 0), (1, 3, 4), (5, 3, 1), (0, 3, 5)]
    return v, np.asarray(f, np.uint32)


def prism(segments: int = 6, caps: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit cylinder along +Y (y in [0, 1], radius 1) with smooth side normals; optional flat caps."""
    ang = np.arange(segments) * 2.0 * np.pi / segments
    ring = np.stack([np.cos(ang), np.zeros(segments), -np.sin(ang)], -1)  # CCW seen from +Y
    pos = np.concatenate([ring, ring + [0, 1, 0]])
    nrm = np.concatenate([ring, ring])
    i = np.arange(segments)
    j = (i + 1) % segments
    tris = [np.stack([i, j, j + segments], -1), np.stack([i, j + segments, i + segments], -1)]
    if caps:
        base = len(pos)
        pos = np.concatenate([pos, ring, ring + [0, 1, 0], [[0, 0, 0], [0, 1, 0]]])
        nrm = np.concatenate([nrm, np.tile([0, -1, 0], (segments, 1)), np.tile([0, 1, 0], (segments, 1)), [[0, -1, 0], [0, 1, 0]]])
        c0, c1 = base + 2 * segments, base + 2 * segments + 1
        tris += [np.stack([np.full(segments, c0), base + j, base + i], -1),
                 np.stack([np.full(segments, c1), base + segments + i, base + segments + j], -1)]  # fmt: skip
    return pos.astype(np.float32), nrm.astype(np.float32), np.concatenate(tris).astype(np.uint32)


def box() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit box x, z in [-1, 1], y in [0, 1]; flat normals (24 vertices, 12 triangles)."""
    pos, nrm, idx = [], [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            n = np.zeros(3)
            n[axis] = sign
            u = np.roll(n, 1) if sign > 0 else np.roll(n, 2)  # two tangents, chosen so (u, v, n) is right-handed
            v = np.cross(n, u)
            base = len(pos)
            for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                pos.append(n + a * u + b * v)
                nrm.append(n)
            idx += [(base, base + 1, base + 2), (base, base + 2, base + 3)]
    p = np.asarray(pos)
    p[:, 1] = (p[:, 1] + 1.0) / 2.0
    return p.astype(np.float32), np.asarray(nrm, np.float32), np.asarray(idx, np.uint32)


def _grid_indices(n_rings: int, segments: int, offset: int = 0) -> np.ndarray:
    """Triangles between consecutive rings of a tube (rings ordered along the axis)."""
    r = np.arange(n_rings - 1)[:, None]
    s = np.arange(segments)[None, :]
    a = offset + r * segments + s
    b = offset + r * segments + (s + 1) % segments
    c, d = a + segments, b + segments
    return np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])


def capsule(length: float, r0: float, r1: float, segments: int = 8, cap_rings: int = 2,
            body_stations=(0.0, 1.0)) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Capsule along +Y from y = 0 (radius r0) to y = length (radius r1).

    Returns positions, normals, indices and the local y of every vertex (for skin weights).
    ``body_stations`` are fractions of the length where the straight part gets rings."""
    lat = np.linspace(-np.pi / 2, 0.0, cap_rings + 2)[1:-1]  # excluding pole and equator
    rings = [(r0 * np.sin(a), r0 * np.cos(a), np.cos(a), np.sin(a)) for a in lat]  # (y, radius, n_r, n_y)
    rings += [(f * length, r0 + (r1 - r0) * f, 1.0, 0.0) for f in body_stations]
    rings += [(length + r1 * np.sin(-a), r1 * np.cos(a), np.cos(a), -np.sin(a)) for a in lat[::-1]]
    ang = np.arange(segments) * 2.0 * np.pi / segments
    cs, sn = np.cos(ang), -np.sin(ang)
    pos = [[0.0, -r0, 0.0]]
    nrm = [[0.0, -1.0, 0.0]]
    for y, rad, nr, ny in rings:
        pos += [[rad * c, y, rad * s] for c, s in zip(cs, sn)]
        nrm += [[nr * c, ny, nr * s] for c, s in zip(cs, sn)]
    pos.append([0.0, length + r1, 0.0])
    nrm.append([0.0, 1.0, 0.0])
    n = len(rings)
    s = np.arange(segments)
    top = 1 + n * segments
    idx = np.concatenate([
        np.stack([np.zeros(segments, int), 1 + (s + 1) % segments, 1 + s], -1),
        _grid_indices(n, segments, 1),
        np.stack([np.full(segments, top), top - segments + s, top - segments + (s + 1) % segments], -1),
    ])  # fmt: skip
    pos = np.asarray(pos, np.float32)
    return pos, np.asarray(nrm, np.float32), idx.astype(np.uint32), pos[:, 1].copy()


# ----------------------------------------------------------------------------- mannequin
# child-joint name fragment -> (start radius, end radius, width factor across the body)
PROFILE = (
    ("upperarm", (0.052, 0.048, 1.0)), ("lowerarm", (0.048, 0.04, 1.0)), ("hand", (0.04, 0.032, 1.0)),
    ("shoulder", (0.06, 0.06, 1.0)), ("upperleg", (0.09, 0.085, 1.0)), ("lowerleg", (0.078, 0.058, 1.0)),
    ("foot", (0.055, 0.042, 1.0)), ("toe", (0.042, 0.036, 1.25)), ("spine", (0.1, 0.105, 1.45)),
    ("chest", (0.105, 0.115, 1.45)), ("neck", (0.115, 0.07, 1.5)), ("head", (0.05, 0.045, 1.0)),
)  # fmt: skip
# leaf-joint name fragment -> (ellipsoid radii across / along / front-back, centre offset along the bone)
LEAF_PROFILE = (
    ("head", ((0.085, 0.105, 0.095), 0.05)), ("hand", ((0.022, 0.065, 0.04), 0.055)),
    ("toe", ((0.04, 0.035, 0.03), 0.01)),
)  # fmt: skip


@dataclass
class MannequinMesh:
    positions: np.ndarray  # (V, 3) float32, rest pose world space
    normals: np.ndarray  # (V, 3) float32
    bone_ids: np.ndarray  # (V, 2) int32 into layout.bones
    weights: np.ndarray  # (V, 2) float32, rows sum to 1
    indices: np.ndarray  # (T*3,) uint32
    layout: BoneLayout
    bone_radius: np.ndarray  # (B,) mean capsule radius (for shadow proxies)

    @property
    def n_vertices(self) -> int:
        return len(self.positions)

    @property
    def n_triangles(self) -> int:
        return len(self.indices) // 3


def _lookup(table, name: str | None):
    if name is None:
        return None
    low = name.lower()
    for key, value in table:
        if key in low:
            return value
    return None


def _axes(d: np.ndarray, lateral: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cross-section axes (u across the body, w front-back) perpendicular to the bone direction d."""
    u = lateral - (lateral @ d) * d
    if np.linalg.norm(u) < 0.3:
        helper = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        u = np.cross(d, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(u, d)


def build_mannequin(parents, rest: np.ndarray, names=None, layout: BoneLayout | None = None,
                    segments: int = 8, cap_rings: int = 2, leaf_level: int = 1) -> MannequinMesh:
    """Capsule per drawn bone (+ ellipsoids for head / hands / toes when ``names`` say so).

    Defaults give ~1.4k vertices for a 22-joint humanoid; ``segments=6, cap_rings=1, leaf_level=0``
    gives a ~0.6k-vertex level of detail for distant crowds."""
    rest = np.asarray(rest, np.float64)
    layout = layout or BoneLayout.from_rest(parents, rest)
    lateral = np.array([1.0, 0.0, 0.0])
    if layout.lateral is not None:
        lv = rest[layout.lateral[0]] - rest[layout.lateral[1]]
        lv[1] = 0.0
        if np.linalg.norm(lv) > 1e-6:
            lateral = lv / np.linalg.norm(lv)
    parents = np.asarray(parents)
    child_count = np.bincount(parents[parents >= 0], minlength=len(parents))
    sphere_p, sphere_i = icosphere(leaf_level)
    P, N, ids, W, I, radii = [], [], [], [], [], []
    base = 0
    for b, (j, p) in enumerate(zip(layout.bones, layout.bone_parents)):
        vec = rest[j] - rest[p]
        length = float(np.linalg.norm(vec))
        d = vec / length if length > 1e-6 else np.array([0.0, 1.0, 0.0])
        name = names[j] if names is not None else None
        prof = _lookup(PROFILE, name) or (*(float(np.clip(0.1 * length + 0.02, 0.025, 0.07)),) * 2, 1.0)
        r0, r1, wide = prof
        radii.append((r0 + r1) / 2.0)
        u, w = _axes(d, lateral)
        zone = min(1.5 * r0, 0.45 * length)
        stations = (0.0, zone / length, 1.0) if length > 1e-6 else (0.0, 1.0)
        cp, cn, ci, y = capsule(max(length, 1e-4), r0, r1, segments, cap_rings, stations)
        frame = np.stack([u * wide, d, w], -1)  # local (x, y, z) -> world, x widened across the body
        P.append(rest[p] + cp @ frame.T)
        nl = cn / np.array([wide, 1.0, 1.0])
        nw = nl @ np.stack([u, d, w], -1).T
        N.append(nw / np.linalg.norm(nw, axis=1, keepdims=True))
        pb = layout.parent_bone[b]
        wp = 0.5 * np.clip(1.0 - y / max(zone, 1e-6), 0.0, 1.0) if pb >= 0 else np.zeros(len(y))
        ids.append(np.stack([np.full(len(y), b), np.full(len(y), max(pb, 0))], -1))
        W.append(np.stack([1.0 - wp, wp], -1))
        I.append(ci + base)
        base += len(cp)
        leaf = _lookup(LEAF_PROFILE, name) if child_count[j] == 0 else None
        if child_count[j] == 0 and (leaf is not None or names is None):
            (rx, ry, rz), off = leaf if leaf is not None else ((r1 * 1.15,) * 3, 0.0)
            centre = rest[j] + d * off
            axes = np.stack([u, d, w], -1)
            P.append(centre + (sphere_p * [rx, ry, rz]) @ axes.T)
            nw = (sphere_p / [rx, ry, rz]) @ axes.T
            N.append(nw / np.linalg.norm(nw, axis=1, keepdims=True))
            ids.append(np.tile([b, b], (len(sphere_p), 1)))
            W.append(np.tile([1.0, 0.0], (len(sphere_p), 1)))
            I.append(sphere_i + base)
            base += len(sphere_p)
    return MannequinMesh(
        positions=np.concatenate(P).astype(np.float32),
        normals=np.concatenate(N).astype(np.float32),
        bone_ids=np.concatenate(ids).astype(np.int32),
        weights=np.concatenate(W).astype(np.float32),
        indices=np.concatenate(I).reshape(-1).astype(np.uint32),
        layout=layout,
        bone_radius=np.asarray(radii, np.float32),
    )
