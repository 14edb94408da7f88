"""Direct manipulation: move joints of a generated motion to new points and keep it natural.

A *pin* asks that joint ``joint`` pass through ``target`` (metres, the coordinates of
``Model.synthesize``'s joints) at frame ``frame``.  ``pin_joints`` works in three steps:

1. **rough edit**: IK (:func:`touch_up`: the body leans a little, then two-bone IK on the pinned
   joint's chain) moves the joint to the target at the pinned frame and by a Gaussian-weighted
   share of the same offset on the frames around it (``FALLOFF_FRAMES``), smooth in time;
2. **refit**: a few Adam steps on W+ (from the motion's own W+) pull the generator's motion onto the
   rough edit (every joint, every frame) and the pins onto their targets: the generator makes the
   edit natural, and the rest of the motion stays where it was;
3. **touch-up**: the refitted pose on the motion's own root path, then the same IK applied to the refitted motion closes what the generator left of each
   pin (``touch_up``): that residual is reported as ``generator_errors_cm``.

The explorer stores the refitted W+ and the pins; its motion job re-applies the touch-up.

    res = pin_joints(model, w_plus, [JointPin(30, names.index("Hand_R"), (0.4, 1.5, 0.2))])
    res.w_plus, res.joints, res.pin_errors_cm, res.generator_errors_cm, res.other_change_cm
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import torch

from modi.apps.footik import rotation_between, two_bone_ik
from modi.errors import ModiError
from modi.motion.kinematics import forward_kinematics
from modi.motion.representation import representation_to_joints, split_representation
from modi.motion.rotations import matrix_to_quat, quat_continuity

STEPS = 8  # Adam steps of the refit (docs/results.md: accuracy and time per step count)
LR = 0.01  # on W+, from a start this close (as the encoder's refinement at 10 steps)
PIN_WEIGHT = 4.0  # a pin's squared error against the mean squared error of the whole motion
FALLOFF_FRAMES = 8.0  # sigma (frames) of the rough edit's Gaussian falloff around a pin
REACH_JOINTS, REACH_PASSES = 3, 3  # joints above a limb that may turn to bring a far target in reach


@dataclass(frozen=True)
class JointPin:
    frame: int
    joint: int  # index into skeleton.names
    target: tuple  # (3,) metres

    def to_dict(self) -> dict:
        return {"frame": int(self.frame), "joint": int(self.joint), "target": [float(v) for v in self.target]}

    @classmethod
    def from_dict(cls, d: dict) -> "JointPin":
        return cls(int(d["frame"]), int(d["joint"]), tuple(float(v) for v in d["target"]))


@dataclass
class PinResult:
    w_plus: np.ndarray  # (L, D) float32, the refitted W+
    quats: np.ndarray  # (T, J, 4) float64, the final motion's local rotations (touched up)
    root: np.ndarray  # (T, 3) float64 root positions, skeleton units
    joints: np.ndarray  # (T, J, 3) float32 metres, the final motion
    pin_errors_cm: list  # per pin, after the touch-up (≈ 0 unless out of reach)
    generator_errors_cm: list  # per pin, of the refitted generator motion before the touch-up
    other_change_cm: float  # mean displacement of the joints no pin's chain holds, every frame
    seconds: float
    steps: int


def pin_chain(parents, joint: int) -> tuple[int, int, int]:
    """(grandparent, parent, joint): the bones two-bone IK turns to move ``joint``."""
    p = int(parents[joint])
    g = int(parents[p]) if p >= 0 else -1
    if p < 0 or g < 0:
        raise ModiError(f"pin: joint {joint} is too close to the root to be moved (it needs a parent and a grandparent)")
    return g, p, joint


def check_pins(pins, n_frames: int, parents) -> None:
    if not pins:
        raise ModiError("pin: no pins given")
    for p in pins:
        if not 0 <= int(p.frame) < n_frames:
            raise ModiError(f"pin: frame {p.frame} is outside the motion (0..{n_frames - 1})")
        if not 0 <= int(p.joint) < len(parents):
            raise ModiError(f"pin: no joint {p.joint} (0..{len(parents) - 1})")
        pin_chain(parents, int(p.joint))
        t = np.asarray(p.target, np.float64)
        if t.shape != (3,) or not np.isfinite(t).all():
            raise ModiError(f"pin: the target of joint {p.joint} must be three finite numbers, got {p.target!r}")


def falloff(n_frames: int, frame: int, sigma: float = FALLOFF_FRAMES) -> np.ndarray:
    """(T,) weight of a pin's offset on each frame: 1 at ``frame``, a Gaussian around it."""
    t = np.arange(n_frames, dtype=np.float64)
    return np.exp(-0.5 * ((t - frame) / max(sigma, 1e-6)) ** 2)


