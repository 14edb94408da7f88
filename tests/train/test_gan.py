import os
import socket
import subprocess
import sys

import numpy as np
import pytest
import torch
from synth import BANDAI_PARENTS, SMALL, small_trainer, walk_dataset, walk_text

from modi.data.dataset import load_dataset, prepare_dataset
from modi.errors import CheckpointError
from modi.model import Model, topology_for
from modi.motion.hierarchy import build_hierarchy
from modi.motion.skeleton import Skeleton
from modi.nn.discriminator import Discriminator
from modi.nn.generator import Generator, ModelConfig
from modi.nn.topology import skeleton_topology
from modi.train.gan import TrainConfig, Trainer

TOP = skeleton_topology(build_hierarchy(BANDAI_PARENTS, (15, 19)))


def test_generator_shapes_at_every_level_and_wplus_usage():
    torch.manual_seed(0)
    cfg = ModelConfig(**SMALL)
    G = Generator(cfg, TOP)
    assert G.n_latent == 14
    wplus = G.broadcast(G.mapping(torch.randn(3, 32))).detach().requires_grad_(True)
    motion, levels = G.synthesis(wplus, return_levels=True)
    assert [tuple(m.shape) for m in levels] == [(3, e, 4, t) for e, t in zip([5, 6, 10, 14, 24], [4, 8, 16, 32, 64])]
    assert motion.shape == (3, 24, 4, 64)
    motion.square().sum().backward()
    per_slot = wplus.grad.abs().sum(dim=(0, 2))
    assert (per_slot > 0).all(), f"every W+ slot drives something: {per_slot.tolist()}"
    for name, p in G.named_parameters():
        if not name.startswith("style."):  # mapping is bypassed when feeding W+ directly
            assert p.grad is not None and p.grad.abs().sum() > 0, name


def test_every_generator_and_discriminator_parameter_gets_gradient():
    torch.manual_seed(1)
    cfg = ModelConfig(**SMALL)
    G, D = Generator(cfg, TOP), Discriminator(cfg, TOP)
    logits = D(G(torch.randn(4, 32)))
    assert logits.shape == (4,)
    logits.sum().backward()
    for net in (G, D):
        for name, p in net.named_parameters():
            assert p.grad is not None and torch.isfinite(p.grad).all() and p.grad.abs().sum() > 0, name


def test_truncation_mixing_and_input_spaces():
    torch.manual_seed(2)
    G = Generator(ModelConfig(**SMALL), TOP).eval()
    z = torch.randn(2, 32)
    w = G.mapping(z)
    w_avg = G.mean_latent(256)
    with torch.no_grad():
        assert torch.allclose(G(z), G(w, input_space="w"), atol=1e-6)
        assert torch.allclose(G(z, truncation=0.0, mean_w=w_avg), G(w_avg.expand(2, -1), input_space="w"), atol=1e-5)
        mixed = G.mix(w[:1], w[1:], 5)
        assert torch.equal(mixed[0, :5], G.broadcast(w[:1])[0, :5]) and torch.equal(mixed[0, 5:], G.broadcast(w[1:])[0, 5:])
    with pytest.raises(ValueError):
        G.broadcast(torch.randn(2, 3, 32))


@pytest.mark.parametrize("kw", [dict(arch="non-skeleton"), dict(scaler="pool"), dict(n_inplace=1)])
def test_ablation_variants_run(kw):
    torch.manual_seed(3)
    cfg = ModelConfig(**SMALL, **kw)
    top = topology_for(cfg, Skeleton(["Hips"] + [f"j{i}" for i in range(1, 21)], BANDAI_PARENTS,
                                     np.ones((21, 3)), (15, 19)))
    G, D = Generator(cfg, top), Discriminator(cfg, top)
    out = G(torch.randn(2, 32))
    assert out.shape == (2, 24, 4, 64)
    D(out).sum().backward()
    if kw.get("n_inplace") == 1:
        assert G.n_latent == 2 + 4 * 2


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    return walk_dataset(tmp_path_factory.mktemp("tiny"), n_clips=6, n_frames=130, turn_step=0.3)


