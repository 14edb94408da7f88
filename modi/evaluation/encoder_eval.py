"""``modi eval-encoder``: the encoder against optimisation on evenly spaced test windows, and the
prediction-from-prefix seam check.

Units: MPJPE in cm (root-aligned and global, as :func:`modi.apps.inversion.pose_errors`), rotation
error in degrees, times in ms per 64-frame clip.
"""
from __future__ import annotations

import os
import time

import numpy as np
import torch

from modi.apps.clips import complete_windows, default_steps, encode_window
from modi.apps.inversion import joint_speed_stats, optimize_wplus, pose_errors, refine_wplus
from modi.nn.encoder import invert, parse_mask


def _synth(model, wplus, batch: int = 32) -> torch.Tensor:
    return model.synthesize_raw(wplus, batch=batch).cpu()


def eval_encoder(model, encoder, dataset, n: int = 32, steps=(100, 1000), batch: int = 32, refine=(10,),
                 continuity: bool = True, progress: bool = True, official_steps=(100,)) -> dict:
    """Encoder vs optimisation (ours: from w̄ with the projector's lr schedule, ``steps``), the
    official inverse_optim.py setup (from randn, constant lr 0.1, ``official_steps``; keys
    ``*_opt{s}_official``), the hybrid encoder + ``refine`` Adam steps, and the default import path
    (``*_import``: :func:`modi.apps.clips.encode_window`, one window at a time) on ``n`` test windows
    (evenly spaced over the test split)."""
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
    lat = []  # the default import path: each window alone, as a user imports one 64-frame clip
    outs = []
    encode_window(model, encoder, gt[0].double().numpy())  # warm-up
    for x in gt.double().numpy():
        t = time.perf_counter()
        w1 = encode_window(model, encoder, x)
        outs.append(_synth(model, torch.as_tensor(w1)[None], 1))
        lat.append(time.perf_counter() - t)
    res["ms_per_clip_import"] = round(1000 * float(np.mean(lat)), 2)
    res["import_steps"] = default_steps(1)
    record("import", torch.cat(outs))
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
