"""The fast skeleton convolutions equal a slow, obviously-correct dense masked implementation with
per-sample modulated (and demodulated) kernels, in outputs and gradients (float64)."""
import math

import pytest
import torch
import torch.nn.functional as F
from synth import BANDAI_PARENTS

from modi.motion.hierarchy import build_hierarchy
from modi.nn.layers import upsample_time
from modi.nn.skeleton_conv import BMM_MAX_COLUMNS, SkeletonConv, SkeletonUpConv
from modi.nn.topology import grid_topology, skeleton_topology

TOP = skeleton_topology(build_hierarchy(BANDAI_PARENTS, (15, 19)))


@pytest.fixture(autouse=True)
def float64():
    """Tight comparisons in double precision; restore the default for other test modules."""
    old = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    yield
    torch.set_default_dtype(old)


def dense_kernel(conv: SkeletonConv, e_in: int) -> torch.Tensor:
    """(C_out, C_in, E_out, E_in, k) dense masked kernel with the equalised-lr scale applied."""
    w = conv.effective_weight()
    dense = torch.zeros(conv.out_ch, conv.in_ch, conv.e_out, e_in, conv.kernel)
    for p in range(conv.n_pairs):
        o, i = int(conv.pair_out[p]), int(conv.pair_in[p])
        dense[:, :, o, i, :] = dense[:, :, o, i, :] + w[p]
    return dense


def blur_reference(x, pad, gain=1.0):
    k = torch.tensor([1.0, 3.0, 3.0, 1.0]) / 8 * gain
    shape = x.shape
    y = F.conv1d(F.pad(x.reshape(-1, 1, shape[-1]), pad), k.view(1, 1, 4))
    return y.reshape(*shape[:-1], -1)


def dense_forward(conv: SkeletonConv, x, style=None, demodulate=True):
    b, e_in, c, t = x.shape
    dense = dense_kernel(conv, e_in)
    out = []
    for s in range(b):
        w = dense if style is None else dense * style[s].view(1, -1, 1, 1, 1)
        if style is not None and demodulate:
            d = torch.rsqrt(w.pow(2).sum(dim=(1, 3, 4)) + 1e-8)  # (C_out, E_out)
            w = w * d[:, None, :, None, None]
        xs = x[s]
        if conv.stride == 2:
            xs = blur_reference(xs, (2, 2) if conv.kernel == 3 else (1, 1))
            pad = 0
        else:
            pad = conv.kernel // 2
        xs = F.pad(xs, (pad, pad))  # (E_in, C_in, T')
        n_out = (xs.shape[-1] - conv.kernel) // conv.stride + 1
        y = torch.zeros(conv.e_out, conv.out_ch, n_out)
        for tt in range(n_out):
            window = xs[:, :, tt * conv.stride: tt * conv.stride + conv.kernel]  # (E_in, C_in, k)
            y[:, :, tt] = torch.einsum("oiefk,fik->eo", w, window)
        out.append(y)
    return torch.stack(out)


def dense_up_forward(conv: SkeletonUpConv, x, style, demodulate=True):
    b, e_c, c, t = x.shape
    w_eff = conv.effective_weight()  # (E_f, C_out, C_in, k)
    dense = torch.zeros(conv.out_ch, c, conv.e_out, e_c, conv.kernel)
    for f in range(conv.e_out):
        dense[:, :, f, int(conv.index[f]), :] = w_eff[f]
    out = []
    for s in range(b):
        w = dense * style[s].view(1, -1, 1, 1, 1)
        if demodulate:
            w = w * torch.rsqrt(w.pow(2).sum(dim=(1, 3, 4)) + 1e-8)[:, None, :, None, None]
        y = torch.zeros(conv.e_out, conv.out_ch, 2 * t + 1)
        for tt in range(t):
            for k in range(conv.kernel):
                y[:, :, 2 * tt + k] += torch.einsum("oifc,ci->fo", w[..., k], x[s, :, :, tt])
        out.append(blur_reference(y, (1, 1), gain=2.0))
    return torch.stack(out)


@pytest.mark.parametrize("level,frames,bmm", [(4, 64, False), (4, 8, True), (2, 48, False), (2, 12, True),
                                              (0, 4, True)])
def test_inplace_conv_matches_dense(level, frames, bmm):
    assert (3 * frames <= BMM_MAX_COLUMNS) == bmm  # both code paths (im2col + bmm, grouped conv) covered
    torch.manual_seed(level)
    top = TOP[level]
    conv = SkeletonConv(5, 6, top.inplace, 3, 1)
    x = torch.randn(3, top.n_entities, 5, frames, requires_grad=True)
    style = torch.randn(3, 5, requires_grad=True)
    fast = conv(x, style)
    slow = dense_forward(conv, x, style)
    assert torch.allclose(fast, slow, atol=1e-10, rtol=1e-9)
    g = torch.randn_like(fast)
    grads_fast = torch.autograd.grad((fast * g).sum(), (x, style, conv.weight))
    grads_slow = torch.autograd.grad((dense_forward(conv, x, style) * g).sum(), (x, style, conv.weight))
    for a, b in zip(grads_fast, grads_slow):
        assert torch.allclose(a, b, atol=1e-9, rtol=1e-8)


