"""MoDi discriminator (reference §4): the generator reversed, with residual down blocks,
minibatch standard deviation, a final conv and two linear layers. The same backbone serves the
encoder (``features_at`` returns an intermediate level)."""
from __future__ import annotations

import math

import torch
from torch import nn

from modi.nn.generator import ModelConfig
from modi.nn.layers import EqualLinear, FusedLeakyReLU
from modi.nn.skeleton_conv import EntityLinear, SkeletonConv
from modi.nn.topology import LevelTopology


class ConvLayer(nn.Module):
    """SkeletonConv + optional bias/leaky ReLU (no modulation)."""

    def __init__(self, in_ch, out_ch, sources, kernel=3, stride=1, activate=True, shared=False):
        super().__init__()
        self.conv = SkeletonConv(in_ch, out_ch, sources, kernel, stride, shared=shared)
        self.act = FusedLeakyReLU(out_ch) if activate else None

    def forward(self, x):
        x = self.conv(x)
        return self.act(x) if self.act is not None else x


class PoolDown(nn.Module):
    """Scaler ablation ("pool"): in-place conv, then mean-pool entities and average frame pairs."""

    def __init__(self, in_ch, out_ch, fine_inplace, groups, shared):
        super().__init__()
        self.conv = ConvLayer(in_ch, out_ch, fine_inplace, 3, shared=shared)
        n_fine = max(f for g in groups for f in g) + 1
        pool = torch.zeros(len(groups), n_fine)
        for c, g in enumerate(groups):
            pool[c, g] = 1.0 / len(g)
        self.register_buffer("pool", pool, persistent=False)

    def forward(self, x):
        x = torch.einsum("cf,bfit->bcit", self.pool, self.conv(x))
        return 0.5 * (x[..., 0::2] + x[..., 1::2])


class ResBlock(nn.Module):
    """n_inplace in-place convs then a stride-2 skeleton down conv; a k=1 down skip; / sqrt(2)."""

    def __init__(self, in_ch, out_ch, fine: LevelTopology, coarse_groups, n_inplace, scaler, shared):
        super().__init__()
        self.convs = nn.Sequential(*[ConvLayer(in_ch, in_ch, fine.inplace, shared=shared) for _ in range(n_inplace)])
        if scaler == "pool":
            self.down = PoolDown(in_ch, out_ch, fine.inplace, coarse_groups, shared)
            self.skip = PoolDown(in_ch, out_ch, [[e] for e in range(fine.n_entities)], coarse_groups, shared)
            self.skip.conv.act = None
        else:
            self.down = ConvLayer(in_ch, out_ch, coarse_groups, 3, stride=2, shared=shared)
            self.skip = ConvLayer(in_ch, out_ch, coarse_groups, 1, stride=2, activate=False, shared=shared)

    def forward(self, x):
        return (self.down(self.convs(x)) + self.skip(x)) / math.sqrt(2.0)


class DiscriminatorBackbone(nn.Module):
    """motion (B, E, K, T) -> list of per-level features, finest first."""

    def __init__(self, cfg: ModelConfig, topology: list[LevelTopology]):
        super().__init__()
        chans = cfg.level_channels()
        shared = cfg.arch == "non-skeleton"
        n = len(topology)
        self.from_motion = EntityLinear(cfg.features, chans[-1], topology[-1].n_entities, shared=shared)
        self.from_act = FusedLeakyReLU(chans[-1])
        # the block from level lv down to lv-1 outputs the generator's width of level lv-1, as in
        # the reference (32 -> 64 -> 64 -> 128 -> 256 with the default channels)
        self.blocks = nn.ModuleList()
        cin = chans[-1]
        for lv in range(n - 1, 0, -1):
            cout = chans[lv - 1]
            self.blocks.append(ResBlock(cin, cout, topology[lv], topology[lv - 1].down, cfg.n_inplace,
                                        cfg.scaler, shared))
            cin = cout
        self.out_channels = cin

    def forward(self, x):
        """x (B, E, K, T) -> features of every level, finest first."""
        feats = [self.from_act(self.from_motion(x))]
        for block in self.blocks:
            feats.append(block(feats[-1]))
        return feats


class Discriminator(nn.Module):
    """motion (B, E, K, T) -> logits (B,)."""

    def __init__(self, cfg: ModelConfig, topology: list[LevelTopology], stddev_group: int = 4):
        super().__init__()
        self.backbone = DiscriminatorBackbone(cfg, topology)
        c = self.backbone.out_channels
        e0 = topology[0].n_entities
        t0 = cfg.frames // 2 ** (len(topology) - 1)
        shared = cfg.arch == "non-skeleton"
        self.stddev_group = stddev_group
        self.final_conv = ConvLayer(c + 1, c, topology[0].inplace, shared=shared)
        self.final_linear = nn.Sequential(EqualLinear(c * e0 * t0, c, activation=True), EqualLinear(c, 1))

    def minibatch_stddev(self, x):
        b, e, c, t = x.shape
        g = min(b, self.stddev_group)
        while b % g:
            g -= 1
        y = x.view(g, -1, e, c, t)
        centred = y - y.mean(0)
        std = torch.sqrt(centred.pow(2).mean(0) + 1e-8).mean(dim=(1, 2, 3))  # (B/g,)
        std = std.view(-1, 1, 1, 1).repeat(g, e, 1, t)
        return torch.cat([x, std], dim=2)

    def forward(self, x):
        h = self.backbone(x)[-1]
        h = self.final_conv(self.minibatch_stddev(h))
        return self.final_linear(h.flatten(1)).squeeze(1)
