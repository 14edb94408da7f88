"""Skeleton-aware convolutions whose cost grows with neighbour pairs, not E².

Activations are ``(B, E, C, T)``. Every output entity ``e`` owns a kernel over its own list of
input entities (``sources[e]``, padded to the longest list and masked) and ``k`` frames. The
gathered inputs of all entities run as one grouped 1-D convolution (groups = output entities).

Modulation (StyleGAN2) scales the *activations* by the per-sample style instead of building
per-sample kernels; weight demodulation is computed from the squared kernels and the squared
style with one small matmul. Mathematically this equals convolving with per-sample modulated,
demodulated dense masked kernels (see ``tests/test_skeleton_conv.py``).
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from modi.nn.layers import blur_time

BMM_MAX_COLUMNS = 128  # batch x output frames up to which im2col + bmm beats mkldnn's grouped conv (2-core CPU)


def _pairs(sources: list[list[int]]) -> tuple[list[int], list[int], list[int], list[int]]:
    """Flatten per-output source lists into pairs: (out entity, in entity, slot, live count of out)."""
    outs, ins, slots, counts = [], [], [], []
    for e, src in enumerate(sources):
        live = [s for s in src if s >= 0]
        for slot, s in enumerate(src):
            if s >= 0:
                outs.append(e)
                ins.append(s)
                slots.append(slot)
                counts.append(len(live))
    return outs, ins, slots, counts


class _WeightCache:
    """Caches derived weights while gradients are off (inference): keyed by parameter version."""

    def __init__(self):
        self.key = None
        self.value = None

    def get(self, param: torch.Tensor, fn):
        if torch.is_grad_enabled():
            return fn()
        key = (param._version, param.data_ptr(), param.device, param.dtype)
        if key != self.key:
            self.key, self.value = key, fn()
        return self.value


class SkeletonConv(nn.Module):
    """Masked per-entity convolution: (B, E_in, C_in, T) -> (B, E_out, C_out, T / stride).

    sources: for every output entity, the input entities it reads (in-place: distance-1
    neighbours; down-sampling: the pooled group); -1 marks an empty slot. Only the live
    (output, input) pairs hold weights: all pairs run as one grouped 1-D convolution and are
    summed into their output entity, so the cost grows with the number of pairs. ``stride`` 2
    blurs first ([1,3,3,1]) and convolves without temporal padding (StyleGAN2's down path).
    ``shared`` ties the kernel of each slot across entities (a plain, skeleton-unaware conv over
    an entity grid). Equalised learning rate uses the live fan-in of each output entity:
    C_in * |sources[e]| * k.
    """

    def __init__(self, in_ch: int, out_ch: int, sources: list[list[int]], kernel: int = 3, stride: int = 1,
                 shared: bool = False):
        super().__init__()
        outs, ins, slots, counts = _pairs(sources)
        self.e_out, self.n_pairs = len(sources), len(outs)
        self.in_ch, self.out_ch, self.kernel, self.stride = in_ch, out_ch, kernel, stride
        self.register_buffer("pair_out", torch.tensor(outs, dtype=torch.long), persistent=False)
        self.register_buffer("pair_in", torch.tensor(ins, dtype=torch.long), persistent=False)
        self.register_buffer("pair_slot", torch.tensor(slots, dtype=torch.long), persistent=False)
        live = torch.tensor([max(1, sum(1 for v in src if v >= 0)) for src in sources], dtype=torch.float32)
        self.register_buffer("entity_scale", (in_ch * kernel * live).rsqrt(), persistent=False)
        n_w = max(len(s) for s in sources) if shared else self.n_pairs
        self.weight = nn.Parameter(torch.randn(n_w, out_ch, in_ch, kernel))
        self.shared = shared
        self._cache_w = _WeightCache()
        self._cache_w2 = _WeightCache()

    @property
    def scale(self) -> torch.Tensor:
        """(P,) equalised-lr scale of every pair: 1 / sqrt(live fan-in of its output entity)."""
        return self.entity_scale[self.pair_out]

    def effective_weight(self) -> torch.Tensor:
        """(P, C_out, C_in, k): one scaled kernel per live pair (the reference form; ``forward``
        convolves with the raw kernels and applies the per-entity scale to its smaller output)."""
        return self.pair_weight() * self.scale[:, None, None, None]

    def pair_weight(self) -> torch.Tensor:
        """(P, C_out, C_in, k): the raw (unscaled) kernel of every live pair."""
        if not self.shared:
            return self.weight
        return self._cache_w.get(self.weight, lambda: self.weight[self.pair_slot])

    def squared_weight(self, weight: torch.Tensor) -> torch.Tensor:
        """(E_out, C_out, C_in): sum over pairs and taps of squared raw kernels (for demodulation)."""
        def make():
            w2 = weight.pow(2).sum(dim=3)
            return w2.new_zeros(self.e_out, self.out_ch, self.in_ch).index_add_(0, self.pair_out, w2)
        return self._cache_w2.get(self.weight, make)

    def output_gain(self, style: torch.Tensor | None, weight: torch.Tensor, demodulate: bool) -> torch.Tensor:
        """Per-entity equalised-lr scale, times the demodulation factor when modulated:
        (1, E_out, 1) or (B, E_out, C_out). Equal to demodulating the scaled kernels."""
        scale = self.entity_scale.to(weight.dtype)[None, :, None]
        if style is None or not demodulate:
            return scale
        q = torch.einsum("eoi,bi->beo", self.squared_weight(weight), style.pow(2))
        return scale * torch.rsqrt(q * scale.pow(2) + 1e-8)

    def forward(self, x: torch.Tensor, style: torch.Tensor | None = None, demodulate: bool = True):
        b, _, c, t = x.shape
        weight = self.pair_weight()
        if style is not None:
            x = x * style[:, None, :, None]
        if self.stride == 2:
            x = blur_time(x, (2, 2) if self.kernel == 3 else (1, 1))
            padding = 0
        else:
            padding = self.kernel // 2
        t_out = (x.shape[-1] + 2 * padding - self.kernel) // self.stride + 1
        if b * t_out <= BMM_MAX_COLUMNS:
            y = self._pairs_bmm(x, weight, padding, t_out)
        else:  # long sequences: one grouped conv over all pairs (mkldnn is fastest there)
            gathered = x.index_select(1, self.pair_in).reshape(b, self.n_pairs * c, x.shape[-1])
            w = weight.reshape(self.n_pairs * self.out_ch, c, self.kernel)
            y = F.conv1d(gathered, w, stride=self.stride, padding=padding, groups=self.n_pairs)
            y = y.view(b, self.n_pairs, self.out_ch, t_out)
        out = y.new_zeros(b, self.e_out, self.out_ch, y.shape[-1]).index_add_(1, self.pair_out, y)
        return out * self.output_gain(style, weight, demodulate)[..., None]

    def _pairs_bmm(self, x, weight, padding: int, t_out: int) -> torch.Tensor:
        """Short sequences (coarse levels): im2col per pair + one batched matmul -> (B, P, C_out, T)."""
        b, _, c, _ = x.shape
        xp = x.index_select(1, self.pair_in)
        if padding:
            xp = F.pad(xp, (padding, padding))
        cols = xp.unfold(-1, self.kernel, self.stride)  # (B, P, C, T_out, k)
        cols = cols.permute(1, 2, 4, 0, 3).reshape(self.n_pairs, c * self.kernel, b * t_out)
        y = torch.bmm(weight.reshape(self.n_pairs, self.out_ch, c * self.kernel), cols)
        return y.view(self.n_pairs, self.out_ch, b, t_out).permute(2, 0, 1, 3)


class SkeletonUpConv(nn.Module):
    """The convolutional scaler, up direction: (B, E_c, C_in, T) -> (B, E_f, C_out, 2T).

    Each fine entity reads its unique coarse parent (``parent_of[f]``) through a transposed
    stride-2 conv (k = 3), followed by the [1,3,3,1] x 2 blur (StyleGAN2's upsampling conv).
    """

    def __init__(self, in_ch: int, out_ch: int, parent_of: list[int], kernel: int = 3, shared: bool = False):
        super().__init__()
        self.register_buffer("index", torch.tensor(parent_of, dtype=torch.long), persistent=False)
        self.e_out = len(parent_of)
        self.in_ch, self.out_ch, self.kernel = in_ch, out_ch, kernel
        self.scale = 1.0 / math.sqrt(in_ch * kernel)
        n_w = 1 if shared else self.e_out
        self.weight = nn.Parameter(torch.randn(n_w, out_ch, in_ch, kernel))
        self._cache_w = _WeightCache()
        self._cache_w2 = _WeightCache()

    def effective_weight(self) -> torch.Tensor:
        """(E_f, C_out, C_in, k) scaled kernels (the reference form; ``forward`` scales its output)."""
        return self.weight.expand(self.e_out, -1, -1, -1) * self.scale

    def forward(self, x: torch.Tensor, style: torch.Tensor | None = None, demodulate: bool = True):
        b, _, c, t = x.shape
        if style is not None:
            x = x * style[:, None, :, None]
        gathered = x.index_select(1, self.index).reshape(b, self.e_out * c, t)
        # conv_transpose1d weight layout: (in = E*C_in, out/groups = C_out, k); cached without grad
        w = self._cache_w.get(self.weight, lambda: self.weight.expand(self.e_out, -1, -1, -1).transpose(1, 2)
                              .reshape(self.e_out * c, self.out_ch, self.kernel))
        out = F.conv_transpose1d(gathered, w, stride=2, groups=self.e_out)  # (B, E*C_out, 2T+1)
        out = out.view(b, self.e_out, self.out_ch, out.shape[-1])
        out = blur_time(out, (1, 1), gain=2.0)  # -> 2T
        if style is None or not demodulate:
            return out * self.scale
        w2 = self._cache_w2.get(self.weight, lambda: self.weight.pow(2).sum(dim=3))  # (E or 1, C_out, C_in)
        q = torch.einsum("eoi,bi->beo", w2, style.pow(2))
        return out * (self.scale * torch.rsqrt(q * self.scale ** 2 + 1e-8))[..., None]


class EntityLinear(nn.Module):
    """Per-entity 1x1 conv (dist-0 mask): (B, E, C_in, T) -> (B, E, C_out, T), optional style."""

    def __init__(self, in_ch: int, out_ch: int, n_entities: int, shared: bool = False):
        super().__init__()
        self.weight = nn.Parameter(torch.randn(1 if shared else n_entities, out_ch, in_ch))
        self.scale = 1.0 / math.sqrt(in_ch)
        self.n = n_entities

    def forward(self, x: torch.Tensor, style: torch.Tensor | None = None):
        if style is not None:
            x = x * style[:, None, :, None]
        return torch.einsum("eoi,beit->beot", self.weight.expand(self.n, -1, -1), x) * self.scale