def test_training_smoke_run_writes_everything(tiny_dataset, tmp_path):
    tr = small_trainer(tiny_dataset, tmp_path / "run", iters=3)
    tr.run()
    run = tmp_path / "run"
    assert (run / "checkpoint.safetensors").exists() and (run / "losses.png").exists()
    lines = (run / "log.jsonl").read_text().splitlines()
    assert any('"r1"' in line for line in lines) and any('"path"' in line for line in lines)
    assert list((run / "samples").glob("sheet_*.png")) and list((run / "samples").rglob("*.bvh"))
    model = Model.load(run / "checkpoint.safetensors")
    batch = model.synthesize(model.sample_w([1, 2], truncation=0.7))
    assert batch.joints.shape == (2, 64, 21, 3) and np.isfinite(batch.joints).all()
    assert ((batch.contacts >= 0) & (batch.contacts <= 1)).all()


def test_resume_continues_exactly(tiny_dataset, tmp_path):
    torch.set_num_threads(1)
    full = small_trainer(tiny_dataset, tmp_path / "full", iters=6)
    full_logs = [full.step() for _ in range(6)]
    first = small_trainer(tiny_dataset, tmp_path / "split", iters=6)
    for _ in range(3):
        first.step()
    first.save()
    second = small_trainer(tiny_dataset, tmp_path / "split", resume=True, iters=6)
    assert second.iteration == 3
    resumed = [second.step() for _ in range(3)]
    for a, b in zip(full_logs[3:], resumed):
        for k in ("d", "g", "foot"):
            assert a[k] == pytest.approx(b[k], rel=1e-6, abs=1e-7), (k, a, b)


def test_bad_checkpoints_give_clear_errors(tiny_dataset, tmp_path):
    tr = small_trainer(tiny_dataset, tmp_path / "run", iters=1)
    path = tr.save()
    raw = path.read_bytes()
    cut = tmp_path / "cut.safetensors"
    cut.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(CheckpointError, match="cut.safetensors"):
        Model.load(cut)
    with pytest.raises(CheckpointError, match="no such"):
        Model.load(tmp_path / "missing.safetensors")
    # a dataset with another skeleton cannot resume this checkpoint
    other = tmp_path / "other"
    other.mkdir()
    for i in range(3):
        text = walk_text(n_frames=100, seed=i).replace("Toes_L", "Toe_L")
        (other / f"o{i}.bvh").write_text(text)
    prepare_dataset([str(other)], str(tmp_path / "other.npz"), workers=1, progress=False)
    with pytest.raises(CheckpointError, match="skeleton"):
        small_trainer(tmp_path / "other.npz", tmp_path / "run", resume=True)


def _with_tensor(src, dst, name, change):
    """A copy of the safetensors file ``src`` at ``dst`` with tensor ``name`` passed through ``change``."""
    from safetensors import safe_open
    from safetensors.torch import load_file, save_file

    tensors = load_file(str(src))
    with safe_open(str(src), "pt") as fh:
        header = fh.metadata()
    tensors[name] = change(tensors[name].clone())
    save_file(tensors, str(dst), metadata=header)
    return dst


def test_checkpoints_with_nan_or_inf_weights_are_refused_at_load(tiny_dataset, tmp_path):
    path = small_trainer(tiny_dataset, tmp_path / "run", iters=1).save()
    model = Model.load(path)  # the file itself loads and makes finite motion
    assert np.isfinite(model.synthesize(model.sample_w([0])).joints).all()
    weight = next(k for k in model.G.state_dict() if k.endswith("weight"))

    def one_nan(t):
        t.view(-1)[t.numel() // 2] = float("nan")
        return t

    for name, change in ((f"g_ema.{weight}", one_nan), ("g_ema.const", lambda t: t.fill_(float("-inf"))),
                         ("w_avg", lambda t: t.fill_(float("inf")))):
        bad = _with_tensor(path, tmp_path / f"bad-{name}.safetensors", name, change)
        with pytest.raises(CheckpointError) as err:
            Model.load(bad)
        msg = str(err.value)
        assert msg == f"{bad}: weight {name} contains NaN or Inf (a damaged file or a diverged run)", msg


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_process_data_parallel_smoke(tiny_dataset, tmp_path):
    env = dict(os.environ, OMP_NUM_THREADS="1", MASTER_ADDR="127.0.0.1")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node=2", f"--master_port={_free_port()}",
           "-m", "modi.cli", "train", "--data", str(tiny_dataset), "--out", str(tmp_path / "ddp"), "--iters", "2",
           "--batch", "4", "--width", "0.25", "--n-mlp", "2", "--device", "cpu", "--quiet", "--threads", "1"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-4000:]
    assert "x2" in res.stdout
    assert (tmp_path / "ddp" / "checkpoint.safetensors").exists()