def touch_up(quats: np.ndarray, root: np.ndarray, skeleton, pins, sigma: float = FALLOFF_FRAMES) -> np.ndarray:
    """Local rotations (T, J, 4) (root (T, 3) in skeleton units) with every pin met by IK: each
    pinned joint moves by its offset to the target times :func:`falloff`. Where that goal lies past
    the limb's length, the joints above the limb (``REACH_JOINTS``, nearest first: the clavicle,
    then the chest ...) turn just enough to bring its base in reach; then two-bone IK places the
    joint, which keeps its global orientation. Pins are applied in order (a later one wins)."""
    par = skeleton.parents
    q = np.asarray(quats, np.float64)
    scale = 1.0 / skeleton.unit_to_metre
    for pin in pins:
        chain = pin_chain(par, int(pin.joint))
        j = chain[2]
        pos, _ = _fk(q, root, skeleton)
        offset = np.asarray(pin.target, np.float64) * scale - pos[int(pin.frame), j]
        weight = falloff(len(q), int(pin.frame), sigma)
        goal = pos[:, j] + weight[:, None] * offset
        for a in _ancestors(par, chain[0], REACH_JOINTS) * REACH_PASSES:  # bring the limb's base in reach
            pos, glob = _fk(q, root, skeleton)
            base = pos[:, chain[0]]
            reach = 0.99 * (np.linalg.norm(pos[:, chain[1]] - base, axis=-1)
                            + np.linalg.norm(pos[:, j] - pos[:, chain[1]], axis=-1))
            to_goal = goal - base
            dist = np.linalg.norm(to_goal, axis=-1)
            excess = np.maximum(dist - reach, 0.0)
            if not excess.any():
                break
            excess = excess + 0.005 * (excess > 0)  # a little past the edge, so two-bone IK is not straight
            base_goal = base + (excess / np.maximum(dist, 1e-9))[:, None] * to_goal
            turn = rotation_between(base - pos[:, a], base_goal - pos[:, a])
            q = _set_global(q, glob, par, a, turn @ glob[:, a])
        pos, glob = _fk(q, root, skeleton)
        keep = glob.copy()
        two_bone_ik(glob, pos, chain, goal)
        glob[:, j] = keep[:, j]
        _descendants_follow(glob, keep, par, chain)
        local = glob.copy()
        local[:, 1:] = np.swapaxes(glob[:, par[1:]], -1, -2) @ glob[:, 1:]
        q = quat_continuity(matrix_to_quat(local), axis=0)
    return q


def _fk(q: np.ndarray, root: np.ndarray, skeleton) -> tuple[np.ndarray, np.ndarray]:
    """(positions (T, J, 3), global rotations (T, J, 3, 3)) float64, skeleton units."""
    pos, glob = forward_kinematics(torch.as_tensor(q), torch.as_tensor(skeleton.offsets, dtype=torch.float64),
                                   torch.as_tensor(root, dtype=torch.float64), skeleton.parents)
    return pos.numpy(), glob.numpy().copy()


def _ancestors(parents, joint: int, n: int) -> list[int]:
    """Up to n ancestors of ``joint`` above it, nearest first, never the root."""
    out, a = [], int(parents[joint])
    while a > 0 and len(out) < n:
        out.append(a)
        a = int(parents[a])
    return out


def _set_global(q: np.ndarray, glob: np.ndarray, parents, joint: int, new_global: np.ndarray) -> np.ndarray:
    """Local rotations with ``joint``'s global rotation (T, 3, 3) replaced (its subtree follows)."""
    p = int(parents[joint])
    local = np.swapaxes(glob[:, p], -1, -2) @ new_global
    out = q.copy()
    out[:, joint] = matrix_to_quat(local)
    return quat_continuity(out, axis=0)


