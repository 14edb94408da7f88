"""Optimisation-based inversion (the baseline), pose-error metrics and ``modi eval-encoder``.

Units: MPJPE in cm (root-aligned: each frame's root joint subtracted; global: trajectories
start at the same x/z origin), rotation error in degrees (geodesic angle of every joint's
quaternion, the root's global one included), times in ms per 64-frame clip.
"""
from __future__ import annotations

import math
import os
import time

import numpy as np
import torch

from .encoder import local_positions_cm, prepare_input
from .motion import representation_to_joints, split_representation


def pose_errors(raw_pred: torch.Tensor, raw_gt: torch.Tensor, skeleton) -> dict[str, torch.Tensor]:
    """raw (B, E, 4, T) pairs -> per-clip (B,) mpjpe_cm, mpjpe_global_cm, rot_deg (float64 FK)."""
    p, g = torch.as_tensor(raw_pred).double().cpu(), torch.as_tensor(raw_gt).double().cpu()
    jp, jg = _global_positions_cm(p, skeleton), _global_positions_cm(g, skeleton)
    local = ((jp - jp[..., :1, :]) - (jg - jg[..., :1, :])).norm(dim=-1).mean(dim=(1, 2))
    glob = (jp - jg).norm(dim=-1).mean(dim=(1, 2))
    qp, _, _ = split_representation(p, skeleton.num_joints)
    qg, _, _ = split_representation(g, skeleton.num_joints)
    dot = (qp * qg).sum(-1).abs().clamp(max=1.0)
    rot = torch.rad2deg(2 * torch.acos(dot)).mean(dim=(1, 2))
    return {"mpjpe_cm": local, "mpjpe_global_cm": glob, "rot_deg": rot}


def optimize_wplus(model, raw, steps: int = 1000, lr: float = 0.1, pos_weight: float = 3e-3,
                   init: torch.Tensor | None = None, mask: torch.Tensor | None = None, batch: int = 32,
                   progress: bool = False, schedule: bool = True, global_weight: float = 0.0) -> torch.Tensor:
    """Adam on W+ per clip: raw (B, E, 4, 64) -> W+ (B, n_latent, D).

    Loss per clip: MSE on the normalised tensor (known frames of ``mask`` (B, 64) only) +
    ``pos_weight`` x MSE of root-trajectory-free FK positions (cm²) [+ ``global_weight`` x MSE of
    the FK positions with the trajectory (cm²); 0, the baseline, leaves it out]. Starts at ``init`` (default
    w̄); lr warms up over 5 % of the steps and ramps down (cosine) over the last 25 %, as the
    StyleGAN2 projector (``schedule=False``: constant lr). Clips are optimised as a batch: each
    clip's W+ only sees its own loss, so batching does not change the result (up to float
    rounding, which Adam's first steps amplify for near-zero gradients)."""
    from tqdm import tqdm

    target = prepare_input(model, raw)
    sk, norm = model.skeleton, model.normalizer
    outs = []
    bar = tqdm(total=steps * math.ceil(len(target) / batch), disable=not progress, unit="step", leave=False)
    for i in range(0, len(target), batch):
        tgt = target[i:i + batch]
        m = torch.ones(len(tgt), tgt.shape[-1]) if mask is None else mask[i:i + batch].float()
        m = m.to(tgt.device)[:, None, None, :]
        raw_t = norm.denormalize(tgt)
        pos_t = local_positions_cm(raw_t, sk)
        glob_t = _global_positions_cm(raw_t, sk) if global_weight else None
        w0 = model.w_avg.expand(len(tgt), model.n_latent, -1) if init is None else init[i:i + batch]
        w = w0.detach().clone().to(tgt.device).requires_grad_(True)
        opt = torch.optim.Adam([w], lr=lr, betas=(0.9, 0.999))
        for s in range(steps):
            t = s / max(1, steps)
            ramp = min(1.0, (1.0 - t) / 0.25)
            ramp = (0.5 - 0.5 * math.cos(math.pi * ramp)) * min(1.0, (t + 1e-9) / 0.05 + 0.05)
            opt.param_groups[0]["lr"] = lr * ramp if schedule else lr
            pred = model.G.synthesis(w)
            rec = ((pred - tgt) ** 2 * m).sum(dim=(1, 2, 3)) / (m.sum(dim=(1, 2, 3)) * tgt.shape[1] * tgt.shape[2])
            raw_p = norm.denormalize(pred)
            pos_p = local_positions_cm(raw_p, sk)
            mt = m[:, 0, 0, :, None, None]
            n_coords = mt.sum(dim=(1, 2, 3)) * pos_t.shape[2] * 3
            loss = rec + pos_weight * ((pos_p - pos_t) ** 2 * mt).sum(dim=(1, 2, 3)) / n_coords
            if global_weight:
                glob_p = _global_positions_cm(raw_p, sk)
                loss = loss + global_weight * ((glob_p - glob_t) ** 2 * mt).sum(dim=(1, 2, 3)) / n_coords
            loss = loss.sum()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            bar.update(1)
        outs.append(w.detach())
    bar.close()
    return torch.cat(outs)