def test_inference_caches_see_every_optimiser_step(tiny_dataset, tmp_path):
    """The no-grad weight caches key on parameter versions: after each optimiser step the cached
    (no-grad) generator must equal an uncached (grad-mode) forward pass."""
    tr = small_trainer(tiny_dataset, tmp_path / "run", iters=3)
    w = tr.G.broadcast(tr.G.mapping(torch.randn(2, tr.G.cfg.latent_dim)).detach())
    for _ in range(3):
        tr.step()
        with torch.no_grad():
            cached = tr.G.synthesis(w)
        assert torch.allclose(cached, tr.G.synthesis(w).detach(), atol=1e-6)


def test_generator_outputs_exact_zeros_where_the_representation_is_always_zero(tiny_dataset):
    """Channels that are constant 0 in every real motion (root feature 4, contact features 2-4)
    come out of the generator as exact zeros, so the discriminator cannot use them as a tell."""
    from modi.data.dataset import load_dataset
    from modi.motion.representation import live_feature_mask

    ds = load_dataset(tiny_dataset)
    live = live_feature_mask(ds.skeleton.num_joints)
    real = ds.normalizer.normalize(torch.as_tensor(ds.train[:8]).float())
    assert (real[:, ~torch.as_tensor(live)] == 0).all(), "the data really has them at 0"
    assert (real[:, torch.as_tensor(live)].std() > 0.1)
    torch.manual_seed(0)
    from modi.model import build_generator

    G = build_generator(ModelConfig(**SMALL), ds.skeleton)
    fake = G(torch.randn(4, 32))
    assert (fake[:, ~torch.as_tensor(live)] == 0).all() and (fake[:, torch.as_tensor(live)] != 0).all()
    with pytest.raises(ValueError, match="live_features"):
        Generator(ModelConfig(**SMALL), TOP, live_features=np.ones((5, 4), bool))


def test_discriminator_can_see_contact_probabilities(tiny_dataset, tmp_path):
    """--d-contacts prob: D reads σ(12(c - 0.5)) of the contact channels (real and fake alike); the
    other channels are untouched, training runs and the option survives a resume."""
    from modi.nn.losses import CONTACT_SHARPNESS

    tr = small_trainer(tiny_dataset, tmp_path / "run", iters=2, d_contacts="prob")
    j = tr.skeleton.num_joints
    x = tr._real_batch()
    shown = x.clone()
    shown[:, j + 1:j + 3, 0] = torch.sigmoid(CONTACT_SHARPNESS * (x[:, j + 1:j + 3, 0] - 0.5))
    with torch.no_grad():
        assert torch.allclose(tr._disc(x), tr.D(shown)) and not torch.allclose(tr.D(x), tr.D(shown))
    logs = [tr.step() for _ in range(2)]
    assert all(np.isfinite(v["d"]) for v in logs)
    tr.save()
    assert small_trainer(tiny_dataset, tmp_path / "run", resume=True, iters=3).tcfg.d_contacts == "prob"


def test_resume_can_change_the_loss_schedule_only(tiny_dataset, tmp_path):
    """Resuming keeps the saved settings unless overridden; loss-schedule overrides take effect
    (the foot loss is then weighted differently) and anything else is refused by name."""
    from modi.train.gan import apply_overrides

    tr = small_trainer(tiny_dataset, tmp_path / "run", iters=1, foot_weight=1.0)
    tr.run()
    kept = Trainer(str(tiny_dataset), str(tmp_path / "run"), None, None, resume=True, progress=False)
    assert kept.tcfg.foot_weight == 1.0 and kept.tcfg.batch == 4
    changed = Trainer(str(tiny_dataset), str(tmp_path / "run"), None, None, resume=True, progress=False,
                      overrides={"foot_weight": 0.25, "d_contacts": "prob"})
    assert changed.tcfg.foot_weight == 0.25 and changed.tcfg.d_contacts == "prob" and changed.tcfg.batch == 4
    assert changed.iteration == kept.iteration == 1
    with pytest.raises(CheckpointError, match="batch"):
        apply_overrides(kept.tcfg, {"batch": 8})


