"""State -> the batch of W+ latents to synthesise, and the synthesis itself (runs in the worker).

Conventions (all float32 numpy):
- a ``Latent`` resolves to its stored W when it has one (exact, e.g. a map sample), else to
  ``map(z(seed))``; a stored W of L·D values is a whole W+ (an imported BVH's encoding) and is
  used slot by slot wherever a W would be broadcast;
- truncation: ``w' = w̄ + ψ (w − w̄)``; ψ = 1 returns w untouched and ψ = 0 returns w̄ exactly;
- interpolation: ``(1 − t) a + t b`` in W (t = 0 / 1 give A / B bit-exactly), or slerp in Z
  followed by the mapping network when both endpoints have seeds (t = 0 / 1 still return A / B);
- style mixing: W+ slots ``[0, crossover)`` from A (coarse), the rest from B (fine);
- crowd (paper §4.1, "latents near w"): agent i gets ``w + σ (map(z_i) − w̄)`` with z_i drawn from
  the crowd seed; agent 0 is the shown W itself.  ψ is applied after the jitter, so ψ = 0 collapses
  the whole crowd onto w̄.  A crowd from a map selection (``crowd.members``) shows exactly the
  members' W instead (ψ applied), one character each (single view).  Agents stand on a grid /
  circle / Poisson-disc layout (metres, XZ) and may start at random frame offsets;
- edits (``explorer.edits``): after truncation, W+ slots [lo, hi] of every shown character (not
  the A/B ghosts) move by Σ step · n̂ (steps of 0 leave W+ bit-identical);
- compare view: the current latent (role ``main``) beside the pinned ones (``pin k``, k the 1-based
  place in ``compare.pinned``; one equal to the current latent is not shown twice) in a row along X,
  ``crowd.spacing`` apart, all truncated by ψ and sharing one timeline (no crowd, no offsets);
- joint pins (``Latent.pins``, single view): the main character's motion is touched up by IK so each
  pinned joint meets its target (``explorer.pin_jobs``; the latent's W+ is already refitted to them);
- an imported BVH's original window is appended as one more character (role ``original``: beside
  the others; ``ghost original``: overlaid on the main character as a ghost).
"""

from __future__ import annotations

import copy
import time

import numpy as np
import torch

from modi import ModiError

from .requests import MotionResult
from .state import ExplorerState, Latent, decode_w

GHOST_ROLES = ("ghost A", "ghost B", "ghost original")
ORIGINAL_ROLES = ("original", "ghost original")


def motion_spec(state: ExplorerState) -> dict:
    """The part of the state that decides what is synthesised (a JSON-able deep copy)."""
    s = state.to_dict()
    keys = ("view", "latent", "psi", "psi_strip", "interp", "crowd")
    spec = {k: copy.deepcopy(s[k]) for k in keys}
    for k in ("pingpong", "period_s"):
        spec["interp"].pop(k)
    for lat in (spec["latent"], spec["interp"]["a"], spec["interp"]["b"]):
        if lat is not None:
            lat.pop("label", None)
            lat.pop("map_xy", None)
            lat.pop("cluster", None)
    spec["compare"] = [bare_latent(vars(lat)) for lat in state.compare.pinned] if state.view == "compare" else None
    spec["clean_feet"] = state.style.clean_feet
    spec["ghosts"] = state.style.show_ghosts
    steps = {k: float(v) for k, v in sorted(state.edit.steps.items()) if float(v) != 0.0}
    slots = None if state.edit.slots is None or not steps else list(state.edit.slots)
    spec["edit"] = {"steps": steps, "slots": slots}
    im = state.imported
    spec["original"] = None if im is None or im.view_mode == "hidden" else {
        "path": im.path, "start": int(im.window_start), "mode": im.view_mode}
    return spec


def bare_latent(lat: dict) -> dict:
    """A latent's dict without what does not change its motion (label, map position, cluster)."""
    return {k: v for k, v in lat.items() if k not in ("label", "map_xy", "cluster")}


# ------------------------------------------------------------------------------- latent maths
def w_avg(model) -> np.ndarray:
    return model.w_avg.detach().cpu().numpy().astype(np.float32).reshape(-1)


