"""Equalised-learning-rate building blocks shared by the generator, discriminator and encoder."""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

SQRT2 = math.sqrt(2.0)


def fused_leaky_relu(x: torch.Tensor, bias: torch.Tensor | None, channel_dim: int, slope: float = 0.2):
    """leaky_relu(x + bias, 0.2) * sqrt(2); bias (C,) broadcast along ``channel_dim``."""
    if bias is not None:
        shape = [1] * x.dim()
        shape[channel_dim] = -1
        x = x + bias.view(shape)
    return F.leaky_relu(x, slope) * SQRT2


class FusedLeakyReLU(nn.Module):
    """Per-channel bias then scaled leaky ReLU; activations are (B, E, C, T) so channel_dim = 2."""

    def __init__(self, channels: int, channel_dim: int = 2):
        super().__init__()
        self.bias = nn.Parameter(torch.zeros(channels))
        self.channel_dim = channel_dim

    def forward(self, x):
        return fused_leaky_relu(x, self.bias, self.channel_dim)


class PixelNorm(nn.Module):
    def forward(self, x):
        return x * torch.rsqrt(x.pow(2).mean(dim=-1, keepdim=True) + 1e-8)


class EqualLinear(nn.Module):
    """Linear layer with equalised learning rate (weights N(0,1)/lr_mul, runtime scale)."""

    def __init__(self, in_dim: int, out_dim: int, bias: bool = True, bias_init: float = 0.0,
                 lr_mul: float = 1.0, activation: bool = False):
        super().__init__()
        self.weight = nn.Parameter(torch.randn(out_dim, in_dim).div_(lr_mul))
        self.bias = nn.Parameter(torch.full((out_dim,), float(bias_init))) if bias else None
        self.scale = lr_mul / math.sqrt(in_dim)
        self.lr_mul = lr_mul
        self.activation = activation

    def forward(self, x):
        # the runtime scale multiplies the (small) output, never the (large) weight matrix
        y = F.linear(x, self.weight) * self.scale
        bias = self.bias * self.lr_mul if self.bias is not None else None
        if self.activation:
            return fused_leaky_relu(y, bias, channel_dim=-1)
        return y + bias if bias is not None else y


_FIR_CACHE: dict = {}


def _fir_matrix(n_in: int, pad: tuple[int, int], gain: float, up: bool, dtype, device) -> torch.Tensor:
    """(n_in, n_out) matrix applying [1,3,3,1]/8 * gain with zero padding (after x2 zero insertion
    when ``up``), so a whole FIR pass is one matmul (fast forward and backward on CPU)."""
    key = (n_in, pad, gain, up, dtype, device)
    m = _FIR_CACHE.get(key)
    if m is None:
        taps = torch.tensor([1.0, 3.0, 3.0, 1.0], dtype=torch.float64) * gain / 8.0
        n_src = 2 * n_in if up else n_in
        n_out = n_src + pad[0] + pad[1] - 3
        src = torch.zeros(n_src, n_out, dtype=torch.float64)
        for o in range(n_out):
            for k in range(4):
                i = o + k - pad[0]
                if 0 <= i < n_src:
                    src[i, o] += taps[k]
        m = src[0::2] if up else src  # zero insertion: only even source positions carry input
        m = m.to(dtype=dtype, device=device).contiguous()
        _FIR_CACHE[key] = m
    return m


def gaussian_time_matrix(n: int, sigma: float, dtype=torch.float32, device=None) -> torch.Tensor:
    """(n, n) matrix M so that x @ M low-passes the last (time) axis of x with a Gaussian of
    ``sigma`` frames, truncated at 3 sigma; near the ends the taps that fall outside are dropped and
    the rest renormalised, so a constant signal stays exactly constant."""
    key = ("gauss", n, float(sigma), dtype, device)
    m = _FIR_CACHE.get(key)
    if m is None:
        t = torch.arange(n, dtype=torch.float64)
        k = torch.exp(-0.5 * ((t[:, None] - t[None, :]) / sigma) ** 2)
        k = k * ((t[:, None] - t[None, :]).abs() <= 3 * sigma)
        m = (k / k.sum(0, keepdim=True)).to(dtype=dtype, device=device).contiguous()  # column o: weights of output o
        _FIR_CACHE[key] = m
    return m


def blur_time(x: torch.Tensor, pad: tuple[int, int], gain: float = 1.0) -> torch.Tensor:
    """[1,3,3,1]/8 * gain FIR along the last (time) axis with zero padding ``pad``."""
    return x @ _fir_matrix(x.shape[-1], pad, gain, False, x.dtype, x.device)


def upsample_time(x: torch.Tensor) -> torch.Tensor:
    """x2 in time: zero insertion + [1,3,3,1]*2 FIR (StyleGAN2's upfirdn with up=2, pad (2,1))."""
    return x @ _fir_matrix(x.shape[-1], (2, 1), 2.0, True, x.dtype, x.device)
