"""Retarget a BVH on a foreign skeleton (CMU, Mixamo, A-pose rigs ...) onto the model's skeleton.

1. **Map joints.** Each model joint gets a source joint: the model's own names, else the best
   name preset (:mod:`modi.motion.retarget_presets`), else, when no preset fits, roles found from
   the hierarchy and the rest pose (:func:`guess_roles`). A mapping file (JSON object, model
   joint -> file joint or null) overrides any of them. Unmapped model joints keep their rest pose
   relative to their parent; unmapped source joints are absorbed (their rotations are part of
   the source globals the mapped joints copy).
2. **Rest alignment.** Per mapped model joint a constant rotation ``A`` takes its rest bone
   directions (towards its mapped children) onto the source's (one direction: the shortest arc;
   several: :func:`align_branches`), so T-pose vs A-pose and other bone axes cancel:
   ``target global = W @ source global @ A`` keeps every bone's world direction (``W`` turns a
   Z-up file Y-up).
3. **Root and floor.** The root trajectory is scaled by the ratio of leg lengths (thigh + shin)
   and shifted vertically so the clip's lowest foot height scales with it.

Frame-rate resampling and contacts are left to :func:`modi.motion.representation.bvh_to_clip`.
"""
from __future__ import annotations

import json
import re
import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from modi.errors import SkeletonError
from modi.motion.kinematics import forward_kinematics
from modi.motion.retarget_presets import LIMBS, PRESETS, REQUIRED
from modi.motion.rotations import euler_to_matrix, matrix_to_quat, quat_continuity
from modi.motion.skeleton import Skeleton

EPS = 1e-6
MAP_FORMAT = 'a JSON object {"model joint": "file joint", ...}'
_LEFT = re.compile(r"(^|[^a-z])(l|left)([^a-z]|$)|^left|left$|_l$|\.l$", re.IGNORECASE)
_RIGHT = re.compile(r"(^|[^a-z])(r|right)([^a-z]|$)|^right|right$|_r$|\.r$", re.IGNORECASE)


# --- kinematics of a parsed BVH ------------------------------------------------------------------
def bvh_globals(data) -> tuple[np.ndarray, np.ndarray]:
    """Global rotations (F, J, 3, 3) and positions (F, J, 3) of every joint of a BVHData."""
    roots = [n for n, p in zip(data.names, data.parents) if p < 0]
    if len(roots) > 1:
        raise SkeletonError(f"{data.source}: {len(roots)} ROOT hierarchies ({', '.join(roots)}); one skeleton expected")
    angles = data.rotations_deg()
    n_frames, n_joints = angles.shape[:2]
    local = np.empty((n_frames, n_joints, 3, 3))
    orders = [data.rotation_order(j) or "XYZ" for j in range(n_joints)]
    for order in set(orders):
        idx = [j for j, o in enumerate(orders) if o == order]
        local[:, idx] = euler_to_matrix(angles[:, idx], order)
    trans = torch.as_tensor(data.positions())
    pos, rot = forward_kinematics(torch.as_tensor(local), trans, trans[:, 0], data.parents)
    return rot.numpy(), pos.numpy()


def rest_positions(offsets: np.ndarray, parents) -> np.ndarray:
    """World positions (J, 3) of the zero-rotation pose, root at the origin."""
    pos = np.zeros((len(parents), 3))
    for j in range(1, len(parents)):
        pos[j] = pos[parents[j]] + offsets[j]
    return pos


def bvh_rest_offsets(data) -> np.ndarray:
    """(J, 3) rest offsets: translation channels averaged over frames where present, else OFFSET."""
    return data.positions().mean(axis=0) if data.num_frames else np.asarray(data.offsets, dtype=np.float64)


def children_of(parents) -> list[list[int]]:
    kids: list[list[int]] = [[] for _ in parents]
    for j, p in enumerate(parents):
        if p >= 0:
            kids[p].append(j)
    return kids