def latent_w(model, lat: dict | Latent) -> np.ndarray:
    """(D,) float32 W of a latent (stored W, else map(z(seed))), or (L, D) for a stored W+."""
    d = lat if isinstance(lat, dict) else vars(lat)
    if d.get("w") is not None:
        w = decode_w(d["w"], "latent.w")
        if w.shape[0] == model.n_latent * model.latent_dim and w.shape[0] != model.latent_dim:
            return w.reshape(model.n_latent, model.latent_dim)
        if w.shape[0] != model.latent_dim:
            from .state import StateError
            raise StateError(f"latent.w has {w.shape[0]} values but this checkpoint's W has {model.latent_dim} "
                             f"(W+: {model.n_latent * model.latent_dim})")
        return w
    return model.map(model.z([int(d["seed"])])).cpu().numpy().astype(np.float32)[0]


def truncate(w: np.ndarray, avg: np.ndarray, psi: float) -> np.ndarray:
    """w̄ + ψ (w − w̄), broadcasting avg (D,) over w (..., D); exact at ψ = 0 and ψ = 1."""
    w = np.asarray(w, np.float32)
    if psi == 1.0:
        return w.copy()
    if psi == 0.0:
        return np.broadcast_to(avg, w.shape).astype(np.float32)
    return (avg + np.float32(psi) * (w - avg)).astype(np.float32)


def lerp(a: np.ndarray, b: np.ndarray, t: float) -> np.ndarray:
    if t <= 0.0:
        return np.asarray(a, np.float32).copy()
    if t >= 1.0:
        return np.asarray(b, np.float32).copy()
    return ((1.0 - t) * np.asarray(a, np.float64) + t * np.asarray(b, np.float64)).astype(np.float32)


def slerp(a: np.ndarray, b: np.ndarray, t: float) -> np.ndarray:
    """Spherical interpolation of two vectors (falls back to lerp when nearly parallel)."""
    a64, b64 = np.asarray(a, np.float64), np.asarray(b, np.float64)
    na, nb = np.linalg.norm(a64), np.linalg.norm(b64)
    cos = float(np.clip(a64 @ b64 / max(na * nb, 1e-12), -1.0, 1.0))
    omega = np.arccos(cos)
    if omega < 1e-4:
        return lerp(a, b, t)
    return ((np.sin((1 - t) * omega) * a64 + np.sin(t * omega) * b64) / np.sin(omega)).astype(np.float32)


def interpolate(model, a: dict, b: dict, t: float, method: str, notes: list | None = None) -> np.ndarray:
    """(D,) W between endpoints a and b (see the module docstring)."""
    wa, wb = latent_w(model, a), latent_w(model, b)
    if t <= 0.0:
        return wa
    if t >= 1.0:
        return wb
    if method == "slerp":
        if a.get("seed") is not None and b.get("seed") is not None:
            z = model.z([int(a["seed"]), int(b["seed"])]).cpu().numpy()
            zt = torch.as_tensor(slerp(z[0], z[1], t))[None]
            return model.map(zt).cpu().numpy().astype(np.float32)[0]
        if notes is not None:
            notes.append("slerp needs seeds on both endpoints: used lerp in W")
    return lerp(wa, wb, t)


def broadcast(model, w: np.ndarray) -> np.ndarray:
    """(D,) -> (L, D); a W+ (L, D) is returned as a copy."""
    w = np.asarray(w, np.float32)
    if w.ndim == 2:
        return w.copy()
    return np.repeat(w[None], model.n_latent, 0)


def jitter_directions(model, n: int, seed: int) -> np.ndarray:
    """(n, D): map(z_i) − w̄ for agents 1..n-1 (row 0 is zero: the hero keeps the shown W)."""
    out = np.zeros((n, model.latent_dim), np.float32)
    if n > 1:
        seeds = [int(seed) * 100003 + 7919 * (i + 1) for i in range(n - 1)]
        out[1:] = model.map(model.z(seeds)).cpu().numpy() - w_avg(model)
    return out


