"""The worker's side of direct manipulation (``explorer.manipulation`` is the UI's).

A pin is stored in the state as ``{"frame": 30, "joint": "Hand_R", "target": [x, y, z]}`` on the
current latent (``Latent.pins``; metres, the coordinates of ``Model.synthesize``'s joints, i.e.
the character before its layout offset).  The motion job shows the latent's W+ and then
``modi.apps.pinning.touch_up`` on the main character (single view), so a state file reproduces a
pinned motion; the pin job refits the shown W+ to the pins and hands back the latent's new W+.

    pins = joint_pins(state_pins, model.skeleton)          # -> [JointPin], clear errors
    batch = pin_batch(model, batch, pins)                  # character 0 meets them
"""

from __future__ import annotations

import time

import numpy as np
import torch

from modi import ModiError, MotionBatch
from modi.apps import pinning
from modi.motion import representation

from . import params as P
from .requests import PinJobResult, PinRequest
from .state import encode_w

WHERE = "latent.pins"
AFTER_REFIT_S = 0.7  # of the budget, left for the rest of the job, the pipe and the UI frame that shows it


class RefitPace:
    """What a pin job costs on this machine: ``fixed`` seconds plus ``step`` per Adam step of the refit,
    measured by ``warm_up`` and after every pin; ``steps`` fits the most steps into a time budget."""

    def __init__(self, fixed: float = 0.3, step: float = 0.25):
        self.fixed, self.step = fixed, step

    def steps(self, most: int, budget: float = P.PIN_BUDGET_S.default - AFTER_REFIT_S) -> int:
        fit = int((budget - self.fixed) // max(self.step, 1e-3))
        return int(np.clip(fit, min(1, most), most))

    def measured(self, seconds: float, steps: int) -> None:
        """A refit of ``steps`` steps took ``seconds``: update the per-step cost (half the old, half the new)."""
        if steps > 0:
            self.step = 0.5 * self.step + 0.5 * max((seconds - self.fixed) / steps, 1e-3)


def warm_up(model, pace: RefitPace) -> None:
    """The first refit imports torch's optimiser machinery (seconds): do it now, and time pin jobs of
    0 and 2 refit steps on the average motion into ``pace``."""
    names, par = list(model.skeleton.names), model.skeleton.parents.tolist()
    leaf = [j for j in range(len(par)) if j not in par][-1]
    w = model.broadcast(model.w_avg.reshape(1, -1))[0].detach().cpu().numpy()
    f = 32
    target = model.synthesize(torch.as_tensor(w[None]), fast=True).joints[0, f, leaf] + 0.05
    req = PinRequest(w, ({"frame": f, "joint": names[leaf], "target": target.tolist()},), 0, {})
    pin_job(model, req, None, 1)  # the imports
    t = [pin_job(model, req, None, k).seconds for k in (0, 2)]
    pace.fixed, pace.step = t[0], max((t[1] - t[0]) / 2, 1e-3)


def joint_pins(pins, skeleton, n_frames: int | None = None, where: str = WHERE) -> list:
    """State pins (dicts) -> [pinning.JointPin]; ModiError naming the field for an unknown joint, a
    joint IK cannot move or a frame outside the motion (n_frames)."""
    names = list(skeleton.names)
    out = []
    for i, p in enumerate(pins or ()):
        at = f"{where}[{i}]"
        if p["joint"] not in names:
            raise ModiError(f"{at}.joint: no joint {p['joint']!r} in this skeleton (joints: {', '.join(names)})")
        if n_frames is not None and not 0 <= int(p["frame"]) < n_frames:
            raise ModiError(f"{at}.frame: {p['frame']} is outside the motion (frames 0..{n_frames - 1})")
        j = names.index(p["joint"])
        try:
            pinning.pin_chain(skeleton.parents, j)
        except ModiError as exc:
            raise ModiError(f"{at}.joint: {p['joint']!r} cannot be pinned ({exc})") from None
        out.append(pinning.JointPin(int(p["frame"]), j, tuple(float(v) for v in p["target"])))
    return out


def spec_pins(spec: dict) -> list | None:
    """The pins the motion job applies: the current latent's, in the single view, unless the crowd is a
    map selection's (its first member is not the latent)."""
    if spec.get("view") != "single" or (spec.get("crowd") or {}).get("members"):
        return None
    return (spec.get("latent") or {}).get("pins") or None


def fk_metres(quats: np.ndarray, root: np.ndarray, skeleton) -> np.ndarray:
    """(T, J, 4) local rotations, (T, 3) root (skeleton units) -> joints (T, J, 3) float32 metres."""
    pos = representation.clip_fk(torch.as_tensor(np.asarray(quats, np.float64)),
                                 torch.as_tensor(np.asarray(root, np.float64)), skeleton)
    return (pos.numpy() * skeleton.unit_to_metre).astype(np.float32)


def pin_batch(model, batch, pins: list, index: int = 0):
    """``batch`` (MotionBatch) with character ``index`` touched up to meet ``pins`` (JointPin):
    its rotations and joints replaced (BVH export writes the pinned motion)."""
    if not pins:
        return batch
    sk = model.skeleton
    q = pinning.touch_up(batch.quats[index], batch.root[index], sk, pins)
    quats, joints = np.array(batch.quats, copy=True), np.array(batch.joints, np.float32, copy=True)
    quats[index] = q.astype(quats.dtype)
    joints[index] = fk_metres(q, batch.root[index], sk)
    return MotionBatch(batch.raw, quats, batch.root, batch.contacts, joints)


def stored_w(model, shown: np.ndarray, spec: dict, directions) -> np.ndarray:
    """(L, D) the latent W+ whose truncation (ψ) and edits give ``shown`` (L, D): the edit offset taken
    off its slots, then ψ undone. ψ = 0 shows the average motion for every latent: refused."""
    from .edits import edit_offset, slot_part, slot_range

    w = np.asarray(shown, np.float64).copy()
    ed = spec.get("edit") or {}
    if ed.get("steps"):
        off = edit_offset(directions, ed["steps"], model.latent_dim)
        if off is not None:
            lo, hi = slot_range(ed.get("slots"), model.n_latent)
            w[lo:hi + 1] -= slot_part(off, lo, hi)
    psi = float(spec.get("psi", 1.0))
    if psi == 0.0:
        raise ModiError("pin: at ψ = 0 every latent shows the average motion; raise ψ to pin a joint")
    if psi != 1.0:
        avg = model.w_avg.detach().cpu().numpy().astype(np.float64).reshape(-1)
        w = avg + (w - avg) / psi
    return w.astype(np.float32)


def run_pin(model, req: PinRequest, directions=None, pace: RefitPace | None = None) -> PinJobResult:
    """The pin job: refit ``req.w_plus`` to every pin (at most ``req.steps`` steps, as many as ``pace``
    says fit the time budget), then the main character as the motion job shows it (the refitted W+,
    foot clean-up when on, the pins' touch-up) and its errors."""
    pace = pace or RefitPace()
    steps = pace.steps(int(req.steps))
    out = pin_job(model, req, directions, steps)
    pace.measured(out.seconds, steps)
    return out


def pin_job(model, req: PinRequest, directions, steps: int) -> PinJobResult:
    """``run_pin`` with ``steps`` refit steps."""
    t0 = time.perf_counter()
    w0 = np.asarray(req.w_plus, np.float32).reshape(model.n_latent, model.latent_dim)
    pins = joint_pins(req.pins, model.skeleton)
    if not pins:
        raise ModiError("pin: no pins given")
    res = pinning.pin_joints(model, w0, pins, steps=steps)
    batch = model.synthesize(torch.as_tensor(res.w_plus[None]), fast=True)
    if req.spec.get("clean_feet"):
        from modi import clean_batch

        batch = clean_batch(model, batch)
    joints = pin_batch(model, batch, pins).joints[0]
    errors = [float(np.linalg.norm(joints[p.frame, p.joint] - np.asarray(p.target)) * 100) for p in pins]
    return PinJobResult(encode_w(stored_w(model, res.w_plus, req.spec, directions)), tuple(req.pins),
                        joints.astype(np.float32), errors, [float(e) for e in res.generator_errors_cm],
                        float(res.other_change_cm), int(res.steps), time.perf_counter() - t0, res.w_plus)
