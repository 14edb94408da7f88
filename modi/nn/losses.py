"""GAN losses, lazy regularisers and the paper's foot-contact losses (eq. 2 and 3)."""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from modi.motion.normalization import Normalizer
from modi.motion.representation import representation_to_joints
from modi.motion.skeleton import Skeleton

CONTACT_SHARPNESS = 12.0


def d_logistic(real_logits: torch.Tensor, fake_logits: torch.Tensor) -> torch.Tensor:
    return F.softplus(-real_logits).mean() + F.softplus(fake_logits).mean()


def g_nonsaturating(fake_logits: torch.Tensor) -> torch.Tensor:
    return F.softplus(-fake_logits).mean()


def r1_penalty(real_logits: torch.Tensor, real: torch.Tensor) -> torch.Tensor:
    """Mean over the batch of |dD/dx|^2 (real requires grad)."""
    (grad,) = torch.autograd.grad(real_logits.sum(), real, create_graph=True)
    return grad.pow(2).flatten(1).sum(1).mean()


def path_length_penalty(motion: torch.Tensor, wplus: torch.Tensor, mean_path: torch.Tensor, decay: float = 0.01):
    """StyleGAN2 path-length regulariser on W+; returns (penalty, path lengths, new running mean)."""
    e, t = motion.shape[1], motion.shape[3]
    noise = torch.randn_like(motion) / math.sqrt(e * t)
    (grad,) = torch.autograd.grad((motion * noise).sum(), wplus, create_graph=True)
    lengths = torch.sqrt(grad.pow(2).sum(2).mean(1))
    new_mean = mean_path + decay * (lengths.detach().mean() - mean_path)
    return (lengths - new_mean).pow(2).mean(), lengths, new_mean


def soft_contacts(c: torch.Tensor) -> torch.Tensor:
    """Raw contact values (any shape) -> soft contact probability sigma(12 (c - 0.5))."""
    return torch.sigmoid(CONTACT_SHARPNESS * (c - 0.5))


def contact_probability(motion_raw: torch.Tensor, n_joints: int) -> torch.Tensor:
    """(B, E, K, T) raw -> (B, T, 2) soft contact sigma(12 (c - 0.5))."""
    return soft_contacts(motion_raw[:, n_joints + 1:n_joints + 3, 0, :].transpose(1, 2))


def planted_speed(joints: torch.Tensor, skeleton: Skeleton) -> torch.Tensor:
    """(B, T-1, 2) per-frame displacement of each foot's planted point, the slower of its ankle and
    its toe, from joints (B, T, J, 3): a stance rolls from heel to toe, and either may be down."""
    def step(idx):
        p = joints[:, :, list(idx)]
        return (p[:, 1:] - p[:, :-1]).norm(dim=-1)
    return torch.minimum(step(skeleton.feet), step(skeleton.toes))


def foot_losses(motion_norm: torch.Tensor, normalizer: Normalizer, skeleton: Skeleton):
    """(foot-skate loss eq. 2, encourage-contact loss eq. 3) for generated normalised motion.

    Eq. 2: mean over batch, feet and frames t >= 1 of p_contact(t) * |foot(t) - foot(t-1)|
    (FK in BVH units), where a foot moves as the slower of its ankle and its toe (``planted_speed``).
    Eq. 3: BCE(p_contact, 1).
    """
    raw = normalizer.denormalize(motion_norm)
    joints = representation_to_joints(raw, skeleton)  # (B, T, J, 3)
    vel = planted_speed(joints, skeleton)  # (B, T-1, 2)
    p = contact_probability(raw, skeleton.num_joints)
    skate = (p[:, 1:] * vel).mean()
    encourage = F.binary_cross_entropy(p.clamp(1e-6, 1 - 1e-6), torch.ones_like(p))
    return skate, encourage


def foot_skate_per_sample(motion_raw: torch.Tensor, skeleton: Skeleton, fps: float = 30.0) -> torch.Tensor:
    """Mean foot speed (BVH units / s) over frames whose contact probability > 0.5, per sample (B,)."""
    joints = representation_to_joints(motion_raw, skeleton)
    speed = planted_speed(joints, skeleton) * fps
    on = (contact_probability(motion_raw, skeleton.num_joints)[:, 1:] > 0.5).float()
    return (speed * on).sum((1, 2)) / on.sum((1, 2)).clamp_min(1.0)
