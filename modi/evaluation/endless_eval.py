"""How endless motion holds up: seams, liveliness and travel of ``MotionStream`` continuations.

For ``n`` seeds continued by ``windows`` prediction windows: the joint-velocity jump at every seam
against the real data's 99th percentile (``prefix_continuity`` measures the same for one cut), the
joint speed of the last window against the first (does the motion die down or run away?), the root
speed, and how far the walkers (first-window root speed ≥ ``WALKER_M_S``) travel in ``long_s``
seconds; and the time of one prediction step for a batch of 16 (what the explorer waits for).
"""
from __future__ import annotations

import time

import numpy as np
import torch

from modi.apps.endless import KEPT, STEP, MotionStream, mean_speed, seam_jumps
from modi.apps.inversion import joint_speed_stats
from modi.evaluation.metrics import contact_speeds

WALKER_M_S = 0.5
FPS = 30.0


def data_jump_p99(model, dataset, n: int = 512) -> float:
    """99th percentile of the frame-to-frame joint velocity jump (cm/frame²) on test windows."""
    test = dataset.test if len(dataset.test) else dataset.train
    sample = test[np.linspace(0, len(test) - 1, min(n, len(test))).round().astype(int)]
    _, jump = joint_speed_stats(torch.as_tensor(sample), model.skeleton)
    return float(torch.quantile(jump.flatten(), 0.99))


def root_speed_m_s(model, raw: np.ndarray) -> np.ndarray:
    """(B,) mean horizontal root speed (m/s) of raw (B, E, 4, T)."""
    vel = raw[:, model.skeleton.num_joints][:, [0, 2]]
    return np.linalg.norm(vel, axis=1).mean(-1) * FPS * model.skeleton.unit_to_metre


def endless_bench(model, encoder, dataset, n: int = 100, windows: int = 10, long_s: float = 60.0,
                  batch: int = 50, seed: int = 0, progress=None) -> dict:
    p99 = data_jump_p99(model, dataset)
    seeds = list(range(seed, seed + n))
    jumps, first, last, root_first, root_last, walkers, travel = [], [], [], [], [], [], []
    frames = KEPT + STEP * windows
    long_frames = round(long_s * FPS)
    t_long = 0.0
    for i in range(0, n, batch):
        w = model.sample_w(seeds[i:i + batch])
        stream = MotionStream.from_w(model, encoder, w)
        stream.extend_to(frames)
        raw = stream.raw
        jumps.append(seam_jumps(model, raw, stream.seams))
        first.append(mean_speed(model, raw[..., :KEPT]))
        last.append(mean_speed(model, raw[..., -STEP:]))
        root_first.append(root_speed_m_s(model, raw[..., :KEPT]))
        root_last.append(root_speed_m_s(model, raw[..., -STEP:]))
        walk = root_first[-1] >= WALKER_M_S
        if long_s > 0 and walk.any():
            t0 = time.perf_counter()
            sub = MotionStream.from_w(model, encoder, w[torch.as_tensor(walk)])
            sub.extend_to(long_frames)
            t_long += time.perf_counter() - t0
            xz = sub.raw[:, model.skeleton.num_joints][:, [0, 2], :long_frames].sum(-1)
            travel.append(np.linalg.norm(xz, axis=-1) * model.skeleton.unit_to_metre)
            walkers.append(np.asarray(seeds[i:i + batch])[walk])
        if progress:
            progress(min(i + batch, n), n)
    jumps = np.concatenate(jumps)
    stream16 = MotionStream.from_w(model, encoder, model.sample_w(list(range(16))))
    stream16.extend()
    t0 = time.perf_counter()
    for _ in range(3):
        stream16.extend()
    step16 = (time.perf_counter() - t0) / 3
    cat = np.concatenate
    travel = cat(travel) if travel else np.zeros(0)
    return {
        "n_seeds": n, "windows": windows, "seams": int(jumps.size), "data_jump_cm_p99": round(p99, 3),
        "seams_above_p99": int((jumps > p99).sum()), "seam_jump_cm_max": round(float(jumps.max()), 3),
        "seam_jump_cm_mean": round(float(jumps.mean()), 3),
        "joint_speed_first_cm": round(float(cat(first).mean()), 3), "joint_speed_last_cm": round(float(cat(last).mean()), 3),
        "root_speed_first_m_s": round(float(cat(root_first).mean()), 3),
        "root_speed_last_m_s": round(float(cat(root_last).mean()), 3),
        "walkers": int(len(travel)), "walker_travel_m": round(float(travel.mean()), 2) if len(travel) else None,
        "walker_travel_min_m": round(float(travel.min()), 2) if len(travel) else None, "long_s": long_s,
        "long_stream_s_per_walker": round(t_long / max(len(travel), 1), 2),
        "step_b16_s": round(step16, 3), "step_frames": STEP, "playback_s_per_step": round(STEP / FPS, 3),
    }