# --- joint mapping -------------------------------------------------------------------------------
def plain_name(name: str) -> str:
    """Case-folded name without a namespace prefix: 'mixamorig1:LeftArm' -> 'leftarm'."""
    return name.rsplit(":", 1)[-1].strip().lower()


def preset_roles(names: list[str], preset: dict) -> dict[str, int]:
    """{role: joint index} of the roles whose preset name (or one of its alternatives) is in ``names``."""
    index = {}
    for i, n in enumerate(names):
        index.setdefault(plain_name(n), i)
    out = {}
    for role, alts in preset.items():
        for alt in (alts,) if isinstance(alts, str) else alts:
            if plain_name(alt) in index:
                out[role] = index[plain_name(alt)]
                break
    return out


def side_hint(name: str) -> str | None:
    n = plain_name(name).replace("left", "left_").replace("right", "right_")
    return "l" if _LEFT.search(n) else "r" if _RIGHT.search(n) else None


def subtree(kids: list[list[int]], j: int) -> list[int]:
    out, todo = [], [j]
    while todo:
        k = todo.pop()
        out.append(k)
        todo += kids[k]
    return out


def path_between(parents, top: int, low: int) -> list[int]:
    """Joints from ``top`` down to ``low`` inclusive ([] if ``low`` is not below ``top``)."""
    out = [low]
    while out[-1] != top:
        if out[-1] < 0:
            return []
        out.append(int(parents[out[-1]]))
    return out[::-1]


def bone_points(path: list[int], rest: np.ndarray) -> list[int]:
    """``path`` without zero-length bones: of joints at one place the last (which drives the bone) stays;
    the first joint (the anchor) always stays."""
    pts = [path[0]]
    for j in path[1:]:
        if np.linalg.norm(rest[j] - rest[pts[-1]]) < EPS:
            if len(pts) > 1:
                pts[-1] = j
        else:
            pts.append(j)
    return pts


def limb_roles(pts: list[int], rest: np.ndarray, parts: tuple[str, ...], side: str) -> dict[str, int]:
    """Roles along a chain ``pts`` (anchor first): the two consecutive longest bones are upper and lower
    limb (``parts`` = (before, upper, lower, end[, after]))."""
    lengths = np.linalg.norm(np.diff(rest[pts], axis=0), axis=1)  # bone i: pts[i] -> pts[i+1]
    if len(pts) < 4:
        return {}
    i = 1 + int(np.argmax(lengths[1:-1] + lengths[2:]))
    roles = {f"{parts[1]}_{side}": pts[i], f"{parts[2]}_{side}": pts[i + 1], f"{parts[3]}_{side}": pts[i + 2]}
    if i >= 2 and parts[0]:
        roles[f"{parts[0]}_{side}"] = pts[i - 1]
    if len(parts) > 4 and i + 3 < len(pts):
        roles[f"{parts[4]}_{side}"] = pts[i + 3]
    return roles


def order_sides(a: int, b: int, names: list[str], rest: np.ndarray) -> tuple[int, int]:
    """(left, right) of two joints: by name where both are marked, else left = larger x (BVH characters
    face +Z with Y up)."""
    hints = side_hint(names[a]), side_hint(names[b])
    if set(hints) == {"l", "r"}:
        return (a, b) if hints[0] == "l" else (b, a)
    return (a, b) if rest[a, 0] >= rest[b, 0] else (b, a)