def _descendants_follow(glob: np.ndarray, before: np.ndarray, parents, chain) -> None:
    """Below the pinned joint every global rotation is kept (the hand keeps its fingers' pose)."""
    j = chain[2]
    for k in range(j + 1, len(parents)):
        a = int(parents[k])
        while a > j:
            a = int(parents[a])
        if a == j:
            glob[:, k] = before[:, k]


def _joints_cm(model, w: torch.Tensor) -> torch.Tensor:
    """W+ (1, L, D) -> generator joints (T, J, 3) in cm (float32, differentiable)."""
    sk = model.skeleton
    raw = model.normalizer.denormalize(model.latent_synthesis(w))
    return representation_to_joints(raw, sk)[0] * (sk.unit_to_metre * 100.0)


def _decode(model, w: torch.Tensor):
    """W+ (1, L, D) -> (quats (T, J, 4), root (T, 3)) float64 numpy (the fused inference path)."""
    raw = model.synthesize_raw(w, fast=True).double()
    quats, root, _ = split_representation(raw, model.skeleton.num_joints)
    return quats[0].numpy(), root[0].numpy()


def _fk_cm(quats, root, skeleton) -> np.ndarray:
    pos, _ = forward_kinematics(torch.as_tensor(quats), torch.as_tensor(skeleton.offsets, dtype=torch.float64),
                                torch.as_tensor(root), skeleton.parents)
    return pos.numpy() * (skeleton.unit_to_metre * 100.0)


def pin_joints(model, w_plus, pins, steps: int = STEPS, lr: float = LR, pin_weight: float = PIN_WEIGHT,
               sigma: float = FALLOFF_FRAMES) -> PinResult:
    """w_plus (L, D) (or (1, L, D)) and pins -> the refitted W+ and the motion that meets the pins."""
    t0 = time.perf_counter()
    sk = model.skeleton
    pins = list(pins)
    w0 = torch.as_tensor(np.asarray(w_plus, np.float32)).reshape(1, model.n_latent, -1).to(model.device)
    q0, r0 = _decode(model, w0)
    check_pins(pins, len(q0), sk.parents)
    start_cm = _fk_cm(q0, r0, sk)
    rough_cm = torch.as_tensor(_fk_cm(touch_up(q0, r0, sk, pins, sigma), r0, sk), dtype=torch.float32)
    frames = torch.tensor([int(p.frame) for p in pins])
    idx = torch.tensor([int(p.joint) for p in pins])
    target = torch.tensor(np.asarray([p.target for p in pins], np.float32)) * 100.0
    w = w0.clone().requires_grad_(True)
    opt = torch.optim.Adam([w], lr=lr)
    for s in range(steps):
        opt.param_groups[0]["lr"] = lr * (0.5 + 0.5 * math.cos(math.pi * s / max(steps, 1)))
        j = _joints_cm(model, w)
        loss = ((j - rough_cm) ** 2).sum(-1).mean() + pin_weight * ((j[frames, idx] - target) ** 2).sum(-1).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    w = w.detach()
    q1, _ = _decode(model, w)  # the pose from the generator, the path the motion had (as imports keep theirs)
    gen_cm = _fk_cm(q1, r0, sk)
    q2 = touch_up(q1, r0, sk, pins, sigma)
    final_cm = _fk_cm(q2, r0, sk)
    tgt = target.double().numpy()
    fi, ji = frames.numpy(), idx.numpy()
    held = {k for p in pins for k in pin_chain(sk.parents, int(p.joint))}
    free = [k for k in range(len(sk.parents)) if k not in held]
    return PinResult(
        w[0].cpu().numpy().astype(np.float32), q2, r0, (final_cm / 100.0).astype(np.float32),
        np.linalg.norm(final_cm[fi, ji] - tgt, axis=-1).tolist(), np.linalg.norm(gen_cm[fi, ji] - tgt, axis=-1).tolist(),
        float(np.linalg.norm(final_cm[:, free] - start_cm[:, free], axis=-1).mean()), time.perf_counter() - t0, steps)
