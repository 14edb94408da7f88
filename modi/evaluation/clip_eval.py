"""``modi eval-clips``: whole-clip reconstruction of real clips through the generator.

Per clip: mean per-frame joint error (cm, root-relative: each frame's root joint subtracted, so
the root trajectory does not count), the same with the trajectory (world), the largest joint
velocity jump (cm/frame², global positions, :func:`modi.apps.inversion.joint_speed_stats`) at the
window seams against the data's 99th percentile, and seconds per 10 s of motion (wall clock and
process CPU time, so a busy machine can be told apart).

Methods are named by a spec (:func:`parse_method`):

* ``windows`` / ``windows+N``: the earlier path (:func:`modi.apps.clips.project`): windows every
  32 frames encoded one by one [+ N Adam steps each, ``refine_wplus``], the root from the generator;
* ``steps=K,stride=S,root=R,lr=L,min_error=E,ref_error=F,trim=M``: :func:`modi.apps.clips.reconstruct_clip`
  (keys left out take its defaults; ``default`` is all of them).
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import torch

from modi.apps.clips import (
    WIN,
    blend_weights,
    frame_errors_cm,
    pad_rep,
    project,
    reconstruct_clip,
    seam_frames,
    to_clip,
    to_rep,
    window_starts,
)
from modi.apps.inversion import joint_speed_stats
from modi.motion.representation import clip_fk, clip_to_representation

_KEYS = {"steps": int, "stride": int, "root": str, "lr": float, "min_error": float,
         "ref_error": float, "trim": int}


def parse_method(spec: str):
    """Method spec -> fn(model, encoder, clip) -> (Clip, seam frames); ValueError for a bad spec."""
    spec = spec.strip()
    if spec == "windows" or spec.startswith("windows+"):
        steps = int(spec.split("+", 1)[1]) if "+" in spec else 0

        def run_windows(model, encoder, clip):
            rep = to_rep(clip)
            out = project(model, encoder, rep, steps, from_encoder=True)
            starts = window_starts(pad_rep(rep, model.skeleton.num_joints).shape[-1])
            seams = seam_frames(blend_weights(starts, clip.num_frames), starts, clip.num_frames)
            return to_clip(out, model, clip.root_pos[0]), seams
        return run_windows
    kw: dict = {}
    if spec != "default":
        for part in filter(None, spec.split(",")):
            key, _, value = part.partition("=")
            if key not in _KEYS or not value:
                raise ValueError(f"bad method {spec!r}: use windows, windows+N, default or key=value,... with keys "
                                 f"{', '.join(_KEYS)}")
            kw[key] = _KEYS[key](value)

    def run(model, encoder, clip):
        rec = reconstruct_clip(model, encoder, clip, **kw)
        return rec.clip, rec.seams
    return run


def data_jump_p99(model, dataset=None, clips=None) -> float:
    """99th percentile of the per-frame joint velocity jump (cm/frame²) of real motion: up to 512
    evenly spaced test windows of ``dataset``, else the frames of ``clips``."""
    if dataset is not None:
        test = dataset.test if len(dataset.test) else dataset.train
        sample = test[np.linspace(0, len(test) - 1, min(512, len(test))).round().astype(int)]
        jumps = joint_speed_stats(torch.as_tensor(sample), model.skeleton)[1].flatten()
    else:
        jumps = torch.cat([_jumps(c, model) for c in clips])
    return float(torch.quantile(jumps.double(), 0.99))


def _jumps(clip, model) -> torch.Tensor:
    return joint_speed_stats(torch.as_tensor(clip_to_representation(clip))[None], model.skeleton)[1][0]


def whole_clip_errors(model, encoder, clips: dict, method: str = "default", p99: float | None = None,
                      warmup: bool = True) -> list[dict]:
    """Reconstruct each clip of ``clips`` ({name: Clip}) with ``method`` (a spec, :func:`parse_method`)
    and measure it. One dict per clip: frames, err_cm (mean per-frame root-relative joint error),
    err_cm_worst_frame, world_cm, seam_jump_max (largest velocity jump touching a seam, cm/frame²),
    input_jump_at_seams (the input's there), seams_above_p99 / seams, seams_visible (above both p99
    and the input's own jump there), p99, s_per_10s (wall) and cpu_s_per_10s."""
    fn = parse_method(method)
    if p99 is None:
        p99 = data_jump_p99(model, clips=clips.values())
    if warmup and clips:  # builds the fused generator and warms the allocator out of the timings
        first = next(iter(clips.values()))
        fn(model, encoder, type(first)(first.quats[:WIN], first.root_pos[:WIN], first.contacts[:WIN]))
    sk = model.skeleton
    rows = []
    for name, clip in clips.items():
        t0, c0 = time.perf_counter(), time.process_time()
        out, seams = fn(model, encoder, clip)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        err = frame_errors_cm(out, clip, sk)
        pa, pb = (clip_fk(torch.as_tensor(c.quats), torch.as_tensor(c.root_pos), sk) for c in (out, clip))
        world = float((pa - pb).norm(dim=-1).mean()) * sk.unit_to_metre * 100.0
        jo, ji = _jumps(out, model), _jumps(clip, model)
        at = [max(b - 2, 0) for b in seams] + [b - 1 for b in seams]
        jump = torch.stack([jo[[b - 2, b - 1]].max() for b in seams]) if seams else torch.zeros(0)
        own = torch.stack([ji[[b - 2, b - 1]].max() for b in seams]) if seams else torch.zeros(0)
        per10 = 300.0 / clip.num_frames
        rows.append({"clip": name, "frames": clip.num_frames, "method": method,
                     "err_cm": round(float(err.mean()), 3), "err_cm_worst_frame": round(float(err.max()), 2),
                     "world_cm": round(world, 2),
                     "seam_jump_max": round(float(jump.max()), 2) if seams else 0.0,
                     "input_jump_at_seams": round(float(ji[at].max()), 2) if seams else 0.0,
                     "seams_above_p99": int((jump > p99).sum()), "seams": len(seams), "p99": round(p99, 2),
                     "seams_visible": int((jump > torch.clamp(own, min=p99)).sum()),
                     "clip_jump_max": round(float(jo.max()), 2), "input_jump_max": round(float(ji.max()), 2),
                     "s_per_10s": round(wall * per10, 3), "cpu_s_per_10s": round(cpu * per10, 3)})
    return rows


def summarize(rows: list[dict]) -> dict:
    """Means over clips (errors, times; frame-weighted times) and totals (seams above p99)."""
    frames = sum(r["frames"] for r in rows)
    return {"clips": len(rows), "frames": frames,
            "err_cm_mean": round(float(np.mean([r["err_cm"] for r in rows])), 3),
            "err_cm_max": round(float(max(r["err_cm"] for r in rows)), 3),
            "world_cm_mean": round(float(np.mean([r["world_cm"] for r in rows])), 2),
            "seams_above_p99": sum(r["seams_above_p99"] for r in rows), "seams": sum(r["seams"] for r in rows),
            "seams_visible": sum(r["seams_visible"] for r in rows),
            "s_per_10s": round(sum(r["s_per_10s"] * r["frames"] for r in rows) / frames, 3),
            "cpu_s_per_10s": round(sum(r["cpu_s_per_10s"] * r["frames"] for r in rows) / frames, 3),
            "loadavg_1min": round(os.getloadavg()[0], 2), "threads": torch.get_num_threads()}


def load_clips(paths, model) -> dict:
    """{file stem: Clip} of BVH files (on the model's skeleton or retargeted onto it)."""
    from modi.apps.clips import load_clip

    return {Path(p).stem: load_clip(p, model) for p in paths}