def guess_roles(names: list[str], parents, rest: np.ndarray) -> dict[str, int]:
    """{role: joint} from the hierarchy and a standing rest pose (J, 3); {} when no humanoid is found.

    Hips: the first joint below the root with three or more branches; the branch with the most
    joints is the spine, the next two the legs. The highest leaf of the spine branch is the head,
    the two most lateral leaves the hands; the chest is where the arms meet."""
    kids = children_of(parents)
    hips = 0
    while len(kids[hips]) == 1:
        hips = kids[hips][0]
    if len(kids[hips]) < 3:
        return {}
    branches = sorted((subtree(kids, c) for c in kids[hips]), key=len, reverse=True)
    spine, legs = branches[0], branches[1:3]
    up = rest[spine].mean(axis=0) - rest[hips]
    if np.linalg.norm(up) < EPS:
        return {}
    up /= np.linalg.norm(up)
    roles = {"hips": hips}
    feet = [max(b, key=lambda j: np.linalg.norm(rest[j] - rest[hips])) for b in legs]
    for leaf, side in zip(order_sides(*feet, names, rest), "lr"):
        roles.update(limb_roles(bone_points(path_between(parents, hips, leaf), rest), rest,
                                ("", "thigh", "shin", "foot", "toe"), side))
    leaves = [j for j in spine if not kids[j]]
    head = max(leaves, key=lambda j: float(rest[j] @ up))
    lateral = rest[:, 0] - up[0] * (rest @ up)  # x with the up component removed
    left_leaf, right_leaf = max(leaves, key=lambda j: lateral[j]), min(leaves, key=lambda j: lateral[j])
    if len({head, left_leaf, right_leaf}) < 3:
        return roles
    left_leaf, right_leaf = order_sides(left_leaf, right_leaf, names, rest)
    up_left, up_right = path_between(parents, hips, left_leaf), path_between(parents, hips, right_leaf)
    common = [a for a, b in zip(up_left, up_right) if a == b]
    chest = common[-1]
    trunk = bone_points(path_between(parents, hips, chest), rest)
    neck = bone_points(path_between(parents, chest, head), rest)
    if chest == hips or len(neck) < 2:
        return roles
    roles.update({"chest": chest, "head": neck[-1]})
    if len(trunk) >= 3:
        roles["spine"] = trunk[-2]
    if len(neck) >= 3:
        roles["neck"] = neck[1]
    for leaf, side in ((left_leaf, "l"), (right_leaf, "r")):
        roles.update(limb_roles(bone_points(path_between(parents, chest, leaf), rest), rest,
                                ("collar", "upperarm", "forearm", "hand"), side))
    return roles


def model_roles(skeleton: Skeleton) -> dict[int, str]:
    """{model joint: role}: the best-fitting name preset, else the hierarchy guess."""
    best = max((preset_roles(skeleton.names, p) for p in PRESETS.values()), key=len)
    if not set(REQUIRED) <= set(best):
        guess = guess_roles(skeleton.names, skeleton.parents, rest_positions(skeleton.offsets, skeleton.parents))
        best = guess if len(guess) > len(best) else best
    return {j: role for role, j in best.items()}


@dataclass
class JointMap:
    """Which file joint drives each model joint.

    source (J,) int: the file joint per model joint, -1 where the model joint keeps its rest pose
    relative to its parent; ``how`` names the method; ``exact`` when every model joint is found
    under its own name (the clip is copied without retargeting)."""

    model_names: list[str]
    source_names: list[str]
    source: np.ndarray
    how: str
    exact: bool = False

    def describe(self, width: int = 120) -> list[str]:
        """A few lines saying how the joints were mapped: the method and counts, then model=file pairs."""
        if self.exact:
            n, m = len(self.model_names), len(self.source_names)
            return [f"joint map: the model's own joints ({n} of {m} file joints; nothing to retarget)"]
        mapped = [(t, self.source_names[s]) for t, s in zip(self.model_names, self.source) if s >= 0]
        filled = [t for t, s in zip(self.model_names, self.source) if s < 0]
        absorbed = len(self.source_names) - len({s for _, s in mapped})
        head = (f"joint map: {self.how}: {len(mapped)} of {len(self.model_names)} model joints mapped, "
                f"{absorbed} file joints absorbed")
        if filled:
            head += f", rest pose for {', '.join(filled)}"
        spaces = {s.rpartition(":")[0] for _, s in mapped}
        space = spaces.pop() + ":" if len(spaces) == 1 and all(":" in s for _, s in mapped) else ""
        if space:
            head += f" (file joints under {space!r})"
        pairs = ", ".join(t if t == s[len(space):] else f"{t}={s[len(space):]}" for t, s in mapped)
        return [head, *textwrap.wrap(pairs, width, initial_indent="  ", subsequent_indent="  ")]