def test_resume_with_lower_learning_rates_reaches_the_optimisers(tiny_dataset, tmp_path):
    """A --g-lr/--d-lr override on resume replaces the lr that the restored Adam state carries
    (scaled for lazy regularisation as at the start), and a plain resume keeps the saved one."""
    tr = small_trainer(tiny_dataset, tmp_path / "run", iters=1)
    tr.run()
    g_ratio = tr.tcfg.g_reg_every / (tr.tcfg.g_reg_every + 1)
    d_ratio = tr.tcfg.d_reg_every / (tr.tcfg.d_reg_every + 1)
    kept = Trainer(str(tiny_dataset), str(tmp_path / "run"), None, None, resume=True, progress=False)
    assert kept.opt_g.param_groups[0]["lr"] == pytest.approx(0.002 * g_ratio)
    lower = Trainer(str(tiny_dataset), str(tmp_path / "run"), None, None, resume=True, progress=False,
                    overrides={"g_lr": 0.001, "d_lr": 0.0005})
    assert lower.opt_g.param_groups[0]["lr"] == pytest.approx(0.001 * g_ratio)
    assert lower.opt_d.param_groups[0]["lr"] == pytest.approx(0.0005 * d_ratio)
    assert lower.opt_g.state, "the Adam moments are restored, not reset"
    lower.step()
    lower.save()
    again = Trainer(str(tiny_dataset), str(tmp_path / "run"), None, None, resume=True, progress=False)
    assert again.tcfg.g_lr == 0.001 and again.opt_d.param_groups[0]["lr"] == pytest.approx(0.0005 * d_ratio)


def test_training_can_start_from_an_exported_generator(tiny_dataset, tmp_path):
    """--init-gen: a new run takes an export's generator, settings and iteration count; the fresh
    D trains alone for the warm-up (G and G_ema untouched), then G trains; it resumes like any run,
    and an encoder file or a combined --resume is refused."""
    from modi.cli import main
    from modi.io.checkpoint import export_generator

    tr = small_trainer(tiny_dataset, tmp_path / "run", iters=3, foot_weight=0.5)
    tr.run()
    export_generator(tr.save(), tmp_path / "small.safetensors")
    exported = Model.load(tmp_path / "small.safetensors").G.state_dict()
    go = Trainer(str(tiny_dataset), str(tmp_path / "more"), None, TrainConfig(iters=7), progress=False,
                 overrides={"g_lr": 0.001}, init_gen=str(tmp_path / "small.safetensors"), d_warmup=2)
    assert go.iteration == 3 and go.tcfg.g_start == 5 and go.tcfg.batch == 4
    assert go.tcfg.foot_weight == 0.5 and go.tcfg.g_lr == 0.001 and go.mcfg.width == SMALL["width"]
    assert float(go.mean_path) > 0
    for net in (go.G, go.G_ema):
        for k, v in net.state_dict().items():
            assert torch.equal(v, exported[k]), k
    d_before = [p.detach().clone() for p in go.D.parameters()]
    logs = [go.step(), go.step()]
    assert all("d" in r and "g" not in r for r in logs)
    assert all(torch.equal(v, exported[k]) for k, v in go.G.state_dict().items())
    assert any(not torch.equal(a, b) for a, b in zip(d_before, go.D.parameters()))
    assert "g" in go.step() and any(not torch.equal(v, exported[k]) for k, v in go.G.state_dict().items())
    go.save()
    again = Trainer(str(tiny_dataset), str(tmp_path / "more"), None, None, resume=True, progress=False)
    assert again.iteration == 6 and again.tcfg.g_start == 5 and again.tcfg.foot_weight == 0.5
    with pytest.raises(CheckpointError, match="cannot be combined"):
        Trainer(str(tiny_dataset), str(tmp_path / "more"), None, None, resume=True, progress=False,
                init_gen=str(tmp_path / "small.safetensors"))
    from modi.nn.encoder import build_encoder, save_encoder

    small = Model.load(tmp_path / "small.safetensors")
    save_encoder(tmp_path / "enc.safetensors", build_encoder(small), small)
    with pytest.raises(CheckpointError, match="an encoder checkpoint"):
        Trainer(str(tiny_dataset), str(tmp_path / "x"), None, None, progress=False,
                init_gen=str(tmp_path / "enc.safetensors"))
    assert main(["train", "--data", str(tiny_dataset), "--out", str(tmp_path / "cli"), "--init-gen",
                 str(tmp_path / "small.safetensors"), "--d-warmup", "1", "--iters", "5", "--device", "cpu",
                 "--quiet"]) == 0
    assert Model.load(tmp_path / "cli" / "checkpoint.safetensors").meta["iteration"] == 5


