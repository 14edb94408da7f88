"""Motion attribute scores from forward-kinematics joint positions (MoDi reference §7.2).

Every score takes ``joints`` (B, T, J, 3) float positions in metres, Y up, sampled at ``fps``
(30 by default), and a :class:`JointRoles` (or the list of J joint names) and returns (B,)
float64. (T, J, 3) input is treated as B = 1. These scores label generated motions for the
InterFaceGAN-style SVM of :mod:`modi.latent.directions`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from modi.errors import ModiError, SkeletonError

__all__ = ["JointRoles", "ATTRIBUTES", "ATTRIBUTE_ALIASES", "score_attributes", "foot_contacts",
           "gradual_right_arm_lift", "right_elbow_angle", "right_wrist_verticality",
           "body_verticality", "root_speed", "turning_rate", "jump_height", "airtime",
           "crouch_depth", "hand_height", "foot_contact_ratio", "left_right_asymmetry"]

_UP = 1  # Y-up

# Normalised candidate names per role (lower case, alphanumerics only, namespace stripped).
# "{S}" = left/right, "{s}" = l/r; earlier candidates win.
_SIDED = {
    "clavicle": ["{S}shoulder", "shoulder{s}", "{S}collar", "{s}clavicle", "clavicle{s}",
                 "{s}collar", "{s}shoulder"],
    "upper_arm": ["{S}arm", "upperarm{s}", "{S}upperarm", "{s}upperarm", "arm{s}", "{s}arm"],
    "forearm": ["{S}forearm", "lowerarm{s}", "{S}lowerarm", "{s}forearm", "forearm{s}",
                "{s}lowerarm", "{S}elbow", "elbow{s}"],
    "hand": ["{S}hand", "hand{s}", "{s}hand", "{S}wrist", "wrist{s}"],
    "upper_leg": ["{S}upleg", "upperleg{s}", "{S}upperleg", "{s}upperleg", "{S}thigh",
                  "thigh{s}", "{s}thigh", "{S}hip", "hip{s}", "upleg{s}"],
    "lower_leg": ["{S}leg", "lowerleg{s}", "{S}lowerleg", "{s}lowerleg", "{S}shin",
                  "shin{s}", "{s}shin", "{S}knee", "knee{s}", "leg{s}"],
    "foot": ["{S}foot", "foot{s}", "{s}foot", "{S}ankle", "ankle{s}"],
    "toe": ["{S}toebase", "toes{s}", "{S}toes", "{S}toe", "toe{s}", "{s}toes", "{s}toe",
            "toebase{s}"],
}
_CENTRAL = {
    "root": ["jointroot", "root"],
    "hips": ["hips", "pelvis", "hip"],
    "spine": ["spine"],
    "chest": ["chest", "upperchest", "spine2", "spine1"],
    "neck": ["neck", "neck1"],
    "head": ["head"],
}
_OPTIONAL = {"root", "spine", "chest", "neck", "l_clavicle", "r_clavicle", "l_toe", "r_toe"}


def _role_candidates() -> dict[str, list[str]]:
    out = {k: list(v) for k, v in _CENTRAL.items()}
    for side, full in (("l", "left"), ("r", "right")):
        for part, pats in _SIDED.items():
            out[f"{side}_{part}"] = [p.format(S=full, s=side) for p in pats]
    return out


_CANDIDATES = _role_candidates()


def _norm(name: str) -> str:
    name = name.rsplit(":", 1)[-1].lower()
    name = re.sub(r"[^a-z0-9]", "", name)
    return name[len("mixamorig"):] if name.startswith("mixamorig") else name


@dataclass(frozen=True)
class JointRoles:
    """Joint index per semantic role, found from joint names.

    Roles: hips, head, l_/r_ upper_arm (shoulder joint), forearm (elbow), hand (wrist),
    upper_leg (hip joint), lower_leg (knee), foot (ankle) are required; root, spine, chest,
    neck, l_/r_ clavicle and toe are optional (absent -> not in ``index``).
    """

    names: tuple[str, ...]
    index: dict[str, int]

    @classmethod
    def from_names(cls, names: Sequence[str]) -> "JointRoles":
        """Match roles by case-insensitive patterns (Mixamo and project names).

        Raises SkeletonError naming every missing required role.
        """
        normed = [_norm(n) for n in names]
        first: dict[str, int] = {}
        for i, n in enumerate(normed):
            first.setdefault(n, i)
        index: dict[str, int] = {}
        for role, cands in _CANDIDATES.items():
            hit = next((first[c] for c in cands if c in first), None)
            if hit is not None:
                index[role] = hit
        missing = [r for r in _CANDIDATES if r not in index and r not in _OPTIONAL]
        if missing:
            raise SkeletonError(
                f"skeleton lacks joints for roles: {', '.join(missing)} "
                f"(joint names: {', '.join(names)})")
        return cls(tuple(names), index)

    def __getitem__(self, role: str) -> int:
        return self.index[role]

    def get(self, role: str) -> int | None:
        return self.index.get(role)


def _prep(joints, roles, min_frames: int = 1) -> tuple[np.ndarray, JointRoles]:
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim == 3:
        j = j[None]
    if j.ndim != 4 or j.shape[-1] != 3:
        raise ModiError(f"joints must be (B, T, J, 3), got shape {np.shape(joints)}")
    r = roles if isinstance(roles, JointRoles) else JointRoles.from_names(list(roles))
    if j.shape[2] != len(r.names):
        raise SkeletonError(f"joints have {j.shape[2]} joints but {len(r.names)} names were given")
    if j.shape[1] < min_frames:
        raise ModiError(f"need at least {min_frames} frames, got {j.shape[1]}")
    return j, r


def _p(j: np.ndarray, r: JointRoles, role: str) -> np.ndarray:
    return j[:, :, r[role]]


def _unit(v: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), eps)


def _chain_len(j: np.ndarray, r: JointRoles, roles: Sequence[str]) -> np.ndarray:
    """(B,) sum over consecutive available roles of the time-mean bone length."""
    pts = [_p(j, r, x) for x in roles if r.get(x) is not None]
    return sum(np.linalg.norm(a - b, axis=-1).mean(1) for a, b in zip(pts, pts[1:]))


def _head_to_ankle(j: np.ndarray, r: JointRoles) -> np.ndarray:
    """(B,) head→neck→chest→spine→hips length plus the mean of hips→hip→knee→ankle per leg."""
    spine = _chain_len(j, r, ["head", "neck", "chest", "spine", "hips"])
    legs = [_chain_len(j, r, ["hips", f"{s}_upper_leg", f"{s}_lower_leg", f"{s}_foot"])
            for s in "lr"]
    return spine + 0.5 * (legs[0] + legs[1])


def _speed(p: np.ndarray, fps: float) -> np.ndarray:
    """(B, T-1, ...) speed from (B, T, ..., 3) positions."""
    return np.linalg.norm(np.diff(p, axis=1), axis=-1) * fps


# ---------------------------------------------------------------------------------- scores
def gradual_right_arm_lift(joints, roles, window: int = 8, step: int = 4,
                           min_rise: float = 1e-3) -> np.ndarray:
    """Paper's "gradual right arm lifting" (grad).

    θ(t) = angle(elbow − shoulder, −Y) ∈ [0, π] (0 arm down, π arm straight up); m_w = mean of θ
    over window w (``window`` frames, hop ``step``); score = #{w ≥ 1 : m_w − m_{w−1} > min_rise}
    / (W − 1) ∈ [0, 1]. Needs T ≥ window + step.
    """
    j, r = _prep(joints, roles, min_frames=window + step)
    u = _unit(_p(j, r, "r_forearm") - _p(j, r, "r_upper_arm"))
    theta = np.arccos(np.clip(-u[..., _UP], -1.0, 1.0))                       # (B, T)
    means = np.lib.stride_tricks.sliding_window_view(theta, window, axis=1)[:, ::step].mean(-1)
    return (np.diff(means, axis=1) > min_rise).mean(axis=1)


def right_elbow_angle(joints, roles) -> np.ndarray:
    """Mean over t of the interior angle (degrees) between shoulder − elbow and wrist − elbow.

    180 = straight arm.
    """
    j, r = _prep(joints, roles)
    e = _p(j, r, "r_forearm")
    a, b = _unit(_p(j, r, "r_upper_arm") - e), _unit(_p(j, r, "r_hand") - e)
    cos = np.clip((a * b).sum(-1), -1.0, 1.0)
    return np.degrees(np.arccos(cos)).mean(axis=1)


def right_wrist_verticality(joints, roles) -> np.ndarray:
    """Mean over t of ((wrist − elbow)/‖wrist − elbow‖)_y ∈ [−1, 1]; +1 = forearm points up."""
    j, r = _prep(joints, roles)
    return _unit(_p(j, r, "r_hand") - _p(j, r, "r_forearm"))[..., _UP].mean(axis=1)


def body_verticality(joints, roles) -> np.ndarray:
    """mean_t (head − (ankle_L + ankle_R)/2)_y / L, L = head-to-ankle chain length.

    L = Σ time-mean bone lengths head→neck→chest→spine→hips (available joints) + the mean over
    legs of hips→hip→knee→ankle, so |score| ≤ 1: ≈ +1 standing (slightly less, pelvis and
    spine curvature), 0 lying, −1 handstand. Uses both ankles (the reference used the right
    ankle twice).
    """
    j, r = _prep(joints, roles)
    ankles = 0.5 * (_p(j, r, "l_foot") + _p(j, r, "r_foot"))
    vert = (_p(j, r, "head") - ankles)[..., _UP].mean(axis=1)
    return vert / np.maximum(_head_to_ankle(j, r), 1e-9)


def root_speed(joints, roles, fps: float = 30.0) -> np.ndarray:
    """Mean horizontal (x, z) speed of the hips joint, m/s: mean_t ‖Δp_xz‖·fps."""
    j, r = _prep(joints, roles, min_frames=2)
    return _speed(_p(j, r, "hips")[..., [0, 2]], fps).mean(axis=1)


def turning_rate(joints, roles, fps: float = 30.0, signed: bool = False) -> np.ndarray:
    """Net turning rate of the horizontal facing direction, degrees/s.

    v = hip_R − hip_L (upper-leg joints); facing f = Y × v = (v_z, 0, −v_x); heading
    φ(t) = atan2(f_x, f_z) unwrapped; rate = (φ(T−1) − φ(0))·fps/(T − 1). Positive = turning
    counter-clockwise about +Y (to the character's left); absolute value unless ``signed``.
    """
    j, r = _prep(joints, roles, min_frames=2)
    v = _p(j, r, "r_upper_leg") - _p(j, r, "l_upper_leg")
    phi = np.unwrap(np.arctan2(v[..., 2], -v[..., 0]), axis=1)
    rate = np.degrees(phi[:, -1] - phi[:, 0]) * fps / (j.shape[1] - 1)
    return rate if signed else np.abs(rate)


def _foot_clearance(j: np.ndarray, r: JointRoles, side: str, q: float) -> np.ndarray:
    """(B, T) min over the foot's joints (ankle, toe) of y_j(t) − quantile_q(y_j over the clip)."""
    roles = [f"{side}_foot"] + ([f"{side}_toe"] if r.get(f"{side}_toe") is not None else [])
    y = np.stack([_p(j, r, x)[..., _UP] for x in roles], axis=-1)             # (B, T, k)
    return (y - np.quantile(y, q, axis=1, keepdims=True)).min(axis=-1)


def jump_height(joints, roles, ground_q: float = 0.1) -> np.ndarray:
    """Highest lift of the lower foot above its own ground level, metres.

    h(t) = min over both feet of the foot clearance, where a foot joint's clearance is its
    height minus its ``ground_q`` quantile over the clip (the ground estimate; a low quantile
    rather than the median so clips airborne for over half the time still work);
    score = max_t h(t) ≥ 0.
    """
    j, r = _prep(joints, roles)
    h = np.minimum(_foot_clearance(j, r, "l", ground_q), _foot_clearance(j, r, "r", ground_q))
    return np.maximum(h.max(axis=1), 0.0)


def airtime(joints, roles, threshold: float = 0.05, ground_q: float = 0.1) -> np.ndarray:
    """Fraction of frames with both feet's clearance (see jump_height) above ``threshold`` m."""
    j, r = _prep(joints, roles)
    air = ((_foot_clearance(j, r, "l", ground_q) > threshold)
           & (_foot_clearance(j, r, "r", ground_q) > threshold))
    return air.mean(axis=1)


def crouch_depth(joints, roles) -> np.ndarray:
    """Relative drop of the hips: clip(1 − min_t(hips_y − min(ankle_L_y, ankle_R_y)) / H, 0, 1).

    H = standing hips height over the ankles = time-mean vertical hips→hip-joint offset + the
    mean over legs of the hip→knee→ankle length. 0 = never below standing height, ≈ 0.5 deep
    squat, 1 = hips at ankle level (also for lying).
    """
    j, r = _prep(joints, roles)
    hips = _p(j, r, "hips")
    drop = np.mean([(hips - _p(j, r, f"{s}_upper_leg"))[..., _UP].mean(1) for s in "lr"], 0)
    legs = np.mean([_chain_len(j, r, [f"{s}_upper_leg", f"{s}_lower_leg", f"{s}_foot"])
                    for s in "lr"], 0)
    h = hips[..., _UP] - np.minimum(_p(j, r, "l_foot")[..., _UP], _p(j, r, "r_foot")[..., _UP])
    return np.clip(1.0 - h.min(axis=1) / np.maximum(drop + legs, 1e-9), 0.0, 1.0)


def hand_height(joints, roles) -> np.ndarray:
    """mean_t (max(hand_L_y, hand_R_y) − head_y) / L, L = head-to-ankle chain (body_verticality).

    0 = higher hand at head level, > 0 above the head, ≈ −0.5 hands at the hips.
    """
    j, r = _prep(joints, roles)
    top = np.maximum(_p(j, r, "l_hand")[..., _UP], _p(j, r, "r_hand")[..., _UP])
    rel = (top - _p(j, r, "head")[..., _UP]).mean(axis=1)
    return rel / np.maximum(_head_to_ankle(j, r), 1e-9)


def foot_contacts(joints, roles, factor: float = 0.05) -> np.ndarray:
    """(B, T, 2) bool contact of (left, right) ankle by the reference velocity rule (§1.5).

    contact(t) = ‖p(t+1) − p(t−1)‖ < factor·shin, shin = mean knee→ankle length; the first and
    last frames are always in contact.
    """
    j, r = _prep(joints, roles)
    out = np.ones(j.shape[:2] + (2,), dtype=bool)
    for i, s in enumerate("lr"):
        p = _p(j, r, f"{s}_foot")
        shin = np.linalg.norm(p - _p(j, r, f"{s}_lower_leg"), axis=-1).mean(1)   # (B,)
        if j.shape[1] > 2:
            step = np.linalg.norm(p[:, 2:] - p[:, :-2], axis=-1)
            out[:, 1:-1, i] = step < factor * shin[:, None]
    return out


def foot_contact_ratio(joints, roles, contacts=None, threshold: float = 0.5) -> np.ndarray:
    """Fraction of frames where any foot is in contact.

    contacts (B, T, 2) in [0, 1] (> threshold = contact); None -> :func:`foot_contacts`.
    """
    j, r = _prep(joints, roles)
    if contacts is None:
        c = foot_contacts(j, r)
    else:
        c = np.asarray(contacts, dtype=np.float64)
        c = (c[None] if c.ndim == 2 else c) > threshold
        if c.shape[:2] != j.shape[:2]:
            raise ModiError(f"contacts shape {c.shape} does not match joints {j.shape[:2]}")
    return c.any(axis=-1).mean(axis=1)


def left_right_asymmetry(joints, roles, fps: float = 30.0, eps: float = 1e-3) -> np.ndarray:
    """mean_t |S_L(t) − S_R(t)| / (S_L(t) + S_R(t) + eps) ∈ [0, 1).

    S_side(t) = Σ over (elbow, wrist, knee, ankle) of that side of the joint speed (m/s)
    relative to the hips, so global translation does not dilute it; eps in m/s.
    """
    j, r = _prep(joints, roles, min_frames=2)
    rel = j - _p(j, r, "hips")[:, :, None]
    s = [sum(_speed(rel[:, :, r[f"{side}_{part}"]], fps)
             for part in ("forearm", "hand", "lower_leg", "foot")) for side in "lr"]
    return (np.abs(s[0] - s[1]) / (s[0] + s[1] + eps)).mean(axis=1)


# -------------------------------------------------------------------------------- registry
Scorer = Callable[..., np.ndarray]

def _scorer(f) -> Scorer:
    """Adapt a score to the registry's (joints, roles, contacts, fps) signature."""
    if f is foot_contact_ratio:
        return lambda j, r, c, fps: f(j, r, contacts=c)
    if f in (root_speed, turning_rate, left_right_asymmetry):
        return lambda j, r, c, fps: f(j, r, fps=fps)
    return lambda j, r, c, fps: f(j, r)


ATTRIBUTES: dict[str, Scorer] = {f.__name__: _scorer(f) for f in (
    gradual_right_arm_lift, right_elbow_angle, right_wrist_verticality, body_verticality, root_speed, turning_rate,
    jump_height, airtime, crouch_depth, hand_height, foot_contact_ratio, left_right_asymmetry)}
"""name -> f(joints, roles, contacts, fps) -> (B,) float64."""

ATTRIBUTE_ALIASES = {"r_hand_lift_up": "gradual_right_arm_lift", "grad": "gradual_right_arm_lift",
           "r_elbow_angle": "right_elbow_angle", "r_wrist_vert": "right_wrist_verticality",
           "verticality": "body_verticality"}
"""Reference (latent_space_edit.py --attr) names -> registry names."""


def score_attributes(name: str, joints, names, contacts=None, fps: float = 30.0) -> np.ndarray:
    """Score attribute ``name`` (registry or alias) for joints (B, T, J, 3) -> (B,) float64."""
    key = ATTRIBUTE_ALIASES.get(name, name)
    if key not in ATTRIBUTES:
        raise ModiError(f"unknown attribute {name!r}; known: {', '.join(ATTRIBUTES)}")
    roles = names if isinstance(names, JointRoles) else JointRoles.from_names(list(names))
    return np.asarray(ATTRIBUTES[key](joints, roles, contacts, fps), dtype=np.float64)
