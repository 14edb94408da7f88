"""MoDi generator (paper §3.2): mapping network, learned constant, 5 skeleton-aware levels.

W+ slots (n_latent = 2 + 3 * (levels - 1) with two in-place convs; every slot drives a layer):
level 0 uses slot 0 (conv) and 1 (ToMotion); level l >= 1 starts at slot s = its previous
ToMotion's slot: the up-sampling conv uses s, the in-place convs s+1 .. s+n_inplace, and its
ToMotion s+n_inplace+1.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from modi.nn.layers import EqualLinear, FusedLeakyReLU, PixelNorm, gaussian_time_matrix, upsample_time
from modi.nn.skeleton_conv import EntityLinear, SkeletonConv, SkeletonUpConv
from modi.nn.topology import LevelTopology


@dataclass
class ModelConfig:
    latent_dim: int = 512
    n_mlp: int = 8
    lr_mlp: float = 0.01
    channels: tuple = (256, 128, 64, 64, 32)
    width: float = 1.0            # channel multiplier
    n_inplace: int = 2            # in-place convs per level (paper ablation: 1)
    arch: str = "skeleton"        # or "non-skeleton"
    scaler: str = "conv"          # or "pool" (skeleton unpooling + in-place conv)
    frames: int = 64
    features: int = 4
    output_blur: float = 0.0      # not in the paper: sigma (frames) of a fixed Gaussian low-pass on the
    #                               output in time (0: none); it removes the frame-to-frame jitter that
    #                               the discriminator was slow to suppress, and adds no parameters

    def level_channels(self) -> list[int]:
        return [max(8, int(round(c * self.width))) for c in self.channels]

    def to_dict(self) -> dict:
        d = asdict(self)
        d["channels"] = list(self.channels)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "ModelConfig":
        known = {k: v for k, v in d.items() if k in cls.__dataclass_fields__}
        if "channels" in known:
            known["channels"] = tuple(known["channels"])
        return cls(**known)


class MappingNetwork(nn.Module):
    """z (B, D) -> w (B, D): PixelNorm then n_mlp equalised linear layers (lr multiplier)."""

    def __init__(self, dim: int, n_mlp: int, lr_mul: float):
        super().__init__()
        self.net = nn.Sequential(PixelNorm(), *[EqualLinear(dim, dim, lr_mul=lr_mul, activation=True)
                                               for _ in range(n_mlp)])

    def forward(self, z):
        return self.net(z)


class StyledConv(nn.Module):
    """Modulated conv (in-place, or the up-sampling scaler) + bias + leaky ReLU."""

    def __init__(self, in_ch, out_ch, latent_dim, conv: nn.Module):
        super().__init__()
        self.affine = EqualLinear(latent_dim, in_ch, bias_init=1.0)
        self.conv = conv
        self.act = FusedLeakyReLU(out_ch)

    def forward(self, x, w):
        return self.act(self.conv(x, self.affine(w)))


class PoolUp(nn.Module):
    """Scaler ablation ("pool"): unpool entities + x2 time upsample, then an in-place conv."""

    def __init__(self, in_ch, out_ch, parent_of, inplace_sources, shared):
        super().__init__()
        self.register_buffer("index", torch.tensor(parent_of, dtype=torch.long), persistent=False)
        self.conv = SkeletonConv(in_ch, out_ch, inplace_sources, 3, shared=shared)

    def forward(self, x, style=None, demodulate=True):
        x = upsample_time(x.index_select(1, self.index))
        return self.conv(x, style, demodulate)


class ToMotion(nn.Module):
    """Per-entity 1x1 modulated conv (no demodulation) to the K motion features, plus the
    up-sampled, un-pooled skip from the coarser level."""

    def __init__(self, in_ch, features, latent_dim, n_entities, parent_of, shared):
        super().__init__()
        self.affine = EqualLinear(latent_dim, in_ch, bias_init=1.0)
        self.conv = EntityLinear(in_ch, features, n_entities, shared=shared)
        self.bias = nn.Parameter(torch.zeros(n_entities, features, 1))
        if parent_of is not None:
            self.register_buffer("skip_index", torch.tensor(parent_of, dtype=torch.long), persistent=False)
        else:
            self.skip_index = None

    def forward(self, x, w, skip=None):
        out = self.conv(x, self.affine(w)) + self.bias
        if skip is not None:
            out = out + upsample_time(skip.index_select(1, self.skip_index))
        return out


def input_latents(mapping, z_or_w: torch.Tensor, input_space: str, mix_with: torch.Tensor | None = None):
    """(w, mix_with) in W / W+ for an input in ``input_space`` ('z': both through ``mapping``;
    'w' or 'w+': as given)."""
    if input_space == "z":
        return mapping(z_or_w), (None if mix_with is None else mapping(mix_with))
    if input_space in ("w", "w+"):
        return z_or_w, mix_with
    raise ValueError(f"input_space must be 'z', 'w' or 'w+', got {input_space!r}")


def broadcast_wplus(w: torch.Tensor, n_latent: int, latent_dim: int) -> torch.Tensor:
    """(B, D) W, (B, 1, D) or (B, n_latent, D) W+ -> (B, n_latent, D) (a view where possible)."""
    if w.dim() == 2:
        return w.unsqueeze(1).expand(-1, n_latent, -1)
    if w.dim() == 3 and w.shape[1] == 1:
        return w.expand(-1, n_latent, -1)
    if w.dim() != 3 or w.shape[1] != n_latent:
        raise ValueError(f"expected W (B, {latent_dim}) or W+ (B, {n_latent}, D), got {tuple(w.shape)}")
    return w


class Generator(nn.Module):
    """W+ (B, n_latent, D) -> motion (B, E, K, T) in normalised space (finest level)."""

    def __init__(self, cfg: ModelConfig, topology: list[LevelTopology], live_features=None):
        """live_features: optional (E, K) bool of the representation's used features; the others
        are output as exact zeros (normalised), so the discriminator cannot tell real from fake by
        channels that are constant in the data."""
        super().__init__()
        self.cfg = cfg
        chans = cfg.level_channels()
        shared = cfg.arch == "non-skeleton"
        d = cfg.latent_dim
        n_levels = len(topology)
        if len(chans) != n_levels:
            raise ValueError(f"{len(chans)} channel entries for {n_levels} levels")
        t0 = cfg.frames // 2 ** (n_levels - 1)
        self.style = MappingNetwork(d, cfg.n_mlp, cfg.lr_mlp)
        self.const = nn.Parameter(torch.randn(1, topology[0].n_entities, chans[0], t0))
        self.conv0 = StyledConv(chans[0], chans[0], d, SkeletonConv(chans[0], chans[0], topology[0].inplace,
                                                                    shared=shared))
        self.to_motion = nn.ModuleList([ToMotion(chans[0], cfg.features, d, topology[0].n_entities, None, shared)])
        self.ups = nn.ModuleList()
        self.convs = nn.ModuleList()
        for lv in range(1, n_levels):
            top, cin, cout = topology[lv], chans[lv - 1], chans[lv]
            if cfg.scaler == "pool":
                up = PoolUp(cin, cout, top.parent_of, top.inplace, shared)
            else:
                up = SkeletonUpConv(cin, cout, top.parent_of, shared=shared)
            self.ups.append(StyledConv(cin, cout, d, up))
            self.convs.append(nn.ModuleList([
                StyledConv(cout, cout, d, SkeletonConv(cout, cout, top.inplace, shared=shared))
                for _ in range(cfg.n_inplace)]))
            self.to_motion.append(ToMotion(cout, cfg.features, d, top.n_entities, top.parent_of, shared))
        self.n_latent = 2 + (n_levels - 1) * (1 + cfg.n_inplace)
        if live_features is None:
            self.output_mask = None
        else:
            mask = torch.as_tensor(live_features, dtype=torch.float32)
            if tuple(mask.shape) != (topology[-1].n_entities, cfg.features):
                raise ValueError(f"live_features {tuple(mask.shape)} does not match the output "
                                 f"({topology[-1].n_entities}, {cfg.features})")
            self.register_buffer("output_mask", mask[:, :, None], persistent=False)

    # --- latents -----------------------------------------------------------------------------
    def mapping(self, z: torch.Tensor) -> torch.Tensor:
        """z (B, D) -> w (B, D)."""
        return self.style(z)

    @torch.no_grad()
    def mean_latent(self, n: int = 4096, seed: int = 0) -> torch.Tensor:
        """w̄ (D,): mean of mapping(z) over n samples."""
        g = torch.Generator().manual_seed(seed)
        dev = self.const.device
        z = torch.randn(n, self.cfg.latent_dim, generator=g).to(dev)
        return self.mapping(z).mean(0)

    def broadcast(self, w: torch.Tensor) -> torch.Tensor:
        """(B, D) W or (B, n_latent, D) W+ -> (B, n_latent, D)."""
        return broadcast_wplus(w, self.n_latent, self.cfg.latent_dim)

    def mix(self, w1: torch.Tensor, w2: torch.Tensor, crossover: int) -> torch.Tensor:
        """W+ with slots [0, crossover) from w1 and the rest from w2 (each (B, D) or W+)."""
        a, b = self.broadcast(w1), self.broadcast(w2)
        idx = torch.arange(self.n_latent, device=a.device).view(1, -1, 1)
        return torch.where(idx < crossover, a, b)

    # --- synthesis ---------------------------------------------------------------------------
    def synthesis(self, wplus: torch.Tensor, return_levels: bool = False):
        """W+ (B, n_latent, D) -> motion (B, E, K, T); optionally every level's output too."""
        wplus = self.broadcast(wplus)
        b = wplus.shape[0]
        x = self.const.expand(b, -1, -1, -1)
        x = self.conv0(x, wplus[:, 0])
        motion = self.to_motion[0](x, wplus[:, 1])
        outs = [motion]
        slot = 1
        for up, convs, tom in zip(self.ups, self.convs, self.to_motion[1:]):
            x = up(x, wplus[:, slot])
            for i, conv in enumerate(convs):
                x = conv(x, wplus[:, slot + 1 + i])
            slot += 1 + len(convs)
            motion = tom(x, wplus[:, slot], skip=motion)
            outs.append(motion)
        if self.cfg.output_blur > 0:
            motion = motion @ gaussian_time_matrix(motion.shape[-1], self.cfg.output_blur, motion.dtype, motion.device)
        if self.output_mask is not None:
            motion = motion * self.output_mask
        return (motion, outs) if return_levels else motion

    def forward(self, z_or_w: torch.Tensor, input_space: str = "z", truncation: float = 1.0,
                mean_w: torch.Tensor | None = None, mix_with: torch.Tensor | None = None,
                crossover: int | None = None, return_latents: bool = False):
        """Generate from Z (B, D), W (B, D) or W+ (B, n_latent, D) with truncation and mixing."""
        w, mix_with = input_latents(self.mapping, z_or_w, input_space, mix_with)
        wplus = self.broadcast(w)
        if mix_with is not None:
            wplus = self.mix(wplus, mix_with, crossover if crossover is not None else self.n_latent // 2)
        if truncation != 1.0:
            if mean_w is None:
                raise ValueError("truncation needs mean_w (w̄)")
            wplus = mean_w + truncation * (wplus - mean_w)
        motion = self.synthesis(wplus)
        return (motion, wplus) if return_latents else motion