def crowd_members_w(model, crowd: dict) -> np.ndarray | None:
    """(M, D) float32 W of a crowd's members (``Crowd.members_w``), or None for a jittered crowd."""
    if not crowd.get("members_w"):
        return None
    w = decode_w(crowd["members_w"], "crowd.members_w")
    m = len(crowd.get("members") or [])
    if m == 0 or len(w) != m * model.latent_dim:
        from .state import StateError
        raise StateError(f"crowd.members_w has {len(w)} values: not {m} W of this checkpoint's {model.latent_dim}")
    return w.reshape(m, model.latent_dim)


# ------------------------------------------------------------------------------- layouts
def poisson_disc(n: int, spacing: float, seed: int, tries: int = 30) -> np.ndarray:
    """n points (n, 2) at least ``spacing`` apart (Bridson-style dart throwing in a growing square)."""
    rng = np.random.default_rng(seed)
    pts = np.zeros((n, 2))
    count, side = 1, spacing * np.sqrt(n) * 1.25
    while count < n:
        placed = False
        for _ in range(tries * 4):
            base = pts[rng.integers(count)]
            ang, rad = rng.uniform(0, 2 * np.pi), rng.uniform(spacing, 2 * spacing)
            cand = base + rad * np.array([np.cos(ang), np.sin(ang)])
            if np.any(np.abs(cand) > side / 2):
                continue
            if np.min(np.linalg.norm(pts[:count] - cand, axis=1)) >= spacing:
                pts[count] = cand
                count += 1
                placed = True
                break
        if not placed:
            side *= 1.15  # too dense: grow the area
    return (pts - pts.mean(0)).astype(np.float32) if n > 1 else pts.astype(np.float32)


