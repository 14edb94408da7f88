"""The fused inference path (modi.nn.inference) equals the training path (Generator.forward /
synthesis) within float rounding: on small random generators of every architecture option and
on the shipped default generator, for batch 1 and 16, from Z, W and W+, with and without truncation."""
import pytest
import torch
from synth import SMALL

from modi.data.synthetic import synthetic_dataset
from modi.model import Model, build_generator, load_model
from modi.nn.generator import ModelConfig
from modi.nn.inference import InferenceGenerator

TOL = 1e-5  # max |fused - training| relative to max |training|; float32 rounding is ~1e-6


def close(fused: torch.Tensor, ref: torch.Tensor, tol: float = TOL) -> None:
    assert fused.shape == ref.shape and fused.dtype == ref.dtype
    err = float((fused - ref).abs().max() / ref.abs().max())
    assert err < tol, f"relative error {err:.2e}"


@pytest.fixture(scope="module")
def skeleton():
    return synthetic_dataset().skeleton


def small_generator(skeleton, **kw):
    """A SMALL generator with every weight and bias away from its initial value."""
    torch.manual_seed(0)
    G = build_generator(ModelConfig(**SMALL, **kw), skeleton).eval().requires_grad_(False)
    with torch.no_grad():
        for p in G.parameters():
            p.add_(0.1 * torch.randn_like(p))
    return G


@pytest.fixture(scope="module")
def shipped():
    return load_model()


@pytest.mark.parametrize("kw", [{}, {"scaler": "pool"}, {"arch": "non-skeleton"}, {"output_blur": 1.5},
                                {"n_inplace": 1}, {"channels": (64, 32, 32)}])
@pytest.mark.parametrize("batch", [1, 16])
def test_small_generator_matches_training_path(skeleton, kw, batch):
    G = small_generator(skeleton, **kw)
    fast = InferenceGenerator(G)
    mean_w = G.mean_latent(256)
    g = torch.Generator().manual_seed(batch)
    z = torch.randn(batch, G.cfg.latent_dim, generator=g)
    wplus = G.broadcast(G.mapping(z)) + 0.3 * torch.randn(batch, G.n_latent, G.cfg.latent_dim, generator=g)
    with torch.no_grad():
        assert torch.equal(fast.mapping(z), G.mapping(z))  # the same ops: bit-identical W
        for psi in (1.0, 0.7):
            close(fast(z, truncation=psi, mean_w=mean_w), G(z, truncation=psi, mean_w=mean_w))
        close(fast.synthesis(wplus), G.synthesis(wplus))
        close(fast.synthesis(wplus[:, :1]), G.synthesis(wplus[:, :1]))
        z2 = torch.randn(batch, G.cfg.latent_dim, generator=g)
        out, lat = fast(z, mix_with=z2, crossover=3, return_latents=True)
        ref, ref_lat = G(z, mix_with=z2, crossover=3, return_latents=True)
        close(out, ref)
        assert torch.equal(lat, ref_lat)


@pytest.mark.parametrize("batch", [1, 16])
@pytest.mark.parametrize("psi", [1.0, 0.7])
def test_shipped_generator_matches_training_path(shipped, batch, psi):
    G, fast = shipped.G, shipped.fast_generator()
    for seed in range(3 if batch == 1 else 2):
        z = torch.randn(batch, G.cfg.latent_dim, generator=torch.Generator().manual_seed(seed))
        with torch.no_grad():
            close(fast(z, truncation=psi, mean_w=shipped.w_avg), G(z, truncation=psi, mean_w=shipped.w_avg))


def test_model_fast_flag_matches_and_w_plus_edits(shipped):
    """Model.synthesize(fast=True), as the explorer calls it: W+ with per-slot edits, and W."""
    w = shipped.sample_w([3, 4, 5], truncation=0.7)
    wplus = shipped.broadcast(w).clone()
    wplus[:, 4:9] += 0.5 * torch.randn(3, 5, shipped.latent_dim, generator=torch.Generator().manual_seed(0))
    for x in (w, wplus):
        close(shipped.synthesize_raw(x, fast=True), shipped.synthesize_raw(x))
        a, b = shipped.synthesize(x, fast=True), shipped.synthesize(x)
        assert abs(a.joints - b.joints).max() < 1e-4  # metres
    close(shipped.synthesize_raw(wplus, batch=2, fast=True), shipped.synthesize_raw(wplus))


@pytest.mark.parametrize("kw", [{}, {"scaler": "pool"}, {"arch": "non-skeleton"}])
@pytest.mark.parametrize("batch", [1, 3])
def test_latent_gradients_match_training_path(skeleton, kw, batch):
    """latent_synthesis: the same output and the same gradient w.r.t. W+ as the training path; no
    gradient reaches the fused weights."""
    G = small_generator(skeleton, **kw)
    fast = InferenceGenerator(G)
    g = torch.Generator().manual_seed(batch)
    wplus = G.broadcast(G.mapping(torch.randn(batch, G.cfg.latent_dim, generator=g)))
    wplus = (wplus + 0.3 * torch.randn(wplus.shape, generator=g)).detach()
    target = torch.randn(G.synthesis(wplus[:1]).shape[1:], generator=g)
    grads, outs = [], []
    for fn in (G.synthesis, fast.latent_synthesis):
        w = wplus.clone().requires_grad_(True)
        with torch.enable_grad():
            out = fn(w)
            ((out - target) ** 2).mean().backward()
        outs.append(out.detach())
        grads.append(w.grad)
    close(outs[1], outs[0])
    close(grads[1], grads[0])
    assert not any(t.requires_grad for t in vars(fast).values() if isinstance(t, torch.Tensor))


def test_fast_generator_is_cached_and_follows_weight_changes(skeleton):
    G = small_generator(skeleton)
    model = Model(G, skeleton, synthetic_dataset().normalizer, G.mean_latent(64))
    fast = model.fast_generator()
    assert model.fast_generator() is fast
    w = model.sample_w([1, 2])
    before = model.synthesize_raw(w, fast=True)
    with torch.no_grad():
        G.to_motion[-1].bias.add_(1.0)
    assert model.fast_generator() is not fast
    after = model.synthesize_raw(w, fast=True)
    close(after, model.synthesize_raw(w))
    assert not torch.allclose(before, after)


def test_bad_latent_shapes_are_refused(skeleton):
    fast = InferenceGenerator(small_generator(skeleton))
    with pytest.raises(ValueError, match="expected W"):
        fast.synthesis(torch.zeros(2, 3, fast.cfg.latent_dim))
    with pytest.raises(ValueError, match="truncation needs mean_w"):
        fast(torch.zeros(1, fast.cfg.latent_dim), truncation=0.5)