def read_joint_map(path) -> dict[str, str | None]:
    """A mapping file: a JSON object, model joint name -> file joint name (or null to leave it unmapped)."""
    try:
        raw = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise SkeletonError(f"{path}: cannot read the mapping file ({exc.strerror or exc})") from None
    except (ValueError, UnicodeDecodeError) as exc:
        raise SkeletonError(f"{path}: not a JSON mapping file ({exc}); expected {MAP_FORMAT}") from None
    if not isinstance(raw, dict) or not all(isinstance(v, str) or v is None for v in raw.values()):
        raise SkeletonError(f"{path}: expected {MAP_FORMAT} (null leaves a joint unmapped)")
    return raw


def map_by_roles(roles: dict[int, str], found: dict[str, int], n: int) -> np.ndarray:
    src = np.full(n, -1, dtype=np.int64)
    for t, role in roles.items():
        src[t] = found.get(role, -1)
    return src


def required_joints(skeleton: Skeleton, roles: dict[int, str]) -> list[int]:
    """Model joints that must be mapped: the root, the feet and those with a required role."""
    need = {0, *skeleton.feet} | {t for t, r in roles.items() if r in REQUIRED}
    return sorted(need)


def auto_map(data, skeleton: Skeleton) -> tuple[np.ndarray, str, dict[int, str]]:
    """(source (J,), how, model roles): the model's names, else the best preset, else the hierarchy."""
    roles = model_roles(skeleton)
    need = required_joints(skeleton, roles)
    index = {plain_name(n): i for i, n in reversed(list(enumerate(data.names)))}
    candidates = [(np.array([index.get(plain_name(n), -1) for n in skeleton.names]), "the model's own names")]
    candidates += [(map_by_roles(roles, preset_roles(data.names, p), skeleton.num_joints), f"name preset {name!r}")
                   for name, p in PRESETS.items()]
    src, how = max(candidates, key=lambda c: (np.sum(c[0][need] >= 0), np.sum(c[0] >= 0)))
    if np.sum(src[need] >= 0) * 2 < len(need):
        rest = rest_positions(bvh_rest_offsets(data), data.parents)
        guess = map_by_roles(roles, guess_roles(list(data.names), data.parents, rest), skeleton.num_joints)
        if np.sum(guess[need] >= 0) > np.sum(src[need] >= 0):
            src, how = guess, "hierarchy and rest pose"
    return src, how, roles


def map_joints(data, skeleton: Skeleton, overrides: dict | None = None, where: str = "mapping") -> JointMap:
    """Map a BVHData's joints onto ``skeleton`` (see the module doc); ``overrides`` {model: file joint or None}
    from a mapping file (``where`` names it in errors). SkeletonError names an unmappable limb."""
    names = list(data.names)
    if not overrides and set(skeleton.names) <= set(names):
        index = {n: i for i, n in enumerate(names)}
        return JointMap(list(skeleton.names), names, np.array([index[n] for n in skeleton.names]),
                        "the model's own names", exact=True)
    src, how, roles = auto_map(data, skeleton)
    if overrides:
        src = apply_overrides(src, overrides, skeleton.names, names, where, data.source)
        how += f" + {len(overrides)} from {where}"
    check_required(src, skeleton, roles, data.source, how)
    return JointMap(list(skeleton.names), names, src, how)


def apply_overrides(src: np.ndarray, overrides: dict, model_names, file_names, where: str, source) -> np.ndarray:
    out = src.copy()
    model_index = {n: i for i, n in enumerate(model_names)}
    file_index = {n: i for i, n in enumerate(file_names)}
    for t, s in overrides.items():
        if t not in model_index:
            raise SkeletonError(f"{where}: {t!r} is not a model joint (the model's: {', '.join(model_names)})")
        if s is not None and s not in file_index:
            raise SkeletonError(f"{where}: {s!r} (for {t}) is not a joint of {source}")
        out[model_index[t]] = -1 if s is None else file_index[s]
    return out