REFINE_GLOBAL_WEIGHT = 3e-4


def refine_wplus(model, raw, init: torch.Tensor, steps: int, mask: torch.Tensor | None = None,
                 batch: int = 32, progress: bool = False) -> torch.Tensor:
    """A few Adam steps from the encoder's W+ ``init`` (B, n_latent, D): the peak lr shrinks with the
    step count (0.1 at 100 steps and more, 0.01 at 10), since a start this close is overshot by the
    baseline's 0.1, and the loss keeps the global trajectory too (``REFINE_GLOBAL_WEIGHT``), which the
    root-free terms alone let drift. On the 16 eval-encoder windows, 10 steps: 2.08 -> 2.02 cm
    root-aligned and 6.0 -> 3.1 cm global; 100 steps: 1.12 / 1.47 cm (100 from w̄: 1.45 / 7.2)."""
    return optimize_wplus(model, raw, steps=steps, lr=0.1 * min(1.0, steps / 100), init=init, mask=mask,
                          batch=batch, progress=progress, global_weight=REFINE_GLOBAL_WEIGHT)


def _global_positions_cm(raw: torch.Tensor, skeleton) -> torch.Tensor:
    """(B, E, 4, T) raw -> FK joints (B, T, J, 3) in cm, trajectory included."""
    return representation_to_joints(raw, skeleton) * (skeleton.unit_to_metre * 100.0)


def _synth(model, wplus, batch: int = 32) -> torch.Tensor:
    return model.synthesize_raw(wplus, batch=batch).cpu()


def joint_speed_stats(raw: torch.Tensor, skeleton) -> tuple[torch.Tensor, torch.Tensor]:
    """raw (B, E, 4, T) -> per-frame max-over-joints speed (B, T-1) cm/frame and velocity jump
    |v(t+1) - v(t)| (B, T-2) cm/frame², global positions."""
    j = _global_positions_cm(torch.as_tensor(raw).double(), skeleton)
    v = j[:, 1:] - j[:, :-1]
    return v.norm(dim=-1).amax(-1), (v[:, 1:] - v[:, :-1]).norm(dim=-1).amax(-1)


