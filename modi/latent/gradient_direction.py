"""Edit directions from the generator's gradients: an alternative to the SVM normal for attributes
with a smooth (differentiable) twin of their score.

The SVM of :mod:`modi.latent.directions` only sees which latents score high or low. When the score is a
count (the gradual arm lift counts rising windows) and the attribute is barely linear in W, its
normal moves the score little. Here the direction is the mean, over random latents, of the unit
gradient ∂s̃/∂w of the smooth twin s̃ through the generator: the way each motion's score rises
fastest, averaged. It is stored beside the SVM normal as '<attr>.grad' and checked the same way.
"""
from __future__ import annotations

import numpy as np
import torch

from modi.errors import ModiError
from modi.latent.attributes import JointRoles
from modi.latent.directions import Direction, score_normal
from modi.motion.representation import representation_to_joints

GRADIENT_SEED = 2_000_000_000   # apart from the fitting, check and calibration seeds
SUFFIX = ".grad"


def soft_gradual_right_arm_lift(joints: torch.Tensor, roles: JointRoles, tau: float = 0.02, window: int = 8,
                                step: int = 4, min_rise: float = 1e-3) -> torch.Tensor:
    """Smooth twin of :func:`modi.latent.attributes.gradual_right_arm_lift`: joints (B, T, J, 3) -> (B,).

    θ(t) = atan2(‖u_xz‖, −u_y) for u = elbow − shoulder (the same angle, 0 arm down, π up,
    differentiable everywhere); m_w = window means (``window`` frames, hop ``step``);
    s̃ = mean_w σ((m_w − m_{w−1} − min_rise) / τ): the rise count, each step softened over τ radians
    (τ -> 0 gives the count exactly).
    """
    u = joints[:, :, roles["r_forearm"]] - joints[:, :, roles["r_upper_arm"]]
    theta = torch.atan2(u[..., [0, 2]].norm(dim=-1), -u[..., 1])
    means = theta.unfold(1, window, step).mean(-1)
    return torch.sigmoid((torch.diff(means, dim=1) - min_rise) / tau).mean(1)


SURROGATES = {"gradual_right_arm_lift": soft_gradual_right_arm_lift}


def mean_unit_gradient(model, attr: str, n: int = 256, seed: int = GRADIENT_SEED, batch: int = 32) -> np.ndarray:
    """(D,) unit vector: the normalised mean over ``n`` latents (ψ = 1) of ∂s̃/∂w / ‖∂s̃/∂w‖, where w
    moves every W+ slot together (an edit in W)."""
    if attr not in SURROGATES:
        raise ModiError(f"no smooth twin of {attr!r} for a gradient direction (have: {', '.join(SURROGATES)})")
    soft, roles = SURROGATES[attr], JointRoles.from_names(model.skeleton.names)
    w_all = model.sample_w(seed + np.arange(n), 1.0)
    total = torch.zeros(w_all.shape[1], dtype=torch.float64)
    for i in range(0, n, batch):
        w = w_all[i:i + batch].detach().clone().requires_grad_(True)
        rep = model.normalizer.denormalize(model.G.synthesis(model.G.broadcast(w)))
        joints = representation_to_joints(rep, model.skeleton)
        grad, = torch.autograd.grad(soft(joints, roles).sum(), w)
        total += (grad / grad.norm(dim=1, keepdim=True).clamp_min(1e-12)).sum(0).double()
    norm = float(total.norm())
    if not norm > 0:
        raise ModiError(f"the gradients of {attr!r} vanish: no direction")
    return (total / norm).numpy()


def gradient_direction(model, attr: str, latents: np.ndarray, scores: np.ndarray, n: int = 256,
                       ratio: float = 0.2, seed: int = 0) -> Direction:
    """The mean-gradient normal of ``attr``, with an offset and accuracies measured like the SVM's on
    the fitting latents (N, D) and their scores (N,) (:func:`modi.latent.directions.score_normal`)."""
    normal = mean_unit_gradient(model, attr, n=n)
    d = score_normal(latents, scores, normal, ratio=ratio, seed=seed, attr=attr)
    d.metadata.update(method="gradient", n_gradient=int(n), gradient_seed=GRADIENT_SEED)
    return d
