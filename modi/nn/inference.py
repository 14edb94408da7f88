"""A fused, inference-only copy of a trained :class:`~modi.nn.generator.Generator`.

``InferenceGenerator(G)`` computes what ``G`` computes (same z / W / W+, truncation and mixing;
equal within float rounding) with fewer and larger ops. Its weights are constants (no gradient
reaches them); ``latent_synthesis`` lets gradients flow to W+, for fits on the latents. What is
folded once, at build time, from G's weights:

* the equalised-lr scales into the weights; the leaky ReLU's sqrt(2) gain into the styles of the
  layers that read it (and 1/2 into their demodulation sums); the mapping network is left as it is
  (its W is bit-identical to G's: the synthesis amplifies rounding differences in W);
* demodulation into ``rsqrt(s² @ ΣW² + ε/scale²)`` per layer: one small matmul and an rsqrt;
* the first conv, whose input is the learned constant, into one matrix applied to its style
  (conv0(const * s) = A s);
* the up-sampling conv and the [1,3,3,1] blur that follows it into one 3-tap conv with two output
  phases (even and odd frames), so it runs as one batched matmul like the in-place convs;
* the ToMotion skip chain (un-pooling, x2 up-sampling per level), the output blur, the live-feature
  mask and the ToMotion biases into one time matrix per level and a constant.

Activations run as ``(E, C, T, B)`` (batch innermost), so every skeleton conv is one gather of
im2col columns (``index_select`` on a strided view) and one ``bmm`` over its (output, input) entity
pairs, summed into the output entities with ``index_add_``.

``compile()`` optionally wraps the synthesis in ``torch.compile`` (one graph per batch size, built
on first use): it is slow to build and never needed.
"""
from __future__ import annotations

import threading
import time

import torch
import torch.nn.functional as F

from modi.nn.generator import Generator, PoolUp, broadcast_wplus, input_latents
from modi.nn.layers import SQRT2, fused_leaky_relu, gaussian_time_matrix, upsample_time
from modi.nn.skeleton_conv import SkeletonConv, SkeletonUpConv

EPS = 1e-8  # demodulation epsilon (as in SkeletonConv.output_gain)
SMALL_N = 8  # matmul columns (T * B) up to which the transposed product is faster (MKL, small N)


def _f32(t: torch.Tensor) -> torch.Tensor:
    return t.to(torch.float32).contiguous()


def _upsample_matrix(n: int) -> torch.Tensor:
    """(n, 2n) float64 matrix of ``upsample_time`` (x @ M)."""
    return upsample_time(torch.eye(n, dtype=torch.float64))


def _im2col(x: torch.Tensor, index: torch.Tensor | None) -> torch.Tensor:
    """x (E, C, T + 2, B) zero-padded in time -> (len(index), C * 3, T * B): 3-tap columns of the
    entities ``index`` (all when None), one copy."""
    x = x.contiguous()
    e, c, tp, b = x.shape
    s = x.stride()
    view = x.as_strided((e, c, 3, (tp - 2) * b), (s[0], s[1], b, 1))
    cols = view.index_select(0, index) if index is not None else view.contiguous()
    return cols.view(cols.shape[0], c * 3, -1)


def _pad_time(x: torch.Tensor) -> torch.Tensor:
    """(E, C, T, B) -> (E, C, T + 2, B) with a zero frame at each end."""
    return F.pad(x, (0, 0, 1, 1))