def _leg_joints(skeleton) -> list[int]:
    par = skeleton.parents
    return sorted({j for f in skeleton.feet for j in range(len(par)) if j == f or par[f] == j or par[j] == f})


def _feet_measures(skeleton, joints_cm: np.ndarray, contacts: np.ndarray, seams: list[int], p99: float) -> dict:
    """Leg jumps and contact skate of joints (B, T, J, 3) cm with contacts (B, T, 2)."""
    v = np.diff(joints_cm, axis=1)
    jump = np.linalg.norm(np.diff(v, axis=1), axis=-1)  # (B, T-2, J): v(t) -> v(t+1)
    legs = jump[:, :, _leg_joints(skeleton)].max(-1)
    at_seams = np.stack([jump[:, s - 2:s].max(axis=(1, 2)) for s in seams], 1)
    feet, toes = list(skeleton.feet), list(skeleton.toes)
    skate = contact_speeds(joints_cm[:, :, feet] / 100, contacts[..., :2], FPS, horizontal=False,
                           toe_pos=joints_cm[:, :, toes] / 100)
    return {"seams": int(at_seams.size), "seams_above_p99": int((at_seams > p99).sum()),
            "leg_frames_above_p99": round(float((legs > p99).mean()), 5),
            "contact_skate_cm_s_mean": round(float(skate.mean()), 3) if skate.size else None,
            "contact_skate_cm_s_p90": round(float(np.percentile(skate, 90)), 3) if skate.size else None}


def feet_in_streams(model, encoder, p99: float, n: int = 100, windows: int = 10, batch: int = 50, seed: int = 0) -> dict:
    """Endless streams of ``n`` seeds, ``windows`` continuations each, with the feet as generated,
    planted frame by frame as the explorer shows them (``modi.apps.footplant``: the window's first
    KEPT frames, then one continuation at a time, the state handed over) and cleaned offline
    whole (``modi.apps.footik``, what ``modi generate`` does): hand-overs and leg frames whose
    joint-velocity jump is above ``p99`` (the data's 99th percentile, :func:`data_jump_p99`), and
    the planted point's speed over steps in contact."""
    from modi.apps.footik import clean_batch
    from modi.apps.footplant import plant_feet

    sk, seeds = model.skeleton, list(range(seed, seed + n))
    found = {"generated": [], "planted": [], "offline": []}
    seams = []
    for i in range(0, n, batch):
        stream = MotionStream.from_w(model, encoder, model.sample_w(seeds[i:i + batch]))
        stream.extend_to(KEPT + STEP * windows)
        whole = model.decode(stream.raw)
        joints, contacts = np.asarray(whole.joints, np.float64) * 100, np.asarray(whole.contacts, np.float64)
        parts, state = [], None
        for a in [0, *stream.seams]:
            b = a + (KEPT if a == 0 else STEP)
            part, state = plant_feet(joints[:, a:b], contacts[:, a:b], sk, state=state)
            parts.append(part)
        offline = clean_batch(model, whole)
        found["generated"].append((joints, contacts))
        found["planted"].append((np.concatenate(parts, axis=1), contacts))
        found["offline"].append((np.asarray(offline.joints, np.float64) * 100, contacts))
        seams = stream.seams
    out = {"n_seeds": n, "windows": windows, "data_jump_cm_p99": round(p99, 3)}
    for name, chunks in found.items():
        j = np.concatenate([c[0] for c in chunks])
        c = np.concatenate([c[1] for c in chunks])
        out[name] = _feet_measures(sk, j, c, seams, p99)
    return out