def check_required(src: np.ndarray, skeleton: Skeleton, roles: dict[int, str], source, how: str) -> None:
    missing = [t for t in required_joints(skeleton, roles) if src[t] < 0]
    if not missing:
        return
    limb = next((name for name, parts in LIMBS.items() if roles.get(missing[0]) in parts), "body")
    unmapped = [skeleton.names[t] for t in range(skeleton.num_joints) if src[t] < 0]
    raise SkeletonError(
        f"{source}: cannot map the {limb} onto the model: no file joint for {skeleton.names[missing[0]]} "
        f"(by {how}; unmapped model joints: {', '.join(unmapped)}); give a mapping file, "
        f"`modi retarget IN.bvh --out OUT.bvh --map map.json` with map.json {MAP_FORMAT}")


# --- rest alignment ------------------------------------------------------------------------------
def shortest_arc(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(3, 3) rotation by the smallest angle taking direction u (3,) onto direction v (3,)."""
    u, v = u / np.linalg.norm(u), v / np.linalg.norm(v)
    axis, c = np.cross(u, v), float(u @ v)
    if c < -1 + 1e-9:  # opposite: half turn about any axis perpendicular to u
        p = np.eye(3)[np.argmin(np.abs(u))]
        axis = np.cross(u, p) / np.linalg.norm(np.cross(u, p))
        return 2 * np.outer(axis, axis) - np.eye(3)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + k + k @ k / (1 + c)


def fit_rotation(us: np.ndarray, vs: np.ndarray) -> np.ndarray:
    """(3, 3) rotation R best taking directions us (N, 3) onto vs (N, 3) (Kabsch on unit vectors);
    the shortest arc of the first pair when they do not span a plane."""
    a = us / np.linalg.norm(us, axis=1, keepdims=True)
    b = vs / np.linalg.norm(vs, axis=1, keepdims=True)
    u, s, vt = np.linalg.svd(b.T @ a)
    if len(a) < 2 or s[1] < 1e-6 * s[0]:
        return shortest_arc(a[0], b[0])
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def frame_rotation(a1: np.ndarray, a2: np.ndarray, b1: np.ndarray, b2: np.ndarray) -> np.ndarray | None:
    """(3, 3) rotation taking direction a1 exactly onto b1 and a2 into the plane of b1, b2 (None when
    a pair is parallel)."""
    def frame(p, q):
        e1 = p / np.linalg.norm(p)
        e2 = q - (q @ e1) * e1
        n = np.linalg.norm(e2)
        return None if n < 1e-6 * np.linalg.norm(q) or n < EPS else np.stack([e1, e2 / n, np.cross(e1, e2 / n)], 1)

    fa, fb = frame(a1, a2), frame(b1, b2)
    return None if fa is None or fb is None else fb @ fa.T


def align_branches(us: np.ndarray, vs: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """(3, 3) rotation taking a joint's model rest bones us (N, 3) onto the file's vs (N, 3).

    ``sizes`` (N,): joints in each model branch. One bone: the shortest arc. Two: the bigger branch
    exactly, the other in its plane. More: the biggest unpaired branch (the spine at the hips, the
    neck at the chest) exactly and the difference of the mirror pair (left - right hip or shoulder:
    equal branches, closest lengths) in its plane, so where a rig puts its hip or shoulder joints
    (forward, lower) does not tilt the body; Kabsch when there is no such pair."""
    if len(us) == 1:
        return shortest_arc(us[0], vs[0])
    lengths = np.linalg.norm(us, axis=1)
    if len(us) == 2:
        i, j = (0, 1) if sizes[0] >= sizes[1] else (1, 0)
        found = frame_rotation(us[i], us[j], vs[i], vs[j])
        return fit_rotation(us, vs) if found is None else found
    mirror = [(abs(lengths[i] - lengths[j]), i, j) for i in range(len(us)) for j in range(i + 1, len(us))
              if sizes[i] == sizes[j]]
    if mirror:
        _, i, j = min(mirror)
        rest = [k for k in range(len(us)) if k not in (i, j)]
        k = max(rest, key=lambda k: sizes[k])
        found = frame_rotation(us[k], us[i] - us[j], vs[k], vs[i] - vs[j])
        if found is not None:
            return found
    return fit_rotation(us, vs)


def end_vector(j: int, kids: list[list[int]], offsets: np.ndarray, end_sites: dict) -> np.ndarray:
    """The direction a leaf-like joint points in its rest pose: its End Site, else its children's mean."""
    site = end_sites.get(j)
    if site is not None and np.linalg.norm(site) > EPS:
        return np.asarray(site, dtype=np.float64)
    return offsets[kids[j]].mean(axis=0) if kids[j] else np.zeros(3)


def rest_alignment(skeleton: Skeleton, src: np.ndarray, src_offsets: np.ndarray, src_parents,
                   src_ends: dict) -> np.ndarray:
    """(J, 3, 3) per model joint: the rotation taking its rest bone directions onto the file's.

    A mapped joint's bones go to the mapped joints whose nearest mapped ancestor it is; a joint
    without any uses its End Site / children direction, else its nearest mapped ancestor's
    rotation (unmapped joints: identity, unused)."""
    parents = skeleton.parents
    t_rest = rest_positions(skeleton.offsets, parents)
    s_rest = rest_positions(src_offsets, src_parents)
    t_kids, s_kids = children_of(parents), children_of(src_parents)
    anchor = np.full(len(parents), -1)  # nearest mapped proper ancestor
    for j in range(1, len(parents)):
        p = parents[j]
        anchor[j] = p if src[p] >= 0 else anchor[p]
    out = np.repeat(np.eye(3)[None], len(parents), axis=0)
    for t in range(len(parents)):
        if src[t] < 0:
            continue
        pairs = [(t_rest[u] - t_rest[t], s_rest[src[u]] - s_rest[src[t]], len(subtree(t_kids, u)))
                 for u in range(len(parents)) if anchor[u] == t and src[u] >= 0]
        pairs = [p for p in pairs if np.linalg.norm(p[0]) > EPS and np.linalg.norm(p[1]) > EPS]
        if pairs:
            us, vs, sizes = (np.array(x) for x in zip(*pairs))
            out[t] = align_branches(us, vs, sizes)
            continue
        a = end_vector(t, t_kids, skeleton.offsets, skeleton.end_sites)
        b = end_vector(int(src[t]), s_kids, src_offsets, src_ends)
        if np.linalg.norm(a) > EPS and np.linalg.norm(b) > EPS:
            out[t] = shortest_arc(a, b)
        elif anchor[t] >= 0:
            out[t] = out[anchor[t]]
    return out


def snap_axis(v: np.ndarray) -> int:
    """Signed axis (+1..+3 / -1..-3 for x, y, z) nearest to v (3,)."""
    k = int(np.argmax(np.abs(v)))
    return (k + 1) * (1 if v[k] >= 0 else -1)


def world_rotation(rest_up: np.ndarray, motion_up: np.ndarray) -> np.ndarray:
    """(3, 3) turning the file's world Y-up: identity unless the rest pose and the motion agree on another
    up axis (a Z-up file)."""
    if min(np.linalg.norm(rest_up), np.linalg.norm(motion_up)) < EPS:
        return np.eye(3)
    axis = snap_axis(rest_up)
    if axis != snap_axis(motion_up) or axis == 2:
        return np.eye(3)
    v = np.zeros(3)
    v[abs(axis) - 1] = np.sign(axis)
    return np.diag([1.0, -1.0, -1.0]) if axis == -2 else shortest_arc(v, np.array([0.0, 1.0, 0.0]))


def leg_length(chain_rest: np.ndarray) -> float:
    """Summed bone lengths of a thigh -> shin -> foot chain of rest positions (K, 3)."""
    return float(np.linalg.norm(np.diff(chain_rest, axis=0), axis=1).sum())


def leg_scale(skeleton: Skeleton, src: np.ndarray, src_rest: np.ndarray) -> float:
    """Model leg length / file leg length (thigh + shin, between mapped joints, mean of both legs)."""
    t_rest = rest_positions(skeleton.offsets, skeleton.parents)
    ratios = []
    for foot in skeleton.feet:
        chain = [foot, int(skeleton.parents[foot])]
        chain.append(int(skeleton.parents[chain[-1]]))
        chain = [j for j in chain if j >= 0 and src[j] >= 0]
        t_len, s_len = leg_length(t_rest[chain]), leg_length(src_rest[src[chain]])
        if t_len > EPS and s_len > EPS:
            ratios.append(t_len / s_len)
    return float(np.mean(ratios)) if ratios else 1.0


# --- the retargeting -----------------------------------------------------------------------------
def target_globals(g_rot: np.ndarray, src: np.ndarray, align: np.ndarray, world: np.ndarray, parents) -> np.ndarray:
    """(F, J, 3, 3) model globals: ``world @ file global @ align`` where mapped, else the parent's."""
    out = np.empty((g_rot.shape[0], len(parents), 3, 3))
    for t, s in enumerate(src):
        if s >= 0:
            out[:, t] = world @ g_rot[:, s] @ align[t]
        else:
            out[:, t] = out[:, parents[t]] if t else np.eye(3)
    return out


def globals_to_local(glob: np.ndarray, parents) -> np.ndarray:
    """(F, J, 3, 3) globals -> locals (the root's stays global)."""
    local = glob.copy()
    local[:, 1:] = np.swapaxes(glob[:, parents[1:]], -1, -2) @ glob[:, 1:]
    return local


def retarget_bvh(data, skeleton: Skeleton, mapping=None) -> tuple[np.ndarray, np.ndarray, JointMap]:
    """A BVHData on any skeleton -> (quats (F, J, 4) local, root (F, 3), JointMap) on ``skeleton``, at the
    file's frame rate. ``mapping``: a JointMap, or overrides {model joint: file joint} for :func:`map_joints`."""
    jm = mapping if isinstance(mapping, JointMap) else map_joints(data, skeleton, mapping)
    if data.num_frames == 0:
        raise SkeletonError(f"{data.source}: the file has no frames")
    src = jm.source
    g_rot, g_pos = bvh_globals(data)
    s_offsets = bvh_rest_offsets(data)
    s_rest = rest_positions(s_offsets, data.parents)
    align = rest_alignment(skeleton, src, s_offsets, data.parents, data.end_sites)
    world = world_rotation(*up_evidence(skeleton, src, s_rest, g_pos))
    glob = target_globals(g_rot, src, align, world, skeleton.parents)
    local = globals_to_local(glob, skeleton.parents)
    scale = leg_scale(skeleton, src, s_rest)
    root = scale * g_pos[:, src[0]] @ world.T
    pos, _ = forward_kinematics(torch.as_tensor(local), torch.as_tensor(skeleton.offsets), torch.as_tensor(root),
                                skeleton.parents)
    low_src = (g_pos[:, src[list(skeleton.feet)]] @ world.T)[..., 1].min()
    low_tgt = pos.numpy()[:, list(skeleton.feet), 1].min()
    root[:, 1] += scale * low_src - low_tgt
    quats = quat_continuity(matrix_to_quat(local), axis=0)
    return quats, root, jm


def up_evidence(skeleton: Skeleton, src: np.ndarray, s_rest: np.ndarray, g_pos: np.ndarray):
    """The file's feet -> head direction (3,) in its rest pose and averaged over its frames (zeros without a
    mapped head)."""
    head = next((t for t, r in model_roles(skeleton).items() if r == "head"), -1)
    if head < 0 or src[head] < 0:
        return np.zeros(3), np.zeros(3)
    feet = src[list(skeleton.feet)]
    return (s_rest[src[head]] - s_rest[feet].mean(axis=0),
            (g_pos[:, src[head]] - g_pos[:, feet].mean(axis=1)).mean(axis=0))