class _Mod:
    """A modulated, demodulated layer's shared parts: the bias of its activation and its
    demodulation ``rsqrt(ΣW²/f² @ s'² + ε/scale²)`` for the folded style s' = f s."""

    def __init__(self, w2: torch.Tensor, scale: torch.Tensor, fold: float, bias: torch.Tensor):
        """w2 (E, O, C) sum over taps (and pairs) of the squared raw kernels; scale (E,) or scalar
        equalised-lr scale of each output entity; bias (O,)."""
        e, o, c = w2.shape
        self.w2 = _f32(w2.double().reshape(e * o, c) / fold ** 2)              # (E*O, C)
        scale = torch.as_tensor(scale, dtype=torch.float64).reshape(-1, 1).expand(e, o)
        self.eps = _f32((EPS / scale.pow(2)).reshape(e * o, 1))                 # (E*O, 1)
        self.bias = _f32(bias.reshape(1, -1, 1, 1))                             # (1, O, 1, 1)
        self.e, self.o = e, o

    def gain(self, s: torch.Tensor) -> torch.Tensor:
        """s (C, B) folded style -> (E, O, 1, B) output gain (scale and demodulation)."""
        return torch.addmm(self.eps, self.w2, s * s).rsqrt_().view(self.e, self.o, 1, -1)

    def act(self, y: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        """Leaky ReLU of the demodulated y (E, O, T, B) plus bias (its sqrt 2 lives in the next styles)."""
        return F.leaky_relu(torch.addcmul(self.bias, y, self.gain(s)), 0.2)


class _PairConv:
    """Raw kernels (P, O, K) of a k=3 conv over entity pairs, as one bmm (or its transpose for few
    columns), summed into E output entities."""

    def __init__(self, weight: torch.Tensor, pair_in, pair_out, e_out: int):
        p, o, c, k = weight.shape
        self.w = _f32(weight.reshape(p, o, c * k))
        self.pair_in, self.pair_out, self.e_out, self.o = pair_in, pair_out, e_out, o

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """x (E_in, C, T + 2, B) padded -> (E_out, O, T, B)."""
        t, b = x.shape[2] - 2, x.shape[3]
        cols = _im2col(x, self.pair_in)
        if t * b <= SMALL_N:  # few columns: MKL is faster with the weights as the right operand
            y = torch.bmm(cols.transpose(1, 2), self.w.transpose(1, 2)).transpose(1, 2)
        else:
            y = torch.bmm(self.w, cols)
        if self.pair_out is None:
            return y.reshape(self.e_out, self.o, t, b)
        out = y.new_zeros(self.e_out, self.o, t * b).index_add_(0, self.pair_out, y)
        return out.view(self.e_out, self.o, t, b)


class _InplaceConv:
    """StyledConv over a SkeletonConv (k = 3, stride 1): (E, C, T, B) -> (E, O, T, B)."""

    def __init__(self, conv: SkeletonConv, bias: torch.Tensor, fold: float):
        if conv.stride != 1 or conv.kernel != 3:
            raise ValueError("the fused path supports k=3 stride-1 skeleton convs only")
        w = conv.pair_weight().detach()
        self.pairs = _PairConv(w, conv.pair_in, conv.pair_out, conv.e_out)
        self.mod = _Mod(conv.squared_weight(w).detach(), conv.entity_scale, fold, bias.detach())

    def __call__(self, x: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        return self.mod.act(self.pairs(_pad_time(x * s[None, :, None, :])), s)


class _PoolUpConv(_InplaceConv):
    """StyledConv over PoolUp (scaler "pool"): un-pool + x2 up-sample, then the in-place conv."""

    def __init__(self, pool: PoolUp, bias: torch.Tensor, fold: float):
        super().__init__(pool.conv, bias, fold)
        self.index = pool.index
        self.up: dict = {}

    def __call__(self, x: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        t = x.shape[2]
        if t not in self.up:
            self.up[t] = _f32(_upsample_matrix(t)).to(x.device)
        x = (x.index_select(0, self.index).transpose(2, 3) @ self.up[t]).transpose(2, 3)
        return super().__call__(x, s)


class _UpConv:
    """StyledConv over SkeletonUpConv: the stride-2 transposed conv and its [1,3,3,1] x2 blur are one
    3-tap conv over the coarse frames with two output phases (even, odd output frames)."""

    def __init__(self, conv: SkeletonUpConv, bias: torch.Tensor, fold: float):
        w = conv.weight.detach().double().expand(conv.e_out, -1, -1, -1)        # (E_f, O, C, 3)
        # composite kernel kk[..., q + 2], q = -2..3, of the transposed conv (taps j) then the blur
        # (taps k, x2 gain): out[m] = sum_t kk[m - 2t] x[t] with q = j - k + 1
        taps = torch.tensor([1.0, 3.0, 3.0, 1.0], dtype=torch.float64) * 2.0 / 8.0
        mix = torch.zeros(3, 6, dtype=torch.float64)
        for j in range(3):
            for k in range(4):
                mix[j, j - k + 3] += taps[k]
        kk = w @ mix                                                            # (E_f, O, C, 6)
        # output frame 2r + ph reads x[r - 1 + i] (i = 0, 1, 2) with kk[..., ph + 4 - 2i]
        kern = kk[..., torch.tensor([[4, 2, 0], [5, 3, 1]])]                    # (E_f, O, C, 2, 3)
        e, o, c = w.shape[:3]
        kern = kern.permute(0, 3, 1, 2, 4).reshape(e, 2 * o, c, 3)              # rows (phase, O)
        self.pairs = _PairConv(kern, conv.index, None, e)
        self.mod = _Mod(w.pow(2).sum(3), torch.tensor(conv.scale), fold, bias.detach())
        self.e, self.o = e, o

    def __call__(self, x: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        """x (E_c, C, T, B) -> (E_f, O, 2T, B)."""
        t, b = x.shape[2], x.shape[3]
        y = self.pairs(_pad_time(x * s[None, :, None, :]))                     # (E_f, 2*O, T, B)
        y = y.view(self.e, 2, self.o, t, b).permute(0, 2, 3, 1, 4).reshape(self.e, self.o, 2 * t, b)
        return self.mod.act(y, s)


class _Const0:
    """conv0 applied to the learned constant: y (E, O, T0, B) = A (E*O*T0, C) @ s (C, B), run as
    (s^T A^T)^T (faster in MKL for few samples)."""

    def __init__(self, G: Generator):
        conv: SkeletonConv = G.conv0.conv
        w = conv.pair_weight().detach().double()                                # (P, O, C, 3)
        const = F.pad(G.const.detach().double()[0], (1, 1))                    # (E, C, T0 + 2)
        cols = const.index_select(0, conv.pair_in).unfold(-1, 3, 1).transpose(1, 2)  # (P, T0, C, 3)
        a = w.new_zeros(w.shape[0], w.shape[1], cols.shape[1], w.shape[2])     # (P, O, T0, C)
        for j in range(3):
            a.addcmul_(w[:, :, None, :, j], cols[:, None, :, :, j])
        onehot = torch.zeros(conv.e_out, len(conv.pair_out), dtype=torch.float64)
        onehot[conv.pair_out, torch.arange(len(conv.pair_out))] = 1.0
        a = (onehot @ a.reshape(len(conv.pair_out), -1)).view(conv.e_out, *a.shape[1:])
        self.e, self.o, self.t = a.shape[:3]
        self.at = _f32(a.reshape(-1, a.shape[-1]).t())                           # (C, E*O*T0)
        self.mod = _Mod(conv.squared_weight(conv.pair_weight()).detach(), conv.entity_scale, 1.0,
                        G.conv0.act.bias.detach())

    def __call__(self, s: torch.Tensor) -> torch.Tensor:
        b = s.shape[1]
        y = (s.t() @ self.at).t()
        return self.mod.act(y.view(self.e, self.o, self.t, b), s)


class _ToMotion:
    """ToMotion's per-entity 1x1 modulated conv (no demodulation, no bias: the biases are folded
    into the output constant): (E, C, T, B) -> (E, K, T, B)."""

    def __init__(self, tom):
        conv = tom.conv
        self.w = _f32(conv.weight.detach().double().expand(conv.n, -1, -1) * conv.scale)  # (E, K, C)

    def __call__(self, x: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        e, c, t, b = x.shape
        if b == 1:
            return torch.bmm(self.w * s[:, 0], x.reshape(e, c, t)).view(e, -1, t, 1)
        return torch.bmm(self.w, (x * s[None, :, None, :]).reshape(e, c, t * b)).view(e, -1, t, b)


class InferenceGenerator:
    """Fused, no-grad forward of a trained Generator: z (B, D) / W (B, D) / W+ (B, L, D) ->
    motion (B, E, K, T), equal to ``G`` within float rounding. Holds its own folded copies of the
    weights: rebuild it after G's weights change."""

    def __init__(self, G: Generator):
        if G.cfg.scaler not in ("conv", "pool"):
            raise ValueError(f"unknown scaler {G.cfg.scaler!r}")
        with torch.no_grad():
            self._build(G)
        self._compiled: dict = {}
        self._compile_opts: dict | None = None
        self._lock = threading.Lock()

    # --- building ------------------------------------------------------------------------------
    def _build(self, G: Generator) -> None:
        self.cfg, self.n_latent, self.device = G.cfg, G.n_latent, G.const.device
        # the mapping keeps the training path's ops (bit-identical W: the synthesis amplifies any
        # rounding difference in W tenfold); only the bias products are made once
        self.map_layers = [(lin.weight.detach(), lin.scale, (lin.bias * lin.lr_mul).detach())
                           for lin in list(G.style.net)[1:]]                    # PixelNorm first
        # every styled layer in synthesis order: (slot, affine, fold of its input's sqrt 2)
        styled = [(0, G.conv0.affine, 1.0), (1, G.to_motion[0].affine, SQRT2)]
        slot = 1
        for up, convs, tom in zip(G.ups, G.convs, G.to_motion[1:]):
            styled.append((slot, up.affine, SQRT2))
            styled += [(slot + 1 + i, c.affine, SQRT2) for i, c in enumerate(convs)]
            slot += 1 + len(convs)
            styled.append((slot, tom.affine, SQRT2))
        rows, bias, self.style_rows, self.slot_rows = [], [], [], []
        start = 0
        for s, aff, fold in styled:
            rows.append(aff.weight.detach().double() * (aff.scale * fold))
            bias.append(aff.bias.detach().double() * (aff.lr_mul * fold))
            n = aff.weight.shape[0]
            self.style_rows.append((start, start + n))
            if self.slot_rows and self.slot_rows[-1][0] == s:
                self.slot_rows[-1] = (s, self.slot_rows[-1][1], start + n)
            else:
                self.slot_rows.append((s, start, start + n))
            start += n
        self.style_w = _f32(torch.cat(rows))                                    # (S, D), all layers
        self.style_b = _f32(torch.cat(bias)[:, None])                           # (S, 1)
        self.slot_w = [(s, self.style_w[a:b].contiguous(), self.style_b[a:b]) for s, a, b in self.slot_rows]

        self.conv0 = _Const0(G)
        self.toms = [_ToMotion(G.to_motion[0])]
        self.ups, self.convs = [], []
        for up, convs, tom in zip(G.ups, G.convs, G.to_motion[1:]):
            kind = _PoolUpConv if isinstance(up.conv, PoolUp) else _UpConv
            self.ups.append(kind(up.conv, up.act.bias, SQRT2))
            self.convs.append([_InplaceConv(c.conv, c.act.bias, SQRT2) for c in convs])
            self.toms.append(_ToMotion(tom))
        self._build_output(G)

    def _build_output(self, G: Generator) -> None:
        """Per level l: fine-entity index (E_L,) and time matrix (T_l, T) carrying its ToMotion
        output to the final motion; plus the folded biases (E, K, T, 1) and mask (E, K, 1, 1)."""
        n = len(self.toms)
        t_l = [G.const.shape[-1] * 2 ** i for i in range(n)]
        e_l = [tom.bias.shape[0] for tom in G.to_motion]
        index = [torch.arange(e_l[-1], device=self.device)]
        mats = [torch.eye(t_l[-1], dtype=torch.float64, device=self.device)]
        for lv in range(n - 1, 0, -1):   # level lv-1 -> lv: un-pool (skip_index) then x2 in time
            index.insert(0, G.to_motion[lv].skip_index[index[0]])
            mats.insert(0, _upsample_matrix(t_l[lv - 1]).to(self.device) @ mats[0])
        if G.cfg.output_blur > 0:
            blur = gaussian_time_matrix(t_l[-1], G.cfg.output_blur, torch.float64, self.device)
            mats = [m @ blur for m in mats]
        mask = G.output_mask if G.output_mask is not None else torch.ones(e_l[-1], G.cfg.features, 1)
        mask = mask.double().to(self.device)
        const = 0
        for tom, idx, m in zip(G.to_motion, index, mats):
            const = const + tom.bias.detach().double()[idx] * m.sum(0)       # (E, K, T)
        self.out_index = index[:-1] + [None]                                   # the last is the identity
        self.out_mat = _f32(torch.cat(mats, 0))                                 # (sum T_l, T)
        self.out_const = _f32((const * mask)[..., None])                        # (E, K, T, 1)
        self.out_mask = _f32(mask[..., None])                                   # (E, K, 1, 1)

    # --- latents -------------------------------------------------------------------------------
    def mapping(self, z: torch.Tensor) -> torch.Tensor:
        """z (B, D) -> w (B, D)."""
        with torch.no_grad():
            x = z * torch.rsqrt(z.pow(2).mean(dim=-1, keepdim=True) + 1e-8)
            for w, scale, b in self.map_layers:
                x = fused_leaky_relu(F.linear(x, w) * scale, b, channel_dim=-1)
            return x

    def broadcast(self, w: torch.Tensor) -> torch.Tensor:
        """(B, D) or (B, 1, D) or (B, n_latent, D) -> (B, n_latent, D) (a view where possible)."""
        return broadcast_wplus(w, self.n_latent, self.cfg.latent_dim)

    def styles(self, w: torch.Tensor) -> torch.Tensor:
        """W (B, D) or W+ (B, n_latent, D) -> (S, B) folded styles of every layer (rows ``style_rows``)."""
        if w.dim() == 2:
            return torch.addmm(self.style_b, self.style_w, w.t())
        if w.dim() == 3 and w.shape[1] == 1:
            return torch.addmm(self.style_b, self.style_w, w[:, 0].t())
        w = self.broadcast(w)
        return torch.cat([torch.addmm(b, ws, w[:, s].t()) for s, ws, b in self.slot_w])

    # --- synthesis -----------------------------------------------------------------------------
    def _synthesis(self, w: torch.Tensor) -> torch.Tensor:
        st = self.styles(w)
        rows = iter(self.style_rows)

        def style():
            a, b = next(rows)
            return st[a:b]

        x = self.conv0(style())
        outs = [self.toms[0](x, style())]
        for up, convs, tom in zip(self.ups, self.convs, self.toms[1:]):
            x = up(x, style())
            for conv in convs:
                x = conv(x, style())
            outs.append(tom(x, style()))
        outs = [o if i is None else o.index_select(0, i) for o, i in zip(outs, self.out_index)]
        y = torch.cat(outs, 2).transpose(2, 3) @ self.out_mat                 # (E, K, B, T)
        y = torch.addcmul(self.out_const, y.transpose(2, 3), self.out_mask)    # (E, K, T, B)
        return y.permute(3, 0, 1, 2).contiguous()

    def synthesis(self, w: torch.Tensor) -> torch.Tensor:
        """W (B, D) or W+ (B, n_latent, D) -> motion (B, E, K, T); W avoids the per-slot style matmuls."""
        with torch.no_grad():
            fn = self._compiled_for(w) if self._compile_opts is not None else None
            return (fn or self._synthesis)(w)

    def latent_synthesis(self, w: torch.Tensor) -> torch.Tensor:
        """As :meth:`synthesis`, with autograd on: gradients reach ``w`` (and what it was computed
        from), never the folded weights. The same gradients as the training path within float
        rounding; at batch 1 a forward and backward take about 2.3x less time there (one thread),
        at batch 9 about the same."""
        with torch.enable_grad():
            return self._synthesis(w)

    def __call__(self, z_or_w: torch.Tensor, input_space: str = "z", truncation: float = 1.0,
                 mean_w: torch.Tensor | None = None, mix_with: torch.Tensor | None = None,
                 crossover: int | None = None, return_latents: bool = False):
        """As ``Generator.forward``: from Z (B, D), W (B, D) or W+ (B, n_latent, D) with truncation
        (about ``mean_w`` (D,)) and style mixing."""
        with torch.no_grad():
            w, mix_with = input_latents(self.mapping, z_or_w, input_space, mix_with)
            if mix_with is not None:
                a, b = self.broadcast(w), self.broadcast(mix_with)
                cross = crossover if crossover is not None else self.n_latent // 2
                idx = torch.arange(self.n_latent, device=a.device).view(1, -1, 1)
                w = torch.where(idx < cross, a, b)
            if truncation != 1.0:
                if mean_w is None:
                    raise ValueError("truncation needs mean_w (w̄)")
                w = mean_w + truncation * (w - mean_w)
            motion = self.synthesis(w)
            return (motion, self.broadcast(w)) if return_latents else motion

    # --- torch.compile -------------------------------------------------------------------------
    def compile(self, mode: str | None = None, enabled: bool = True) -> InferenceGenerator:
        """Use ``torch.compile`` (``mode``: None for the default, or e.g. "max-autotune-no-cudagraphs")
        for ``synthesis``: one static graph per input shape, built on the first call with that shape
        (seconds to minutes on a small CPU; call ``warm`` from a worker thread to pay it ahead)."""
        opts = {"mode": mode} if enabled else None
        with self._lock:
            if opts != self._compile_opts:
                self._compiled.clear()
            self._compile_opts = opts
        return self

    def warm(self, batch_sizes=(1,), w_plus: bool = False) -> dict:
        """Build (compile, when enabled) and run once for each batch size; returns seconds per size."""
        out = {}
        for b in batch_sizes:
            shape = (b, self.n_latent, self.cfg.latent_dim) if w_plus else (b, self.cfg.latent_dim)
            t = time.perf_counter()
            self.synthesis(torch.zeros(shape, device=self.device))
            out[b] = time.perf_counter() - t
        return out

    def _compiled_for(self, w: torch.Tensor):
        key = (tuple(w.shape), w.dtype, str(w.device))
        with self._lock:
            fn = self._compiled.get(key)
            if fn is None:
                fn = torch.compile(self._synthesis, dynamic=False, fullgraph=False, **self._compile_opts)
                self._compiled[key] = fn
        return fn
