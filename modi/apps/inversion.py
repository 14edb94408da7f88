"""Optimisation-based inversion (the baseline) and pose-error metrics.

Units: MPJPE in cm (root-aligned: each frame's root joint subtracted; global: trajectories
start at the same x/z origin), rotation error in degrees (geodesic angle of every joint's
quaternion, the root's global one included), times in ms per 64-frame clip.
"""
from __future__ import annotations

import math

import torch

from modi.motion.representation import representation_to_joints, split_representation
from modi.nn.encoder import local_positions_cm, prepare_input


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


def frame_errors_cm(raw_pred: torch.Tensor, raw_gt: torch.Tensor, skeleton) -> torch.Tensor:
    """raw (B, E, 4, T) pairs -> (B, T) mean joint error per frame in cm, the root aligned per frame
    (``pose_errors``' mpjpe_cm before its mean over frames)."""
    p, g = torch.as_tensor(raw_pred).double().cpu(), torch.as_tensor(raw_gt).double().cpu()
    jp, jg = _global_positions_cm(p, skeleton), _global_positions_cm(g, skeleton)
    return ((jp - jp[..., :1, :]) - (jg - jg[..., :1, :])).norm(dim=-1).mean(dim=-1)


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
            pred = model.latent_synthesis(w)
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


def joint_speed_stats(raw: torch.Tensor, skeleton) -> tuple[torch.Tensor, torch.Tensor]:
    """raw (B, E, 4, T) -> per-frame max-over-joints speed (B, T-1) cm/frame and velocity jump
    |v(t+1) - v(t)| (B, T-2) cm/frame², global positions."""
    j = _global_positions_cm(torch.as_tensor(raw).double(), skeleton)
    v = j[:, 1:] - j[:, :-1]
    return v.norm(dim=-1).amax(-1), (v[:, 1:] - v[:, :-1]).norm(dim=-1).amax(-1)
