"""Encoder applications (paper §4.2) on clips of any length: invert, complete (prediction from a
prefix), inbetween, fuse, denoise and spatial editing.

Inputs are :class:`modi.motion.representation.Clip` objects on the model's skeleton (``load_clip`` reads a BVH,
maps joints by name, resamples to 30 fps); outputs are Clips (``save_clip`` writes BVH). Clips
longer than 64 frames are cut into windows (stride 32) whose outputs are cross-faded back with
tent weights (quaternions: sign-aligned normalised lerp; root velocity / height / contacts:
linear), so no 64-frame limit shows. Shorter clips are padded by holding the last pose.
Whole-clip reconstruction (``reconstruct_clip``, behind ``invert_clip``) also refines all windows'
W+ together for a few Adam steps on the blended clip and keeps the input's root trajectory.
Masked tasks run window after window from the left, each window conditioned on what is known
so far; the frames given by the user are copied exactly and the generated frames are offset so
that pose and velocity continue across each seam (a C1 correction decaying over 16 frames).
With an encoder trained without masks (the shipped one) each window is read two ways, masked
and with the unknown frames filled, and the reading that joins the known frames more smoothly
is kept (``_candidates``).

    clip = load_clip("walk.bvh", model)
    out = complete(model, encoder, clip, prefix=20)       # out.quats[:20] == clip.quats[:20]
    save_clip(out, model, "walk_completed.bvh")
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from modi.io.bvh import read_bvh, write_bvh
from modi.motion.representation import Clip, clip_to_bvh, clip_to_representation, representation_to_clip
from modi.motion.rotations import quat_conj, quat_continuity, quat_mul, quat_slerp
from modi.nn.encoder import invert, parse_mask

WIN, STRIDE, SEAM = 64, 32, 16
# whole-clip reconstruction (docs/results.md, "Whole-clip reconstruction of unseen clips")
RECON_STRIDE, RECON_LR, RECON_MIN_ERROR, RECON_REF_ERROR, RECON_TRIM = 32, 0.03, 0.0, 5.0, 4
# the default refinement: a 64-frame import (one window) gets RECON_ONE_WINDOW_STEPS (1.87 -> 1.60 cm
# on eval-encoder's 16 windows, ~0.25 s), a longer clip RECON_CLIP_STEPS joint steps (13 unseen
# clips: 3.99 cm with 1, 2.97 cm with 6, at 0.68 s per 10 s of motion on one AVX-512 core)
RECON_ONE_WINDOW_STEPS, RECON_CLIP_STEPS = 2, 6
EDGE = 8  # a generated window's last frames drift towards one shared pose (the convolutions' zero
#           padding); prediction keeps them out of its output


# --- clips <-> representation ---------------------------------------------------------------------
def load_clip(path, model, mapping=None) -> Clip:
    """BVH -> Clip on the model's skeleton; another skeleton is retargeted (``mapping``: optional
    {model joint: file joint} overrides; SkeletonError naming a limb that cannot be mapped)."""
    from modi.motion.representation import bvh_to_clip

    return bvh_to_clip(read_bvh(path), model.skeleton, mapping)


def save_clip(clip: Clip, model, path) -> None:
    write_bvh(path, clip_to_bvh(clip, model.skeleton))


def to_rep(clip: Clip) -> np.ndarray:
    return clip_to_representation(clip).astype(np.float64)


def to_clip(rep: np.ndarray, model, origin) -> Clip:
    """(E, 4, T) raw -> Clip whose trajectory starts at ``origin`` (x, z of the input's frame 0)."""
    c = representation_to_clip(rep, model.skeleton)
    root = c.root_pos.copy()
    root[:, [0, 2]] += np.asarray(origin)[[0, 2]]
    return Clip(c.quats, root, (c.contacts > 0.5).astype(np.float64))


def pad_rep(rep: np.ndarray, n_joints: int, length: int = WIN) -> np.ndarray:
    """Hold the last pose up to ``length`` frames (zero root velocity)."""
    t = rep.shape[-1]
    if t >= length:
        return rep
    out = np.concatenate([rep, np.repeat(rep[..., -1:], length - t, axis=-1)], axis=-1)
    out[n_joints, [0, 2], t:] = 0.0
    return out


def window_starts(t: int, length: int = WIN, stride: int = STRIDE) -> list[int]:
    if t <= length:
        return [0]
    starts = list(range(0, t - length + 1, stride))
    return starts + ([t - length] if starts[-1] != t - length else [])


def _generate(model, encoder, windows: np.ndarray, masks=None, optimize: int = 0, from_encoder: bool = False):
    """raw windows (N, E, 4, 64) -> G(I(x)) raw (N, E, 4, 64) float64 (or optimisation-based)."""
    x = torch.as_tensor(windows).float()
    m = None if masks is None else torch.as_tensor(masks).float()
    if optimize:
        from modi.apps.inversion import optimize_wplus, refine_wplus

        if from_encoder:
            w = refine_wplus(model, x, invert(model, x, encoder, m), optimize, mask=m)
        else:
            w = optimize_wplus(model, x, optimize, mask=m)
    else:
        w = invert(model, x, encoder, m)
    return model.synthesize_raw(w).cpu().double().numpy()


def _sees_masks(encoder) -> bool:
    """Whether ``encoder`` was trained on masked inputs (``None``: the shipped one, trained without)."""
    return encoder is not None and parse_mask(encoder.cfg.mask)[0] != "none"


def _candidates(model, encoder, windows: np.ndarray, masks: np.ndarray,
                filled: np.ndarray | None = None) -> list[np.ndarray]:
    """Generated versions (N, E, 4, 64) of partly known windows (N, E, 4, 64) + masks (N, 64), one
    per way of reading them.

    The encoder always reads the known frames with the unknown ones zeroed and flagged by the
    mask. An encoder trained without masks has never seen that and tends to pull the unknown
    frames towards the mean pose (a still character lurches into motion at the cut), so it also
    reads the whole window with its unknown frames filled plausibly (``filled``, default
    ``windows`` as the caller filled them: the last pose held, or a slerp across a gap); that
    reading in turn can stop a fast motion too sharply. The callers keep, per window, the
    candidate that joins the known frames more smoothly (``_smoothest``)."""
    cands = [_generate(model, encoder, windows, masks)]
    if not _sees_masks(encoder):
        cands.append(_generate(model, encoder, windows if filled is None else filled))
    return cands


def _seam_jerk(model, parts: list[np.ndarray]) -> float:
    """Largest frame-to-frame joint velocity jump (cm/frame²) over the concatenation of ``parts``
    ((E, 4, t) reps, joined in time)."""
    from modi.apps.inversion import joint_speed_stats

    x = np.concatenate(parts, axis=-1)
    return float(joint_speed_stats(torch.as_tensor(x[None]), model.skeleton)[1].max())


def _smoothest(model, segs: list[np.ndarray], before: np.ndarray, after: np.ndarray | None = None) -> np.ndarray:
    """The generated segment (E, 4, n) of ``segs`` that joins the known frames ``before`` (and
    ``after``, when known frames follow it: then the whole segment counts, else its first frames)
    with the smallest velocity jump."""
    def jerk(g):
        return _seam_jerk(model, [before, g[..., :SEAM + 2]] if after is None else [before, g, after])
    return segs[0] if len(segs) == 1 else min(segs, key=jerk)


def blend(reps: list[np.ndarray], weights: list[np.ndarray], n_joints: int) -> np.ndarray:
    """Weighted average of aligned (E, 4, T) reps with per-frame weights (T,) (sign-aligned nlerp
    for quaternions, linear for the rest)."""
    ref = reps[int(np.argmax([w.sum() for w in weights]))][:n_joints]
    acc = np.zeros_like(reps[0])
    tot = np.zeros(reps[0].shape[-1])
    for r, w in zip(reps, weights):
        r = r.copy()
        sign = np.where((r[:n_joints] * ref).sum(1, keepdims=True) < 0, -1.0, 1.0)
        r[:n_joints] *= sign
        acc += r * w
        tot += w
    out = acc / np.maximum(tot, 1e-12)
    q = out[:n_joints]
    out[:n_joints] = q / np.maximum(np.linalg.norm(q, axis=1, keepdims=True), 1e-12)
    return out


def project(model, encoder, rep: np.ndarray, optimize: int = 0, from_encoder: bool = False) -> np.ndarray:
    """G(I(m)) of a whole (E, 4, T) raw motion: overlapping windows, cross-faded."""
    j, t = model.skeleton.num_joints, rep.shape[-1]
    padded = pad_rep(rep, j)
    starts = window_starts(padded.shape[-1])
    outs = _generate(model, encoder, np.stack([padded[..., s:s + WIN] for s in starts]), None, optimize, from_encoder)
    tent = np.minimum(np.arange(WIN) + 0.5, WIN - np.arange(WIN) - 0.5) / (WIN / 2)
    acc, wsum = np.zeros_like(padded), np.zeros(padded.shape[-1])
    vacc, vsum = np.zeros((2, padded.shape[-1])), np.zeros(padded.shape[-1])
    for s, o in zip(starts, outs):
        o = o.copy()
        o[:j] *= np.where((o[:j] * acc[:j, :, s:s + WIN]).sum(1, keepdims=True) < 0, -1.0, 1.0)
        acc[..., s:s + WIN] += o * tent
        wsum[s:s + WIN] += tent
        wv = tent.copy()
        wv[0] = wv[0] if s == 0 else 0.0  # a window's frame 0 has no velocity (windows are rebased)
        vacc[:, s:s + WIN] += o[j, [0, 2]] * wv
        vsum[s:s + WIN] += wv
    out = acc / np.maximum(wsum, 1e-12)
    out[:j] /= np.maximum(np.linalg.norm(out[:j], axis=1, keepdims=True), 1e-12)
    out[j, [0, 2]] = vacc / np.maximum(vsum, 1e-12)
    return out[..., :t]


def crossfade(a: np.ndarray, b: np.ndarray, wb: np.ndarray, n_joints: int) -> np.ndarray:
    """Per-frame mix of two aligned reps: weight ``wb`` (T,) on ``b``."""
    return blend([a, b], [1.0 - wb, wb], n_joints)


# --- seam corrections for masked tasks ------------------------------------------------------------
def _qlog(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) -> rotation vectors (..., 3) (shortest arc)."""
    q = np.where(q[..., :1] < 0, -q, q)
    v = q[..., 1:]
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v * (2 * np.arctan2(n, q[..., :1]) / np.maximum(n, 1e-12))


def _qexp(r: np.ndarray) -> np.ndarray:
    a = np.linalg.norm(r, axis=-1, keepdims=True)
    return np.concatenate([np.cos(a / 2), np.sin(a / 2) * r / np.maximum(a, 1e-12)], axis=-1)


def _two(x: np.ndarray, near: int, far: int) -> np.ndarray:
    """Frames (far, near) of x (E, 4, T) as (E, 4, 2); far falls back to near outside the array."""
    far = far if 0 <= far < x.shape[-1] else near
    return x[..., [far, near]]


def _correct(gen: np.ndarray, ref: np.ndarray, gen_ref: np.ndarray, j: int, blend: int = SEAM) -> np.ndarray:
    """C1 seam: offset generated frames gen (E, 4, n) so they continue the known frames.

    ref / gen_ref (E, 4, 2): the two known frames before the seam (far, near) and the generator's
    version of them. The offset (value and velocity mismatch at the near frame) decays to zero
    over ``blend`` frames with a cubic Hermite; rotations are offset in rotation-vector space
    (left-multiplied), root velocity / height additively."""
    n = gen.shape[-1]
    b = max(1, min(blend, n))
    sv = np.minimum((np.arange(n) + 1.0) / b, 1.0)
    h0, h1 = 2 * sv ** 3 - 3 * sv ** 2 + 1, b * (sv ** 3 - 2 * sv ** 2 + sv)  # (n,)
    qr, qg = np.moveaxis(ref[:j], -1, 0), np.moveaxis(gen_ref[:j], -1, 0)  # (2, J, 4)
    x0 = _qlog(quat_mul(qr[1], quat_conj(qg[1])))
    v0 = _qlog(quat_mul(qr[1], quat_conj(qr[0]))) - _qlog(quat_mul(qg[1], quat_conj(qg[0])))
    off = _qexp(x0[None] * h0[:, None, None] + v0[None] * h1[:, None, None])  # (n, J, 4)
    q = quat_mul(off, np.ascontiguousarray(np.moveaxis(gen[:j], -1, 0)))
    q = quat_continuity(np.concatenate([qr[1:], q]), axis=0)[1:]  # no sign flips at the seam
    out = gen.copy()
    out[:j] = np.moveaxis(q, 0, -1)
    r, g = ref[j, :3], gen_ref[j, :3]
    out[j, :3] += (r[:, 1] - g[:, 1])[:, None] * h0 + ((r[:, 1] - r[:, 0]) - (g[:, 1] - g[:, 0]))[:, None] * h1
    return out


def _fill(model, encoder, rep: np.ndarray, start: int, end: int, context: int, tail: np.ndarray | None = None,
          travel: np.ndarray | None = None) -> np.ndarray:
    """Generate frames [start, end) of ``rep`` (E, 4, T >= 64) left to right. Each 64-frame window
    sees ``context`` known frames before the gap. In-betweening: ``tail`` (T,) bool marks the known
    frames after ``end``; windows that do not reach them take their last ``context`` frames from
    the rough prefill in ``rep``; the last window blends into the tail and its root travel is
    corrected so the gap covers ``travel`` (2,) (x, z). Returns a filled copy."""
    j, t = model.skeleton.num_joints, rep.shape[-1]
    rep = rep.copy()
    cur = start
    while cur < end:
        s = max(0, min(cur - context, t - WIN))
        mask = np.zeros(WIN)
        mask[:cur - s] = 1.0
        final = tail is None or s + WIN >= min(t, end + context)
        if tail is None:
            stop = min(end, s + WIN - EDGE)
        elif final:
            mask = np.maximum(mask, tail[s:s + WIN])
            stop = end
        else:
            mask[WIN - context:] = 1.0
            stop = s + WIN - context
        k0, k1 = cur - s, stop - s
        both = tail is not None and final
        blend = max(1, (k1 - k0) // 2) if both else SEAM
        segs = []
        for gen in _candidates(model, encoder, rep[None, ..., s:s + WIN], mask[None]):
            gen = gen[0]
            seg = _correct(gen[..., k0:k1], _two(rep, cur - 1, cur - 2), _two(gen, k0 - 1, k0 - 2), j,
                           min(SEAM, blend))
            if both:  # and into the known frames after the gap (time reversed)
                seg = _correct(seg[..., ::-1].copy(), _two(rep, end, end + 1), _two(gen, k1, k1 + 1), j,
                               min(SEAM, blend))[..., ::-1]
                if travel is not None:
                    seg[j, [0, 2]] = _fix_travel(seg[j, [0, 2]], travel - rep[j, [0, 2], start:cur].sum(-1))
            segs.append(seg)
        rep[..., cur:stop] = _smoothest(model, segs, rep[..., max(0, cur - 3):cur],
                                        rep[..., stop:stop + 3] if both else None)
        cur = stop
    return rep


def _fix_travel(vel: np.ndarray, total: np.ndarray) -> np.ndarray:
    """Spread (total - sum(vel)) over vel (2, n) with a sine bump (keeps the seam velocities)."""
    n = vel.shape[-1]
    bump = np.sin(np.pi * (np.arange(n) + 0.5) / n)
    return vel + (total - vel.sum(-1))[:, None] * bump / bump.sum()


def _context(encoder, default: int = 32) -> int:
    kind, lo, hi = parse_mask(encoder.cfg.mask)
    return hi if kind in ("prefix", "inbetween") else default


# --- whole-clip reconstruction --------------------------------------------------------------------
@dataclass
class Reconstruction:
    """A clip rebuilt through the generator: ``clip`` (T frames), ``frame_error_cm`` (T,) mean joint
    error per frame against the input (root-relative, cm), ``wplus`` (N, L, D) of the windows that
    start at ``starts`` (N,) (frames of the input, held at its last pose past its end) and the
    ``seams``: frames where the set of windows blended changes."""

    clip: Clip
    frame_error_cm: np.ndarray
    wplus: np.ndarray
    starts: list[int]
    seams: list[int]


def tent_weights(length: int = WIN) -> np.ndarray:
    """(length,) cross-fade weight of a window's frames: 1 at its centre, ~0 at its ends."""
    t = np.arange(length)
    return np.minimum(t + 0.5, length - t - 0.5) / (length / 2)


def blend_weights(starts: list[int], valid: int, frames: int | None = None, trim: int = 0) -> np.ndarray:
    """(N, 64) cross-fade weights of windows starting at ``starts``: a tent (as :func:`tent_weights`)
    over each window's frames but its first and last ``trim`` (a generated window's edge frames are
    its worst; not at the ends of the clip of ``frames`` frames, where no other window covers
    them), zero on frames at or past ``valid`` (frames held past the clip's end)."""
    frames = frames or max(starts) + WIN
    t = np.arange(WIN)
    out = np.zeros((len(starts), WIN))
    for i, s in enumerate(starts):
        lo, hi = (trim if s > 0 else 0), (WIN - trim if s + WIN < frames else WIN)
        out[i] = np.clip(np.minimum(t - lo + 0.5, hi - t - 0.5) / ((hi - lo) / 2), 0.0, None)
    return out * ((np.asarray(starts)[:, None] + t[None]) < valid)


def seam_frames(weights: np.ndarray, starts: list[int], frames: int) -> list[int]:
    """Frames b in 2..frames-2 where a window's weight (N, 64) begins or ends: frames b-1 and b are
    blended from different sets of windows."""
    out = set()
    for w, s in zip(weights, starts):
        on = np.flatnonzero(w > 0)
        if len(on):
            out |= {s + on[0], s + on[-1] + 1}
    return sorted(b for b in out if 2 <= b < frames - 1)


def relative_positions_cm(quats: torch.Tensor, skeleton) -> torch.Tensor:
    """Rotations (..., T, J, 4) -> FK joints (..., T, J, 3) in cm relative to the root joint."""
    from modi.motion.representation import clip_fk

    pos = clip_fk(quats, torch.zeros(quats.shape[:-2] + (3,), dtype=quats.dtype), skeleton)
    return (pos - pos[..., :1, :]) * (skeleton.unit_to_metre * 100.0)


def frame_errors_cm(a: Clip, b: Clip, skeleton) -> np.ndarray:
    """(T,) mean root-relative joint error (cm) per frame between two clips (their common frames)."""
    t = min(a.num_frames, b.num_frames)
    pa, pb = (relative_positions_cm(torch.as_tensor(c.quats[:t], dtype=torch.float64), skeleton) for c in (a, b))
    return (pa - pb).norm(dim=-1).mean(-1).numpy()


def window_errors_cm(outs: np.ndarray, quats: np.ndarray, starts: list[int], skeleton) -> np.ndarray:
    """(N, 64) mean root-relative joint error (cm) of each generated window (N, E, 4, 64) on its
    frames against the clip's rotations ``quats`` (T, J, 4)."""
    j = skeleton.num_joints
    idx = np.asarray(starts)[:, None] + np.arange(WIN)[None]
    q = torch.as_tensor(np.ascontiguousarray(np.moveaxis(outs[:, :j], -1, 1)))  # (N, 64, J, 4)
    goal = relative_positions_cm(torch.as_tensor(quats[idx], dtype=q.dtype), skeleton)
    return (relative_positions_cm(q, skeleton) - goal).norm(dim=-1).mean(-1).numpy()


def fit_clip_wplus(model, windows: np.ndarray, starts: list[int], quats: np.ndarray, weights: np.ndarray,
                   init: torch.Tensor, steps: int, lr: float = 0.03, pos_weight: float = 0.1,
                   active: np.ndarray | None = None, fixed: np.ndarray | None = None,
                   ref_error: float = 0.0) -> torch.Tensor:
    """Adam on the W+ (N, L, D) of a clip's windows (N, E, 4, 64) at once, the loss taken on the
    cross-faded clip: ``pos_weight`` x MSE of its root-relative FK joints (cm²) against the input's
    rotations ``quats`` (T, J, 4) on the frames ``weights`` (N, 64) reach, plus the windows' MSE on
    the normalised tensor (keeps root and contact features in the data's range). Blending inside
    the loss fits each window where it counts and makes neighbours agree at the seams. Only the
    ``active`` (N,) bool windows move; the others enter the blend as ``fixed`` (N, E, 4, 64) raw
    outputs (needed when some are inactive). ``ref_error`` > 0: a window whose first error is below
    it (cm) steps less, in proportion (down to a tenth). Returns W+ (N, L, D)."""
    from modi.nn.encoder import prepare_input

    j, norm, sk = model.skeleton.num_joints, model.normalizer, model.skeleton
    active = np.ones(len(starts), bool) if active is None else np.asarray(active, bool)
    w_all = init.detach().clone()
    if steps <= 0 or not active.any():
        return w_all
    ref = torch.as_tensor(quats, dtype=torch.float32)
    idx = torch.as_tensor(np.asarray(starts)[:, None] + np.arange(WIN)[None])
    wts = torch.as_tensor(weights, dtype=torch.float32)
    seen = torch.zeros(len(ref)).index_add_(0, idx.reshape(-1), wts.reshape(-1)) > 0
    goal = relative_positions_cm(ref[seen], sk)
    base = torch.zeros(ref.shape)
    if not active.all():  # the inactive windows' share of the blend, on the input's hemisphere
        q = torch.as_tensor(np.moveaxis(fixed[~active, :j], -1, 1), dtype=torch.float32)
        r = ref[idx[~active]]
        q = q * torch.where((q * r).sum(-1, keepdim=True) < 0, -1.0, 1.0) * wts[~active][..., None, None]
        base.index_add_(0, idx[~active].reshape(-1), q.flatten(0, 1))
    on = torch.as_tensor(active)
    target, idx_on, wts_on = prepare_input(model, windows[active]), idx[on], wts[on]
    w0 = w_all[on]
    delta = torch.zeros_like(w0, requires_grad=True)
    scale = torch.ones(len(w0), 1, 1)
    opt = torch.optim.Adam([delta], lr=lr)
    with torch.enable_grad():
        for step in range(steps):
            pred = model.latent_synthesis(w0 + scale * delta)
            q = norm.denormalize(pred)[:, :j].permute(0, 3, 1, 2)  # (n, 64, J, 4)
            sign = torch.where((q.detach() * ref[idx_on]).sum(-1, keepdim=True) < 0, -1.0, 1.0)
            if step == 0 and ref_error > 0:  # windows that already fit take smaller steps
                with torch.no_grad():
                    err = (relative_positions_cm(q, sk) - relative_positions_cm(ref[idx_on], sk)).norm(dim=-1).mean(-1)
                    err = (err * wts_on).sum(1) / wts_on.sum(1).clamp_min(1e-12)
                    scale = (err / ref_error).clamp(0.1, 1.0)[:, None, None]
            acc = base.index_add(0, idx_on.reshape(-1), (q * sign * wts_on[..., None, None]).flatten(0, 1))
            blended = acc / acc.norm(dim=-1, keepdim=True).clamp_min(1e-8)
            pos = relative_positions_cm(blended[seen], sk)
            loss = ((pred - target) ** 2).mean() + pos_weight * ((pos - goal) ** 2).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
    w_all[on] = (w0 + scale * delta).detach()
    return w_all


def default_steps(n_windows: int) -> int:
    """Refinement steps of a clip cut into ``n_windows`` windows when none are asked for (the same
    on every machine): RECON_ONE_WINDOW_STEPS for one window, else RECON_CLIP_STEPS. A step costs
    about the same per second of motion at any length (a window every 32 frames)."""
    return RECON_ONE_WINDOW_STEPS if int(n_windows) <= 1 else RECON_CLIP_STEPS


def reconstruct_rep(model, encoder, rep: np.ndarray, steps: int | None = None, stride: int | None = None,
                    root: str = "input", lr: float | None = None, min_error: float | None = None,
                    ref_error: float | None = None, trim: int | None = None):
    """Whole (E, 4, T) raw motion -> (reconstruction (E, 4, T), W+ (N, L, D), window starts (N,),
    seam frames).

    Windows every ``stride`` frames are encoded in one batch; those whose mean error exceeds
    ``min_error`` cm (0: all, without decoding them first) are refined together for ``steps`` Adam
    steps at ``lr`` (:func:`fit_clip_wplus`, ``ref_error``), decoded and cross-faded with tent
    weights that skip ``trim`` edge frames (:func:`blend_weights`). ``root`` 'input' keeps the
    input's root trajectory (ground velocity, height) exactly and takes the pose (every rotation,
    the root's included) and the contacts from the generator; 'model' takes the root from the
    generator too. None takes the RECON_* defaults (``steps``: :func:`default_steps`)."""
    if root not in ("input", "model"):
        raise ValueError(f"root must be 'input' or 'model', got {root!r}")
    stride = RECON_STRIDE if stride is None else int(stride)
    lr = RECON_LR if lr is None else lr
    min_error = RECON_MIN_ERROR if min_error is None else min_error
    ref_error = RECON_REF_ERROR if ref_error is None else ref_error
    trim = RECON_TRIM if trim is None else int(trim)
    if not 1 <= stride <= WIN:
        raise ValueError(f"stride must lie in 1..{WIN}, got {stride}")
    trim = max(0, min(trim, (WIN - stride) // 2))  # every frame keeps a window that weighs it
    j, t = model.skeleton.num_joints, rep.shape[-1]
    padded = pad_rep(rep, j)
    quats = np.ascontiguousarray(np.moveaxis(padded[:j], -1, 0))
    starts = window_starts(padded.shape[-1], WIN, stride)
    steps = default_steps(len(starts)) if steps is None else int(steps)
    windows = np.stack([padded[..., s:s + WIN] for s in starts])
    weights = blend_weights(starts, t, padded.shape[-1], trim)
    w = invert(model, torch.as_tensor(windows).float(), encoder)
    if steps > 0 and min_error <= 0:  # every window refined: no need to decode the encoder's W+ first
        w = fit_clip_wplus(model, windows, starts, quats, weights, w, steps, lr, ref_error=ref_error)
        outs = model.synthesize_raw(w, fast=True).cpu().double().numpy()
    else:
        outs = model.synthesize_raw(w, fast=True).cpu().double().numpy()
        if steps > 0:
            err = window_errors_cm(outs, quats, starts, model.skeleton)
            active = (err * weights).sum(1) / np.maximum(weights.sum(1), 1e-12) > min_error
            if active.any():
                w = fit_clip_wplus(model, windows, starts, quats, weights, w, steps, lr, active=active, fixed=outs,
                                   ref_error=ref_error)
                outs[active] = model.synthesize_raw(w[torch.as_tensor(active)], fast=True).cpu().double().numpy()
    out = _crossfade_windows(outs, starts, weights, padded.shape[-1], j)
    if root == "input":
        out[j, :3] = padded[j, :3]
    return out[..., :t], w, starts, seam_frames(weights, starts, t)


def encode_window(model, encoder, raw: np.ndarray, steps: int | None = None) -> np.ndarray:
    """The default import of one rebased 64-frame window raw (E, 4, 64): the encoder's W+, refined
    as :func:`reconstruct_rep` refines a one-window clip (``steps`` None: :func:`default_steps`).
    Returns W+ (L, D) float32 whose G(W+) reproduces the window, its own root path included."""
    if raw.shape[-1] != WIN:
        raise ValueError(f"encode_window takes a {WIN}-frame window, got {raw.shape[-1]} frames")
    _, w, _, _ = reconstruct_rep(model, encoder, np.asarray(raw, np.float64), steps=steps, root="model")
    return w[0].detach().cpu().numpy().astype(np.float32)


def _crossfade_windows(outs: np.ndarray, starts: list[int], weights: np.ndarray, frames: int, j: int) -> np.ndarray:
    """Generated windows (N, E, 4, 64) -> (E, 4, frames): quaternions sign-aligned and nlerped, the
    rest averaged, with per-frame weights (N, 64); root velocities skip each window's frame 0
    (windows are rebased: it holds no velocity) unless the window starts the clip."""
    acc, wsum = np.zeros(outs.shape[1:3] + (frames,)), np.zeros(frames)
    vacc, vsum = np.zeros((2, frames)), np.zeros(frames)
    for s, o, wt in zip(starts, outs, weights):
        o = o.copy()
        o[:j] *= np.where((o[:j] * acc[:j, :, s:s + WIN]).sum(1, keepdims=True) < 0, -1.0, 1.0)
        acc[..., s:s + WIN] += o * wt
        wsum[s:s + WIN] += wt
        wv = wt.copy()
        wv[0] = wv[0] if s == 0 else 0.0
        vacc[:, s:s + WIN] += o[j, [0, 2]] * wv
        vsum[s:s + WIN] += wv
    # frames no weight reaches (held frames past the clip's end) fall back to plain averages
    out = acc / np.where(wsum > 0, wsum, 1.0)
    out[:j] /= np.maximum(np.linalg.norm(out[:j], axis=1, keepdims=True), 1e-12)
    out[j, [0, 2]] = vacc / np.where(vsum > 0, vsum, 1.0)
    return out


def reconstruct_clip(model, encoder, clip: Clip, steps: int | None = None, stride: int | None = None,
                     root: str = "input", **options) -> Reconstruction:
    """The whole clip through the generator (the default of ``modi invert`` and :func:`invert_clip`;
    :func:`reconstruct_rep` has the options). With ``root`` 'input' the output's root positions are
    the input's exactly."""
    out, w, starts, seams = reconstruct_rep(model, encoder, to_rep(clip), steps, stride, root, **options)
    rec = to_clip(out, model, clip.root_pos[0])
    if root == "input":
        rec = Clip(rec.quats, clip.root_pos.copy(), rec.contacts)
    return Reconstruction(rec, frame_errors_cm(rec, clip, model.skeleton), w.cpu().numpy(), starts, seams)


# --- applications ---------------------------------------------------------------------------------
def invert_clip(model, encoder, clip: Clip, optimize: int = 0, from_encoder: bool = False) -> Clip:
    """G(I(m)) of a whole clip: :func:`reconstruct_clip` (windows refined together, the input's root
    trajectory kept). With ``optimize`` > 0 the earlier per-window path instead: Adam on each
    window's W+ for that many steps (init w̄, or the encoder's W+), cross-faded by :func:`project`."""
    if optimize:
        return to_clip(project(model, encoder, to_rep(clip), optimize, from_encoder), model, clip.root_pos[0])
    return reconstruct_clip(model, encoder, clip).clip


def complete_windows(model, encoder, raw: np.ndarray, prefix: int) -> np.ndarray:
    """Batched prediction from a prefix for 64-frame windows (N, E, 4, 64) (for evaluation)."""
    j = model.skeleton.num_joints
    raw = np.asarray(raw, dtype=np.float64)
    mask = np.zeros((len(raw), WIN))
    mask[:, :prefix] = 1.0
    held = np.stack([pad_rep(r[..., :prefix], j, WIN) for r in raw])  # the frames after the cut unseen
    cands = _candidates(model, encoder, raw, mask, held)
    out = raw.copy()
    for i in range(len(raw)):
        segs = [_correct(gen[i, ..., prefix:], _two(raw[i], prefix - 1, prefix - 2),
                         _two(gen[i], prefix - 1, prefix - 2), j) for gen in cands]
        out[i, ..., prefix:] = _smoothest(model, segs, raw[i, ..., max(0, prefix - 3):prefix])
    return out


def complete(model, encoder, clip: Clip, prefix: int, frames: int | None = None) -> Clip:
    """Keep frames [0, prefix) exactly and predict the rest up to ``frames`` (default: the clip's length)."""
    j = model.skeleton.num_joints
    total = frames or clip.num_frames
    if not 1 <= prefix < total:
        raise ValueError(f"prefix must lie in 1..{total - 1} (output length {total} frames)")
    rep = pad_rep(to_rep(clip)[..., :prefix], j, max(total + EDGE, WIN))  # the last window ends past the output
    out = _fill(model, encoder, rep, prefix, total, min(_context(encoder), WIN - EDGE - 16))
    return to_clip(out[..., :total], model, clip.root_pos[0])


def inbetween(model, encoder, clip: Clip, keep: int) -> Clip:
    """Keep the first and last ``keep`` frames exactly and generate the frames between them (the
    character still arrives where the input's last frames are)."""
    j, t = model.skeleton.num_joints, clip.num_frames
    if keep < 1 or 2 * keep >= t:
        raise ValueError(f"keep must lie in 1..{(t - 1) // 2} for a {t}-frame clip")
    rep = pad_rep(to_rep(clip), j)
    travel = rep[j, [0, 2], keep:t - keep].sum(-1)
    tail = np.zeros(rep.shape[-1], bool)
    tail[t - keep:] = True
    rep[..., keep:t - keep] = _prefill(rep, keep, t - keep, j)
    out = _fill(model, encoder, rep, keep, t - keep, min(_context(encoder, keep), WIN // 2 - 8), tail, travel)
    return to_clip(out[..., :t], model, clip.root_pos[0])


def _prefill(rep: np.ndarray, a: int, b: int, j: int) -> np.ndarray:
    """Rough fill of frames [a, b): slerp the poses between frames a-1 and b, linear root velocity."""
    n = b - a
    w = (np.arange(n) + 1) / (n + 1)
    q0, q1 = rep[:j, :, a - 1], rep[:j, :, b]  # (J, 4)
    q = quat_slerp(np.broadcast_to(q0, (n,) + q0.shape), np.broadcast_to(q1, (n,) + q1.shape),
                   np.repeat(w[:, None], j, 1))
    out = np.zeros(rep.shape[:-1] + (n,))
    out[:j] = np.transpose(q, (1, 2, 0))
    out[j:] = rep[j:, :, a - 1:a] * (1 - w) + rep[j:, :, b:b + 1] * w
    out[j, [0, 2]] = _fix_travel(out[j, [0, 2]], rep[j, [0, 2], a:b].sum(-1))
    return out


def _yaw(q: np.ndarray) -> float:
    """Heading (rad) of a root quaternion (w, x, y, z): the rotated +Z axis on the ground plane."""
    w, x, y, z = q
    fx, fz = 2 * (x * z + w * y), 1 - 2 * (x * x + y * y)
    return float(np.arctan2(fx, fz))


def fuse(model, encoder, a: Clip, b: Clip, cut: int, b_from: int | None = None, align: bool = True,
         regenerate: int | None = None) -> tuple[Clip, Clip]:
    """A[:cut] then B[b_from:] (b_from defaults to cut), B turned to A's heading at the cut, then
    G(I(m)). ``regenerate`` K: keep the splice except +-K frames around the cut (cross-faded over
    K more). Returns (fused, naive splice)."""
    j = model.skeleton.num_joints
    b_from = cut if b_from is None else b_from
    if not 1 <= cut <= a.num_frames or not 0 <= b_from < b.num_frames:
        raise ValueError(f"cut must lie in 1..{a.num_frames} and B's start in 0..{b.num_frames - 1}")
    ra, rb = to_rep(a)[..., :cut], to_rep(b)[..., b_from:].copy()
    if align:
        d = _yaw(ra[0, :, -1]) - _yaw(rb[0, :, 0])
        rot = np.array([np.cos(d / 2), 0.0, np.sin(d / 2), 0.0])
        rb[0] = quat_mul(np.tile(rot, (rb.shape[-1], 1)), rb[0].T.copy()).T
        vx, vz = rb[j, 0].copy(), rb[j, 2].copy()
        rb[j, 0], rb[j, 2] = np.cos(d) * vx + np.sin(d) * vz, -np.sin(d) * vx + np.cos(d) * vz
    rb[j, [0, 2], 0] = ra[j, [0, 2], -1]  # no jump in travel across the cut
    spliced = np.concatenate([ra, rb], -1)
    out = project(model, encoder, spliced)
    if regenerate is not None:
        dist = np.abs(np.arange(spliced.shape[-1]) - cut + 0.5)
        wgen = np.clip(2.0 - dist / max(1, regenerate), 0.0, 1.0)
        out = crossfade(spliced, out, 0.5 - 0.5 * np.cos(np.pi * wgen), j)
    return to_clip(out, model, a.root_pos[0]), to_clip(spliced, model, a.root_pos[0])


def denoise(model, encoder, clip: Clip, sigma: float = 0.0, seed: int = 0) -> tuple[Clip, Clip]:
    """G(I(m)) of a noisy clip; ``sigma`` > 0 first adds N(0, sigma²) noise in normalised units
    (for demonstrations). Returns (denoised, the noisy input actually used)."""
    rep = to_rep(clip)
    if sigma > 0:
        norm = model.normalizer
        n = norm.normalize(rep.astype(np.float32)).astype(np.float64)
        n[:model.skeleton.num_joints + 1] += sigma * np.random.default_rng(seed).standard_normal(
            n[:model.skeleton.num_joints + 1].shape)
        rep = norm.denormalize(n.astype(np.float32)).astype(np.float64)
    return to_clip(project(model, encoder, rep), model, clip.root_pos[0]), to_clip(rep, model, clip.root_pos[0])


def rough_edit(clip: Clip, model, joint: str, angle: float, axis: str = "y", frames: tuple[int, int] | None = None):
    """A deliberately crude spatial edit: rotate ``joint``'s local rotation by ``angle`` degrees about
    its local ``axis`` on frames [a, b) (default: the second half)."""
    names = list(model.skeleton.names)
    if joint not in names:
        raise ValueError(f"no joint {joint!r}; joints: {', '.join(names)}")
    a, b = frames or (clip.num_frames // 2, clip.num_frames)
    v = np.zeros(3)
    v["xyz".index(axis.lower())] = 1.0
    half = np.radians(angle) / 2
    r = np.concatenate([[np.cos(half)], np.sin(half) * v])
    q = clip.quats.copy()
    k = names.index(joint)
    q[a:b, k] = quat_mul(q[a:b, k], np.tile(r, (len(q[a:b, k]), 1)))
    return Clip(q, clip.root_pos.copy(), clip.contacts.copy())


def edit_spatial(model, encoder, clip: Clip, joint: str | None = None, angle: float = 0.0, axis: str = "y",
                 frames: tuple[int, int] | None = None) -> tuple[Clip, Clip]:
    """Make a roughly edited clip natural: G(I(m)). With ``joint`` the rough edit is applied here
    first (reference demo: RightArm / UpperArm +110° about y on the second half). Returns (out, edited)."""
    edited = rough_edit(clip, model, joint, angle, axis, frames) if joint else clip
    return to_clip(project(model, encoder, to_rep(edited)), model, edited.root_pos[0]), edited