def eval_encoder(model, encoder, dataset, n: int = 32, steps=(100, 1000), batch: int = 32, refine=(10,),
                 continuity: bool = True, progress: bool = True, official_steps=(100,)) -> dict:
    """Encoder vs optimisation (ours: from w̄ with the projector's lr schedule, ``steps``), the
    official inverse_optim.py setup (from randn, constant lr 0.1, ``official_steps``; keys
    ``*_opt{s}_official``) and the hybrid encoder + ``refine`` Adam steps on ``n`` test windows
    (evenly spaced over the test split)."""
    from .encoder import invert

    test = dataset.test if len(dataset.test) else dataset.train
    idx = np.linspace(0, len(test) - 1, min(n, len(test))).round().astype(int)
    gt = torch.as_tensor(test[idx]).float()
    res: dict = {"n": len(gt), "threads": torch.get_num_threads(), "loadavg_1min": round(os.getloadavg()[0], 2),
                 "encoder_mask": encoder.cfg.mask}

    def record(name, raw):
        for k, v in pose_errors(raw, gt, model.skeleton).items():
            res[f"{k.replace('_cm', '')}_cm_{name}" if "cm" in k else f"{k}_{name}"] = round(float(v.mean()), 3)

    invert(model, gt[:2], encoder)  # warm-up
    t0 = time.perf_counter()
    w = invert(model, gt, encoder, batch=batch)
    t1 = time.perf_counter()
    raw = _synth(model, w, batch)
    t2 = time.perf_counter()
    res["ms_per_clip_encoder"] = round(1000 * (t2 - t0) / len(gt), 2)       # W+ and G, batched
    res["ms_per_clip_encoder_wplus_only"] = round(1000 * (t1 - t0) / len(gt), 2)
    lat = []
    for i in range(min(16, len(gt))):
        t = time.perf_counter()
        _synth(model, invert(model, gt[i:i + 1], encoder), 1)
        lat.append(time.perf_counter() - t)
    res["ms_latency_encoder_batch1"] = round(1000 * float(np.median(lat)), 2)
    record("encoder", raw)
    for s in steps:
        t = time.perf_counter()
        w = optimize_wplus(model, gt, steps=s, batch=batch, progress=progress)
        raw = _synth(model, w, batch)
        res[f"ms_per_clip_opt{s}"] = round(1000 * (time.perf_counter() - t) / len(gt), 2)
        record(f"opt{s}", raw)
    for s in official_steps:
        g = torch.Generator().manual_seed(0)
        init = torch.randn(len(gt), model.n_latent, model.G.cfg.latent_dim, generator=g)
        t = time.perf_counter()
        w = optimize_wplus(model, gt, steps=s, batch=batch, init=init, schedule=False, progress=progress)
        raw = _synth(model, w, batch)
        res[f"ms_per_clip_opt{s}_official"] = round(1000 * (time.perf_counter() - t) / len(gt), 2)
        record(f"opt{s}_official", raw)
    for s in refine:
        t = time.perf_counter()
        w = refine_wplus(model, gt, invert(model, gt, encoder, batch=batch), s, batch=batch)
        raw = _synth(model, w, batch)
        res[f"ms_per_clip_encoder_refine{s}"] = round(1000 * (time.perf_counter() - t) / len(gt), 2)
        record(f"encoder_refine{s}", raw)
    big = max(steps) if steps else None
    if big:
        res[f"speedup_vs_opt{big}"] = round(res[f"ms_per_clip_opt{big}"] / res["ms_per_clip_encoder"], 1)
    if continuity:
        res.update(prefix_continuity(model, encoder, gt, dataset))
    return res


def prefix_continuity(model, encoder, gt: torch.Tensor, dataset, prefix: int | None = None) -> dict:
    """Complete each window from its first ``prefix`` frames; compare the joint speed / velocity
    jump across the cut with the 99th percentile of the same quantities on the test data."""
    from .apps import complete_windows
    from .encoder import parse_mask

    kind, lo, hi = parse_mask(encoder.cfg.mask)
    prefix = prefix or (hi if kind == "prefix" else 32)
    out = complete_windows(model, encoder, gt.numpy(), prefix)
    speed, jump = joint_speed_stats(torch.as_tensor(out), model.skeleton)
    test = dataset.test if len(dataset.test) else dataset.train
    sample = test[np.linspace(0, len(test) - 1, min(512, len(test))).round().astype(int)]
    d_speed, d_jump = joint_speed_stats(torch.as_tensor(sample), model.skeleton)
    # frame index t of `speed` is the step t -> t+1, so the cut step (N-1 -> N) is t = N-1;
    # velocity jumps touching the cut: t = N-2 (v(N-1) -> v(N)) and N-1 (v(N) -> v(N+1)).
    cut_speed = speed[:, prefix - 1]
    cut_jump = jump[:, prefix - 2:prefix].amax(-1)
    after = jump[:, prefix:prefix + 16].amax(-1)  # inside the blend that follows the cut
    p99 = torch.quantile(d_jump.flatten(), 0.99)
    return {"prefix": prefix, "cut_speed_cm_max": round(float(cut_speed.max()), 3),
            "cut_speed_cm_mean": round(float(cut_speed.mean()), 3),
            "data_speed_cm_p99": round(float(torch.quantile(d_speed.flatten(), 0.99)), 3),
            "cut_jump_cm_max": round(float(cut_jump.max()), 3), "cut_jump_cm_mean": round(float(cut_jump.mean()), 3),
            "data_jump_cm_p99": round(float(p99), 3), "cut_jump_above_p99": int((cut_jump > p99).sum()),
            "blend_jump_cm_max": round(float(after.max()), 3), "blend_jump_above_p99": int((after > p99).sum()),
            "data_blend_above_p99_frac": round(float((d_jump[:, prefix:prefix + 16].amax(-1) > p99).float().mean()), 3),
            "n_windows": len(gt)}