@pytest.mark.parametrize("kernel,frames,bmm", [(3, 16, True), (1, 16, True), (3, 32, True), (3, 160, False),
                                               (1, 160, False)])
def test_down_conv_matches_dense(kernel, frames, bmm):
    assert (2 * frames // 2 <= BMM_MAX_COLUMNS) == bmm
    torch.manual_seed(kernel)
    fine, coarse = TOP[4], TOP[3]
    conv = SkeletonConv(4, 7, coarse.down, kernel, stride=2)
    x = torch.randn(2, fine.n_entities, 4, frames, requires_grad=True)
    fast = conv(x)
    slow = dense_forward(conv, x)
    assert fast.shape == (2, coarse.n_entities, 7, frames // 2)
    assert torch.allclose(fast, slow, atol=1e-10)
    gx_fast, gw_fast = torch.autograd.grad(fast.square().sum(), (x, conv.weight))
    gx_slow, gw_slow = torch.autograd.grad(dense_forward(conv, x).square().sum(), (x, conv.weight))
    assert torch.allclose(gx_fast, gx_slow, atol=1e-9) and torch.allclose(gw_fast, gw_slow, atol=1e-9)


def test_up_conv_matches_dense():
    torch.manual_seed(3)
    coarse, fine = TOP[1], TOP[2]
    conv = SkeletonUpConv(6, 5, fine.parent_of)
    x = torch.randn(2, coarse.n_entities, 6, 4, requires_grad=True)
    style = torch.randn(2, 6, requires_grad=True)
    fast = conv(x, style)
    assert fast.shape == (2, fine.n_entities, 5, 8)
    assert torch.allclose(fast, dense_up_forward(conv, x, style), atol=1e-10)
    grads = [torch.autograd.grad(f.square().sum(), (x, style, conv.weight))
             for f in (conv(x, style), dense_up_forward(conv, x, style))]
    for a, b in zip(*grads):
        assert torch.allclose(a, b, atol=1e-9)


@pytest.mark.parametrize("shared", [False, True])
def test_inference_weight_cache_follows_weight_updates(shared):
    """Without grad, derived weights are cached; an in-place optimiser-style update must refresh them."""
    torch.manual_seed(5)
    top = TOP[3]
    conv = SkeletonConv(4, 4, top.inplace, 3, 1, shared=shared)
    x, style = torch.randn(2, top.n_entities, 4, 8), torch.randn(2, 4)
    with torch.no_grad():
        first = conv(x, style)
        assert torch.equal(first, conv(x, style))
        conv.weight.mul_(0.5).add_(0.1)
        updated = conv(x, style)
    assert torch.allclose(updated, dense_forward(conv, x, style), atol=1e-10)
    assert not torch.allclose(updated, first)


def test_equalised_lr_counts_live_fan_in():
    top = TOP[4]
    conv = SkeletonConv(8, 8, top.inplace)
    for p in range(conv.n_pairs):
        e = int(conv.pair_out[p])
        assert float(conv.scale[p]) == pytest.approx(1 / math.sqrt(8 * 3 * len(top.inplace[e])))
    assert conv.n_pairs == sum(len(n) for n in top.inplace)  # cost grows with pairs, not E^2


def test_shared_grid_conv_is_a_plain_conv():
    """The skeleton-unaware ablation equals an ordinary 2-D conv over the entity x time grid."""
    torch.manual_seed(0)
    top = grid_topology(build_hierarchy(BANDAI_PARENTS, (15, 19)))[4]
    conv = SkeletonConv(3, 4, top.inplace, 3, shared=True)
    x = torch.randn(2, top.n_entities, 3, 10)
    w = conv.weight * conv.scale[2]  # pairs 2.. belong to entity 1, an interior entity (3 live slots)
    ref = F.conv2d(x.permute(0, 2, 1, 3), w.permute(1, 2, 0, 3), padding=1).permute(0, 2, 1, 3)
    assert torch.allclose(conv(x)[:, 1:-1], ref[:, 1:-1], atol=1e-10)


def test_upsample_time_doubles_and_preserves_constants():
    x = torch.ones(2, 3, 8)
    y = upsample_time(x)
    assert y.shape == (2, 3, 16)
    assert torch.allclose(y[..., 2:-2], torch.ones(2, 3, 12))