def crowd_layout(n: int, layout: str, spacing: float, seed: int) -> np.ndarray:
    """(n, 2) XZ positions in metres; agent 0 (the hero) nearest the centre."""
    if n <= 1:
        return np.zeros((max(n, 1), 2), np.float32)
    if layout == "circle":  # the hero in the middle, the others on a ring `spacing` apart
        m = n - 1
        radius = max(spacing / (2 * np.sin(np.pi / m)) if m > 1 else spacing, spacing)
        ang = 2 * np.pi * np.arange(m) / m
        p = np.zeros((n, 2))
        p[1:] = np.stack([radius * np.sin(ang), radius * np.cos(ang)], 1)
        return p.astype(np.float32)
    if layout == "random":
        p = poisson_disc(n, spacing, seed)
    else:
        cols = int(np.ceil(np.sqrt(n)))
        i = np.arange(n)
        p = np.stack([i % cols, i // cols], 1).astype(np.float64) * spacing
        p -= p.mean(0)
    order = np.argsort(np.linalg.norm(p, axis=1), kind="stable")  # hero = most central slot
    return p[order].astype(np.float32)


def frame_offsets(n: int, seed: int, on: bool, n_frames: int = 64) -> np.ndarray:
    if not on or n <= 1:
        return np.zeros(n, np.int64)
    off = np.random.default_rng(seed + 17).integers(0, n_frames, n)
    off[0] = 0
    return off.astype(np.int64)


# ------------------------------------------------------------------------------- the plan
def plan(model, spec: dict, directions=None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list, list]:
    """spec (motion_spec) -> (w_plus (B, L, D) truncated and edited, main W+ (L, D) (before
    truncation and edits), positions (B, 2), offsets (B,), roles, notes).  directions: an
    ``explorer.edits.DirectionSet`` for spec['edit']."""
    notes: list = []
    w_plus, main, positions, offsets, roles, notes = _plan(model, spec, notes)
    ed = spec.get("edit") or {}
    if ed.get("steps"):
        from .edits import apply_edit, edit_offset, slot_range

        off = edit_offset(directions, ed["steps"], model.latent_dim, notes)
        lo, hi = slot_range(ed.get("slots"), model.n_latent)
        body = [i for i, r in enumerate(roles) if r not in GHOST_ROLES]
        w_plus = apply_edit(w_plus, off, lo, hi, body)
    return w_plus, main, positions, offsets, roles, notes


def _plan(model, spec: dict, notes: list):
    avg = w_avg(model)
    view, psi, it, cr = spec["view"], float(spec["psi"]), spec["interp"], spec["crowd"]
    have_ab = it["a"] is not None and it["b"] is not None
    if view in ("interp", "mix") and not have_ab:
        notes.append("set both A and B to interpolate: showing the current latent")
        view = "single"
    if view == "interp":
        main = broadcast(model, interpolate(model, it["a"], it["b"], float(it["t"]), it["method"], notes))
    elif view == "mix":
        wa, wb = latent_w(model, it["a"]), latent_w(model, it["b"])
        k = int(np.clip(it["crossover"], 0, model.n_latent))
        main = broadcast(model, wb)
        main[:k] = broadcast(model, wa)[:k]
    else:
        main = broadcast(model, latent_w(model, spec["latent"]))

    if view == "compare":
        return _compare_plan(model, spec, main, avg, psi, notes)
    if view == "psi_strip":
        psis = [float(p) for p in spec["psi_strip"]]
        w_plus = np.stack([truncate(main, avg, p) for p in psis])
        k = len(psis)
        x = (np.arange(k) - (k - 1) / 2) * float(cr["spacing"])
        positions = np.stack([x, np.zeros(k)], 1).astype(np.float32)
        return w_plus, main, positions, np.zeros(k, np.int64), [f"psi={p:.2f}" for p in psis], notes

    members = crowd_members_w(model, cr) if view == "single" else None
    if members is not None:  # crowd from a map selection: exactly those W, one character each
        main, n = broadcast(model, members[0]), len(members)
        w_plus = truncate(np.repeat(members[:, None, :], model.n_latent, 1), avg, psi)
    else:
        n = int(cr["n"])
        dirs = jitter_directions(model, n, int(cr["seed"]))
        w_plus = truncate(main[None] + float(cr["jitter"]) * dirs[:, None, :], avg, psi)
    positions = crowd_layout(n, cr["layout"], float(cr["spacing"]), int(cr["seed"]))
    offsets = frame_offsets(n, int(cr["seed"]), bool(cr["time_offsets"]))
    roles = ["main"] + ["agent"] * (n - 1)
    if view == "interp" and n == 1 and spec.get("ghosts", True):
        ends = np.stack([broadcast(model, latent_w(model, it[k])) for k in ("a", "b")])
        w_plus = np.concatenate([w_plus, truncate(ends, avg, psi)])
        gap = max(float(cr["spacing"]), 1.0)
        positions = np.array([[0, 0], [-gap, 0], [gap, 0]], np.float32)
        offsets = np.zeros(3, np.int64)
        roles += ["ghost A", "ghost B"]
    return w_plus.astype(np.float32), main, positions, offsets, roles, notes


def _compare_plan(model, spec: dict, main: np.ndarray, avg: np.ndarray, psi: float, notes: list):
    """The compare view's characters (see the module docstring): the current W+ ``main`` (L, D) first."""
    pins = [(k, lat) for k, lat in enumerate(spec.get("compare") or [], 1) if lat != spec["latent"]]
    if not pins:
        notes.append("nothing pinned to compare with: showing the current latent alone")
    w_plus = truncate(np.stack([main] + [broadcast(model, latent_w(model, lat)) for _, lat in pins]), avg, psi)
    n = len(w_plus)
    x = (np.arange(n) - (n - 1) / 2) * float(spec["crowd"]["spacing"])
    positions = np.stack([x, np.zeros(n)], 1).astype(np.float32)
    roles = ["main"] + [f"pin {k}" for k, _ in pins]
    return w_plus.astype(np.float32), main, positions, np.zeros(n, np.int64), roles, notes


def compute_motion(model, spec: dict, batch_size: int = 32, progress=None, directions=None,
                   original=None, score_attrs=()) -> MotionResult:
    """Synthesise everything spec asks for; progress(fraction, message) between chunks.

    directions: the DirectionSet for spec['edit']; original(path, start) -> (joints (T, J, 3)
    metres, contacts (T, 2)) of an imported clip's window for spec['original']; score_attrs: the
    attributes scored live on the main character (MotionResult.scores)."""
    t0 = time.perf_counter()
    w_plus, main, positions, offsets, roles, notes = plan(model, spec, directions)
    batches = []
    for i in range(0, len(w_plus), batch_size):
        if progress is not None:  # also where a closing worker stops the job
            progress(i / len(w_plus), f"synthesising {i}/{len(w_plus)} motions" if len(w_plus) > batch_size else "")
        batches.append(model.synthesize(torch.as_tensor(w_plus[i:i + batch_size]), fast=True))
    if len(batches) == 1:
        batch = batches[0]
    else:
        from modi import MotionBatch
        batch = MotionBatch(*[np.concatenate([getattr(b, f) for b in batches])
                              for f in ("raw", "quats", "root", "contacts", "joints")])
    from .pin_jobs import spec_pins

    feet, pinned = None, bool(spec_pins(spec))
    if spec.get("clean_feet") and pinned:  # clean feet: modi's clean-up before the pins
        from modi import clean_batch

        batch = clean_batch(model, batch)
    batch = _pinned(model, spec, batch)
    joints = np.asarray(batch.joints, np.float32)
    contacts = np.asarray(batch.contacts, np.float32)
    if spec.get("clean_feet") and not pinned:  # ... else planted frame by frame (endless goes on from feet)
        joints, feet = planted(model, joints, contacts)
    scores = {}
    if score_attrs:
        from .edits import live_scores, roles_for

        jr = roles_for(model.skeleton.names)
        if jr is not None:
            scores = live_scores(score_attrs, joints[0], contacts[0], jr)
    res = MotionResult(spec=spec, joints=joints, contacts=contacts, positions=positions,
                       offsets=offsets, roles=roles, w_plus=w_plus, main_w=main, batch=batch,
                       seconds=time.perf_counter() - t0, notes=notes, scores=scores, feet=feet)
    orig = spec.get("original")
    if orig and original is not None:
        try:
            oj, oc = original(orig["path"], int(orig["start"]))
        except ModiError as exc:
            notes.append(f"original not shown: {exc}")
        else:
            add_original(res, oj, oc, orig["mode"])
    res.seconds = time.perf_counter() - t0
    return res


def planted(model, joints: np.ndarray, contacts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Generated windows' joints (B, 64, J, 3) with the feet planted frame by frame
    (modi.apps.footplant), and the planting's state at frame MotionStream.KEPT, where endless
    playback continues the window: its continuations pick the feet up from there, so no pin jumps
    at a hand-over."""
    from modi import MotionStream, plant_feet

    kept = min(MotionStream.KEPT, joints.shape[1])
    head, feet = plant_feet(joints[:, :kept], contacts[:, :kept], model.skeleton)
    tail, _ = plant_feet(joints[:, kept:], contacts[:, kept:], model.skeleton, state=feet)
    return np.concatenate([head, tail], axis=1), feet


def _pinned(model, spec: dict, batch):
    """The batch with the main character touched up to meet the latent's joint pins (explorer.pin_jobs)."""
    from .pin_jobs import joint_pins, pin_batch, spec_pins

    pins = spec_pins(spec)
    if not pins:
        return batch
    return pin_batch(model, batch, joint_pins(pins, model.skeleton, batch.quats.shape[1]))


def add_original(res: MotionResult, joints: np.ndarray, contacts: np.ndarray, mode: str) -> None:
    """Append an imported clip's window as one more character: beside everything else
    (side_by_side) or as a ghost on the main character (overlay).  Frames are matched to the
    generated clip's length (held / cut)."""
    t = res.n_frames
    j = np.asarray(joints, np.float32)
    c = np.asarray(contacts, np.float32)
    if len(j) < t:
        j = np.concatenate([j, np.repeat(j[-1:], t - len(j), 0)])
        c = np.concatenate([c, np.repeat(c[-1:], t - len(c), 0)])
    j, c = j[:t], c[:t]
    if mode == "overlay":
        pos = res.positions[0]
        role = "ghost original"
    else:
        body = [i for i, r in enumerate(res.roles) if r not in GHOST_ROLES]
        xs = res.positions[:, 0]
        gap = 1.2
        pos = np.array([float(xs.min()) - gap, float(res.positions[body, 1].mean() if body else 0.0)], np.float32)
        role = "original"
    res.joints = np.concatenate([res.joints, j[None]])
    res.contacts = np.concatenate([res.contacts, c[None]])
    res.positions = np.concatenate([res.positions, np.asarray(pos, np.float32)[None]]).astype(np.float32)
    res.offsets = np.concatenate([res.offsets, [0]]).astype(np.int64)
    res.roles = list(res.roles) + [role]
