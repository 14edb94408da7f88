"""Edit directions optimised along the whole edit path, in W+ (one vector per synthesis slot).

The SVM normal (:mod:`modi.latent.directions`) and the mean gradient (:mod:`.gradient_direction`) are
fitted at the sampled latents only; the slider, though, moves a motion far along the direction,
and the monotonic-edit check asks the score to rise at every one of its steps. Here the direction
is fitted to that use directly. For batches of fresh latents w (ψ = 1) and the check's steps
α_k ∈ linspace(−r, r, K), with edited codes w⁺_k = broadcast(w) + α_k n (n of shape (L, D)):

    loss = Σ_k softplus((s̃_k − s̃_{k+1}) / τ_f) τ_f            (no step may lower the smooth score)
           − λ_rise · (s̃_K − s̃_1)                            (the whole edit should raise it)
           + λ_keep · mean_k,t,j∉free ‖x_kj(t) − x_0j(t)‖²     (the rest of the body stays put, m²)

where s̃ is the attribute's smooth twin and x the FK joints (world positions, metres) of the
joints outside the attribute's own limb. Without the last term the arm lift also lifts the feet
off the ground. n is kept at Frobenius norm √L, so a step α moves each slot by α on average, the
same scale as a unit direction in W applied to every slot.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch

from modi.errors import ModiError
from modi.latent.attributes import JointRoles
from modi.latent.directions import Direction, score_normal
from modi.latent.gradient_direction import SURROGATES
from modi.motion.representation import representation_to_joints

PATH_SEED = 2_100_000_000   # apart from the fitting, check, calibration and gradient seeds
SUFFIX = ".path"
DEFAULT_RADIUS = 10.0      # the edit radius the direction is fitted for (and then edited at)
FREE_LIMBS = {"gradual_right_arm_lift": ("r_clavicle", "r_upper_arm", "r_forearm", "r_hand")}


def kept_joints(skeleton, attr: str) -> list[int]:
    """Indices of the joints the edit of ``attr`` should leave in place: all but the attribute's
    limb (its roles and their descendants)."""
    roles = JointRoles.from_names(skeleton.names)
    free = {roles[r] for r in FREE_LIMBS.get(attr, ()) if roles.get(r) is not None}
    parents = list(skeleton.parents)
    for j in range(len(parents)):   # parents precede children
        if parents[j] in free:
            free.add(j)
    return [j for j in range(len(parents)) if j not in free]


def path_loss(soft: torch.Tensor, joints: torch.Tensor, keep: list[int], rise_weight: float,
              keep_weight: float, tau_fall: float = 0.03) -> tuple[torch.Tensor, dict]:
    """soft (B, K) smooth scores along the edit, joints (B, K, T, J, 3) metres, the unedited motion
    at the middle step -> (scalar loss, {"fall", "rise", "keep_rms_m"} floats)."""
    fall = (torch.nn.functional.softplus((soft[:, :-1] - soft[:, 1:]) / tau_fall) * tau_fall).sum(1).mean()
    rise = (soft[:, -1] - soft[:, 0]).mean()
    x = joints[..., keep, :]
    mid = soft.shape[1] // 2
    shift = ((x - x[:, mid:mid + 1].detach()) ** 2).sum(-1).mean()
    loss = fall - rise_weight * rise + keep_weight * shift
    return loss, {"fall": float(fall.detach()), "rise": float(rise.detach()), "keep_rms_m": float(shift.detach().sqrt())}


def initial_normal(model, init: np.ndarray) -> torch.Tensor:
    """A W (D,) or W+ (L, D) start -> (L, D) float32 at Frobenius norm √L."""
    L, D = model.n_latent, model.latent_dim
    v = torch.as_tensor(np.asarray(init, dtype=np.float32))
    if v.shape == (D,):
        v = v[None].expand(L, D).clone()
    if v.shape != (L, D) or not float(v.norm()) > 0:
        raise ModiError(f"a start direction of shape {tuple(v.shape)} does not fit W ({D},) or W+ ({L}, {D})")
    return v * (np.sqrt(L) / v.norm())


def path_objective(model, attr: str, normal: torch.Tensor, w: torch.Tensor, radius: float, steps: int = 7,
                   rise_weight: float = 1.0, keep_weight: float = 5.0) -> tuple[torch.Tensor, dict]:
    """The path loss of W+ direction ``normal`` (L, D) (rescaled to norm √L) for W codes w (B, D):
    edits at α ∈ linspace(−radius, radius, steps) -> (scalar loss, stats) (:func:`path_loss`)."""
    soft_fn, roles = SURROGATES[attr], JointRoles.from_names(model.skeleton.names)
    B, L = len(w), model.n_latent
    n = normal * (float(np.sqrt(L)) / normal.norm())
    alphas = torch.linspace(-radius, radius, steps, dtype=w.dtype)
    wp = model.G.broadcast(w)[:, None] + alphas[None, :, None, None] * n          # (B, K, L, D)
    rep = model.normalizer.denormalize(model.G.synthesis(wp.reshape(B * steps, L, -1)))
    joints = representation_to_joints(rep, model.skeleton) * float(model.skeleton.unit_to_metre)
    soft = soft_fn(joints, roles).reshape(B, steps)
    return path_loss(soft, joints.reshape(B, steps, *joints.shape[1:]), kept_joints(model.skeleton, attr),
                     rise_weight, keep_weight)


def optimise_path_direction(model, attr: str, init: np.ndarray, radius: float = DEFAULT_RADIUS, steps: int = 7,
                            iters: int = 300, batch: int = 16, lr: float = 0.02, rise_weight: float = 1.0,
                            keep_weight: float = 5.0, seed: int = PATH_SEED, progress=None) -> tuple[np.ndarray, dict]:
    """Adam on n (L, D) for ``iters`` batches of ``batch`` fresh latents (seeds ``seed`` + i·batch + …),
    cosine learning rate. ``progress(i, stats)`` is called after each step. -> (n (L, D) float32 at
    norm √L, {"loss", "fall", "rise", "keep_rms_m"} of the last 20 steps, averaged)."""
    if attr not in SURROGATES:
        raise ModiError(f"no smooth twin of {attr!r} for a path direction (have: {', '.join(SURROGATES)})")
    if not radius > 0 or steps < 3 or steps % 2 == 0 or iters < 1 or batch < 1:
        raise ModiError(f"path direction: radius > 0, an odd number of steps ≥ 3 (the middle one is the "
                        f"unedited motion), iters ≥ 1 and batch ≥ 1 needed "
                        f"(got {radius}, {steps}, {iters}, {batch})")
    scale = float(np.sqrt(model.n_latent))
    v = initial_normal(model, init).requires_grad_(True)
    opt = torch.optim.Adam([v], lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, iters, eta_min=lr / 20)
    frozen = [p for p in model.G.parameters() if p.requires_grad]
    for p in frozen:
        p.requires_grad_(False)
    recent: list[dict] = []
    try:
        for i in range(iters):
            w = model.sample_w(seed + i * batch + np.arange(batch), 1.0).detach()
            loss, stats = path_objective(model, attr, v, w, radius, steps, rise_weight, keep_weight)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            stats["loss"] = float(loss.detach())
            recent = (recent + [stats])[-20:]
            if progress is not None:
                progress(i, stats)
    finally:
        for p in frozen:
            p.requires_grad_(True)
    final = (v.detach() * (scale / v.detach().norm())).numpy().astype(np.float32)
    return final, {k: float(np.mean([r[k] for r in recent])) for k in recent[0]}


def path_direction(model, attr: str, init: Direction, latents: np.ndarray, scores: np.ndarray,
                   ratio: float = 0.2, seed: int = 0, radius: float = DEFAULT_RADIUS, progress=None,
                   **options) -> Direction:
    """'<attr>.path': :func:`optimise_path_direction` from ``init``'s normal, measured on the fitting
    latents (N, D) and scores (N,) like the SVM (through its W part, the sum over slots, as the
    fitting latents are W codes). Its metadata holds the trained radius as ``path_radius``."""
    normal, stats = optimise_path_direction(model, attr, init.normal, radius=radius, progress=progress, **options)
    d = replace(score_normal(latents, scores, normal.sum(0), ratio=ratio, seed=seed, attr=attr), normal=normal)
    d.metadata.update(method="path", space="W+", path_seed=PATH_SEED, init=init.metadata.get("method", "svm"),
                      path_options={"radius": float(radius),
                                    **{k: (float(v) if isinstance(v, (int, float)) else v) for k, v in options.items()}},
                      path_stats=stats, path_radius=float(radius))
    return d