def test_output_blur_low_passes_the_motion_without_new_weights(tiny_dataset, tmp_path):
    """output_blur is a fixed Gaussian in time on G's output: the same weights give a motion with
    far less power at high frequencies, constants and the state-dict keys stay; a resume can switch it on and
    the exported model keeps it."""
    from dataclasses import replace

    from modi.io.checkpoint import export_generator

    tr = small_trainer(tiny_dataset, tmp_path / "run", iters=1)
    tr.run()
    plain = tr.G_ema
    blurred = Generator(replace(tr.mcfg, output_blur=1.5), topology_for(tr.mcfg, tr.skeleton))
    assert blurred.state_dict().keys() == plain.state_dict().keys()
    blurred.load_state_dict(plain.state_dict())
    torch.manual_seed(0)
    w = plain.mapping(torch.randn(4, plain.cfg.latent_dim))
    with torch.no_grad():
        a, b = plain.synthesis(w), blurred.synthesis(w)
    hann = torch.hann_window(a.shape[-1], periodic=False)
    high = lambda x: torch.fft.rfft((x - x.mean(-1, keepdim=True)) * hann, dim=-1)[..., 16:].abs().pow(2).sum()
    assert high(b) < 0.1 * high(a)  # above a quarter cycle per frame, the Gaussian passes < 1 %
    assert torch.allclose(a.mean(-1), b.mean(-1), atol=0.15)  # a low-pass, not a rescale
    resumed = Trainer(str(tiny_dataset), str(tmp_path / "run"), None, None, resume=True, progress=False,
                      overrides={"output_blur": 1.5, "g_lr": 0.001})
    assert resumed.G.cfg.output_blur == 1.5 and resumed.G_ema.cfg.output_blur == 1.5
    assert resumed.tcfg.g_lr == 0.001
    resumed.step()
    resumed.save()
    export_generator(tmp_path / "run" / "checkpoint.safetensors", tmp_path / "g.safetensors")
    assert Model.load(tmp_path / "g.safetensors").G.cfg.output_blur == 1.5


def test_training_sees_each_window_and_its_mirror_image(tiny_dataset, tmp_path):
    from modi.motion.mirror import mirror_representation

    ds = load_dataset(tiny_dataset)
    tr = small_trainer(tiny_dataset, tmp_path / "run", iters=1)
    assert tr.tcfg.mirror and len(tr.data) == 2 * len(ds.train)
    expect = tr.normalizer.normalize(mirror_representation(ds.train, ds.skeleton))
    np.testing.assert_allclose(tr.data[len(ds.train):].numpy(), expect, atol=1e-5)
    plain = small_trainer(tiny_dataset, tmp_path / "plain", iters=1, mirror=False)
    assert len(plain.data) == len(ds.train)
    np.testing.assert_array_equal(plain.normalizer.mean, ds.normalizer.mean)  # the dataset's own statistics


def test_runs_saved_before_mirroring_resume_without_it_unless_asked(tiny_dataset, tmp_path):
    from modi.cli import main

    assert TrainConfig.from_dict({"batch": 4}).mirror is False  # a config saved before the option
    run = tmp_path / "run"
    assert main(["train", "--data", str(tiny_dataset), "--out", str(run), "--iters", "1", "--device", "cpu",
                 "--no-mirror", "--quiet"]) == 0
    assert Trainer(str(tiny_dataset), str(run), resume=True, progress=False).tcfg.mirror is False
    again = Trainer(str(tiny_dataset), str(run), resume=True, progress=False, overrides={"mirror": True})
    assert again.tcfg.mirror and len(again.data) == 2 * len(load_dataset(tiny_dataset).train)


def test_snapshots_keep_the_ema_generator_on_a_schedule(tiny_dataset, tmp_path):
    torch.set_num_threads(1)
    tr = small_trainer(tiny_dataset, tmp_path / "run", iters=4, snapshot_every=2)
    tr.progress = False
    tr.run()
    snaps = sorted(p.name for p in (tmp_path / "run" / "snapshots").iterdir())
    assert snaps == ["generator_000002.safetensors", "generator_000004.safetensors"]
    snap = Model.load(tmp_path / "run" / "snapshots" / snaps[-1])
    full = Model.load(tmp_path / "run" / "checkpoint.safetensors")  # the same iteration's G_ema, fp32
    assert snap.meta["iteration"] == full.meta["iteration"] == 4
    w = full.sample_w([1, 2])
    ours, theirs = snap.synthesize(w).joints, full.synthesize(w).joints
    assert np.abs(ours - theirs).max() < 0.01 * np.abs(theirs).max()  # fp16 weights
