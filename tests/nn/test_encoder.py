"""Encoder, encoder training and the §4.2 applications on a tiny generator + synthetic walks."""
import json
import re

import numpy as np
import pytest
import torch
from synth import SMALL

from modi.apps import clips as apps
from modi.apps.inversion import optimize_wplus
from modi.cli import main
from modi.data.synthetic import walk_bvh, walk_dataset, walk_text
from modi.errors import CheckpointError, SkeletonError
from modi.evaluation.encoder_eval import eval_encoder
from modi.io.bvh import read_bvh
from modi.model import Model, topology_for
from modi.motion.representation import bvh_to_clip
from modi.nn.encoder import (
    Encoder,
    EncoderConfig,
    build_encoder,
    encoder_losses,
    frame_mask,
    invert,
    load_encoder,
    parse_mask,
    sample_mask,
)
from modi.nn.generator import ModelConfig
from modi.train.encoder import EncoderTrainConfig, EncoderTrainer
from modi.train.gan import TrainConfig, Trainer


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("enc")
    data = walk_dataset(root, n_clips=6, n_frames=130, turn_step=0.3)
    tr = Trainer(str(data), str(root / "gen"), ModelConfig(**SMALL), TrainConfig(iters=0, device="cpu"), progress=False)
    gen = tr.save()
    enc_tr = small_enc_trainer(gen, data, root / "enc", iters=2)
    enc_tr.run()
    return {"root": root, "data": data, "gen": gen, "enc": root / "enc" / "encoder.safetensors",
            "model": Model.load(gen)}


def small_enc_trainer(gen, data, out, resume=False, mask="none", iters=2):
    cfg = EncoderTrainConfig(batch=4, iters=iters, ckpt_every=1000, eval_every=1000, sample_every=1000, log_every=1,
                             n_eval=4, device="cpu", minutes=None)
    return EncoderTrainer(str(gen), str(data), str(out), EncoderConfig(mask=mask), cfg, resume=resume, progress=False)


def test_encoder_shapes_gradients_and_size(setup):
    model = setup["model"]
    enc = build_encoder(model)
    x = torch.randn(3, 24, 4, 64)
    w = enc(x)
    assert w.shape == (3, model.n_latent, 32)
    assert torch.allclose(w, model.w_avg.expand_as(w))  # zero-initialised head: starts at w̄
    opt = torch.optim.Adam(enc.parameters(), lr=1e-2)
    for _ in range(2):  # the zero head passes gradient on from the second step
        loss = encoder_losses(model.G.synthesis(enc(x)), model.normalizer.normalize(x), model.normalizer,
                              model.skeleton, {"contact": 100, "root": 2, "pos": 0.1})["total"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    for name, p in enc.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all() and p.grad.abs().sum() > 0, name
    full = ModelConfig()
    sk = model.skeleton
    big = Encoder(full, topology_for(full, sk), 14, torch.zeros(512))
    assert sum(p.numel() for p in big.parameters()) < 8.5e6


def test_masks_hide_the_masked_frames(setup):
    assert parse_mask("prefix:20") == ("prefix", 20, 20)
    assert parse_mask("inbetween:8-12") == ("inbetween", 8, 12)
    for bad in ("prefix", "prefix:0", "inbetween:40", "suffix:3"):
        with pytest.raises(ValueError):
            parse_mask(bad)
    m = frame_mask("inbetween", torch.tensor([2, 5]), 16)
    assert m.shape == (2, 16) and m[0].sum() == 4 and m[1, :5].all() and m[1, 11:].all() and not m[1, 5:11].any()
    enc = build_encoder(setup["model"])
    with torch.no_grad():
        for p in enc.parameters():
            p.add_(0.05 * torch.randn_like(p))
    x = torch.randn(2, 24, 4, 64)
    y = x.clone()
    y[..., 20:] = torch.randn_like(y[..., 20:])
    mask = frame_mask("prefix", 20, 64).expand(2, -1)
    assert torch.allclose(enc(x, mask), enc(y, mask), atol=1e-6)
    assert not torch.allclose(enc(x), enc(y), atol=1e-4)


def test_training_resume_continues_exactly(setup, tmp_path):
    full = small_enc_trainer(setup["gen"], setup["data"], tmp_path / "full", iters=4)
    logs = [full.step() for _ in range(4)]
    first = small_enc_trainer(setup["gen"], setup["data"], tmp_path / "split", iters=4)
    first.step(), first.step()
    first.save()
    second = small_enc_trainer(setup["gen"], setup["data"], tmp_path / "split", resume=True, iters=4)
    assert second.iteration == 2
    for a in logs[2:]:
        b = second.step()
        for k in ("total", "rec", "pos", "contact"):
            assert a[k] == pytest.approx(b[k], rel=1e-5, abs=1e-6), (k, a, b)


def test_smoke_run_files_and_masked_training(setup, tmp_path):
    run = setup["root"] / "enc"
    assert (run / "checkpoint.safetensors").exists() and (run / "losses.png").exists()
    assert list((run / "samples").glob("sheet_*.png"))
    rows = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    assert any(r.get("kind") == "eval" and np.isfinite(r["test_mpjpe_cm"]) for r in rows)
    for mask in ("prefix:20", "inbetween:6-10"):
        tr = small_enc_trainer(setup["gen"], setup["data"], tmp_path / mask.replace(":", "_"), mask=mask, iters=2)
        for _ in range(2):
            logs = tr.step()
        assert all(np.isfinite(v) for v in logs.values())
        tr.save()
        enc = load_encoder(tmp_path / mask.replace(":", "_") / "encoder.safetensors", setup["model"])
        assert enc.cfg.mask == mask


def test_one_encoder_for_inversion_and_a_masked_task(setup, tmp_path):
    """--unmasked P: a share P of the training windows is shown whole; the encoder remembers it,
    its evaluation reports the whole-window error too, and nonsense shares are refused."""
    g = torch.Generator().manual_seed(0)
    m = sample_mask("prefix:8-40", 4000, 64, g, unmasked=0.3)
    whole = m.all(dim=1).float().mean()
    assert 0.27 < float(whole) < 0.33 and (m[~m.all(dim=1)].sum(1) <= 40).all()
    assert sample_mask("prefix:8-40", 50, 64, torch.Generator().manual_seed(1)).all(dim=1).sum() == 0
    out = tmp_path / "mixed"
    cfg = EncoderTrainConfig(batch=4, iters=2, ckpt_every=1000, eval_every=1000, sample_every=1000, log_every=1,
                             n_eval=4, device="cpu", minutes=None)
    tr = EncoderTrainer(str(setup["gen"]), str(setup["data"]), str(out), EncoderConfig(mask="prefix:8-40", unmasked=0.5),
                        cfg, progress=False)
    tr.step()
    ev = tr.evaluate()
    assert np.isfinite(ev["test_mpjpe_cm"]) and np.isfinite(ev["test_mpjpe_cm_whole"])
    assert ev["test_mpjpe_cm"] != ev["test_mpjpe_cm_whole"]
    tr.save()
    enc = load_encoder(out / "encoder.safetensors", setup["model"])
    assert enc.cfg.unmasked == 0.5 and apps._sees_masks(enc)
    for mask, share, msg in (("none", 0.5, "needs a mask"), ("prefix:8-40", 1.0, r"\[0, 1\)")):
        with pytest.raises(ValueError, match=msg):
            EncoderTrainer(str(setup["gen"]), str(setup["data"]), str(tmp_path / "bad"),
                           EncoderConfig(mask=mask, unmasked=share), cfg, progress=False)
    argv = ["train-encoder", "--ckpt", setup["gen"], "--data", setup["data"], "--out", tmp_path / "cli",
            "--unmasked", 0.5, "--iters", 1, "--minutes", 0, "--quiet"]
    assert main([str(a) for a in argv]) == 2  # no --mask: one clear line, no traceback


def test_mismatched_generator_is_refused(setup, tmp_path):
    tr = Trainer(str(setup["data"]), str(tmp_path / "g2"), ModelConfig(**SMALL), TrainConfig(iters=0, device="cpu",
                                                                                              seed=7), progress=False)
    other = Model.load(tr.save())
    with pytest.raises(CheckpointError, match="trained against generator"):
        load_encoder(setup["enc"], other)
    with pytest.raises(CheckpointError, match="not an encoder"):
        load_encoder(setup["gen"], setup["model"])
    from modi.io.checkpoint import export_generator

    export_generator(setup["gen"], tmp_path / "fp16.safetensors")  # same weights, another file: accepted
    assert load_encoder(setup["enc"], Model.load(tmp_path / "fp16.safetensors")).n_latent == 14
    # ... but its weights may start the training of an encoder for the other generator
    cfg = EncoderTrainConfig(batch=4, iters=1, ckpt_every=1000, eval_every=1000, sample_every=1000, log_every=1,
                             n_eval=4, device="cpu", minutes=None)
    tr2 = EncoderTrainer(other, str(setup["data"]), str(tmp_path / "enc2"), EncoderConfig(), cfg, progress=False,
                         init=str(setup["enc"]))
    start = load_encoder(setup["enc"], setup["model"])
    for (name, a), (_, b) in zip(start.state_dict().items(), tr2.enc.state_dict().items()):
        assert torch.equal(a, b), name
    tr2.run()
    assert load_encoder(tmp_path / "enc2" / "encoder.safetensors", other).n_latent == 14  # now it belongs to `other`



def test_init_widens_the_head_keeping_the_backbone(setup, tmp_path, capsys):
    out = tmp_path / "wide"
    assert main(["train-encoder", "--ckpt", str(setup["gen"]), "--data", str(setup["data"]), "--out", str(out),
                 "--init", str(setup["enc"]), "--reduce", "24", "--hidden", "64", "--iters", "1", "--minutes", "0",
                 "--batch", "4", "--device", "cpu", "--quiet"]) == 0
    assert "freshly initialised (absent there or of another shape): head_weight, reduce, reduce_act, trunk" in capsys.readouterr().out
    start, wide = load_encoder(setup["enc"], setup["model"]), load_encoder(out / "encoder.safetensors", setup["model"])
    assert (wide.cfg.reduce, wide.cfg.hidden) == (24, 64) and wide.head_weight.shape[-1] == 64
    assert start.cfg.hidden != 64
    from modi.train.encoder import init_from

    fresh = build_encoder(setup["model"], EncoderConfig(reduce=24, hidden=64))
    report = init_from(fresh, setup["enc"], setup["model"])
    assert sorted({k.split(".")[0] for k in report["fresh"]}) == ["head_weight", "reduce", "reduce_act", "trunk"]
    src = start.state_dict()
    for name in report["copied"]:   # the backbone and the per-slot biases carry over exactly
        assert torch.equal(fresh.state_dict()[name], src[name]), name
    assert any(n.startswith("backbone.") for n in report["copied"]) and "head_bias" in report["copied"]
    # finer levels join the trunk at zero: an encoder started from a plain one computes the same W+
    fine = build_encoder(setup["model"], EncoderConfig(fine=2))
    report = init_from(fine, setup["enc"], setup["model"])
    assert fine.fine_levels == [2, 3] and all(k.startswith("fine_") for k in report["fresh"])
    from modi.data.dataset import load_dataset

    raw = torch.as_tensor(load_dataset(setup["data"]).train[:3])
    np.testing.assert_allclose(invert(setup["model"], raw, fine).numpy(), invert(setup["model"], raw, start).numpy(),
                               atol=1e-6)
    fine.requires_grad_(True)
    out = fine(torch.randn(2, raw.shape[1], raw.shape[2], 64))
    out.square().sum().backward()
    assert fine.fine_trunk.weight.grad.abs().sum() > 0   # the zero weights learn
    with pytest.raises(ValueError, match="fine levels must lie in 0..3"):
        build_encoder(setup["model"], EncoderConfig(fine=4))
    with pytest.raises(CheckpointError, match="no encoder weight fits"):
        small = Model.load(Trainer(str(setup["data"]), str(tmp_path / "g3"), ModelConfig(width=0.125, latent_dim=16,
                                   n_mlp=1), TrainConfig(iters=0, device="cpu"), progress=False).save())
        init_from(build_encoder(small), setup["enc"], small)


def test_removed_config_keys_load_at_their_old_defaults_and_refuse_otherwise(setup, tmp_path):
    from safetensors import safe_open
    from safetensors.torch import load_file, save_file

    tensors = load_file(str(setup["enc"]))
    with safe_open(str(setup["enc"]), "pt") as f:
        header = f.metadata()

    def with_config(name, **keys):
        meta = json.loads(header["meta"])
        meta["encoder"].update(keys)
        path = tmp_path / f"{name}.safetensors"
        save_file(tensors, str(path), metadata={**header, "meta": json.dumps(meta)})
        return path

    model = setup["model"]
    old = load_encoder(with_config("old", slot_rank=0, passes=1), model)   # e.g. the shipped asset
    assert not {"slot_rank", "passes"} & set(old.meta["encoder"])
    x = torch.randn(2, 24, 4, 64)
    assert torch.equal(old(x), load_encoder(setup["enc"], model)(x))
    for key in ("slot_rank", "passes"):
        path = with_config(key, **{key: 2})
        with pytest.raises(CheckpointError, match=f"^{re.escape(str(path))}: .*no longer supported") as err:
            load_encoder(path, model)
        assert "\n" not in str(err.value)


def _rewrite(src, dst, change_tensors=None, change_meta=None):
    """A copy of the encoder file ``src`` at ``dst``, its tensors and / or its metadata changed."""
    from safetensors import safe_open
    from safetensors.torch import load_file, save_file

    tensors = load_file(str(src))
    with safe_open(str(src), "pt") as fh:
        header = fh.metadata()
    meta = json.loads(header["meta"])
    if change_tensors:
        change_tensors(tensors)
    if change_meta:
        change_meta(meta)
    save_file(tensors, str(dst), metadata={**header, "meta": json.dumps(meta)})
    return dst


def test_bad_encoder_files_give_one_clear_line(setup, tmp_path):
    model, src = setup["model"], setup["enc"]
    key = "enc.head_weight"

    def nan(t):
        t[key] = t[key].clone()
        t[key].view(-1)[0] = float("nan")

    def put(k, v):
        return lambda meta: meta["encoder"].__setitem__(k, v)

    cases = {
        "nan": ({"change_tensors": nan}, f"weight {key} contains NaN or Inf"),
        "inf_w_avg": ({"change_tensors": lambda t: t["enc.w_avg"].fill_(float("inf"))},
                      "weight enc.w_avg contains NaN or Inf"),
        "int_weight": ({"change_tensors": lambda t: t.__setitem__(key, t[key].to(torch.int32))},
                       f"{key} has dtype int32, expected a floating-point type"),
        "shape": ({"change_tensors": lambda t: t.__setitem__("enc.trunk.bias", t["enc.trunk.bias"][:-1])},
                  "enc.trunk.bias has shape"),
        "missing": ({"change_tensors": lambda t: t.pop("enc.trunk.weight")}, "enc.trunk.weight is missing"),
        "missing_head": ({"change_tensors": lambda t: t.pop(key)}, f"{key} is missing"),
        "huge_hidden": ({"change_meta": put("hidden", 10 ** 12)},
                        "does not fit encoder config hidden 1000000000000"),
        "text_reduce": ({"change_meta": put("reduce", "48")}, "config reduce must be an integer >= 1, got '48'"),
        "level": ({"change_meta": put("level", 9)}, "encoder level 9 with 0 finer levels does not fit"),
        "mask": ({"change_meta": put("mask", "sideways:3")}, "config mask must be none, prefix:N"),
        "unmasked": ({"change_meta": put("unmasked", 1.5)}, "config unmasked must be a number in [0, 1)"),
    }
    for name, (change, words) in cases.items():
        path = _rewrite(src, tmp_path / f"{name}.safetensors", **change)
        with pytest.raises(CheckpointError) as err:
            load_encoder(path, model)
        msg = str(err.value)
        assert msg.startswith(f"{path}: ") and words in msg and "\n" not in msg, (name, msg)
    path = _rewrite(src, tmp_path / "not_a_dict.safetensors", change_meta=lambda meta: meta.update(encoder=7))
    with pytest.raises(CheckpointError, match="'encoder' must be a JSON object, got 7$"):
        load_encoder(path, model)


def _cli(setup, *argv):
    return main([*map(str, argv), "--ckpt", str(setup["gen"]), "--encoder", str(setup["enc"])])


def test_applications_end_to_end(setup, tmp_path):
    a, b = tmp_path / "a.bvh", tmp_path / "b.bvh"
    a.write_text(walk_text(n_frames=96, seed=1))
    b.write_text(walk_text(n_frames=96, seed=2, turn=0.5))
    runs = {"invert": ["invert", a], "opt": ["invert", a, "--optimize", "3"],
            "refine": ["invert", a, "--optimize", "3", "--from-encoder"],
            "complete": ["complete", a, "--prefix", 20],
            "inbetween": ["inbetween", a, "--keep", 10], "fuse": ["fuse", a, b, "--cut", 40],
            "denoise": ["denoise", a, "--sigma", 0.1, "--input-out", tmp_path / "noisy.bvh"],
            "edit": ["edit-spatial", a, "--joint", "UpperArm_R", "--frames", "30:60", "--png", tmp_path / "e.png"]}
    for name, argv in runs.items():
        out = tmp_path / f"{name}.bvh"
        assert _cli(setup, *argv, "--out", out) == 0, name
        data = read_bvh(out)
        assert data.num_frames == 96 and np.isfinite(data.motion).all(), name
    assert (tmp_path / "noisy.bvh").exists() and (tmp_path / "e.png").exists()
    model = setup["model"]
    enc = load_encoder(setup["enc"], model)
    clip = apps.load_clip(a, model)
    out = apps.complete(model, enc, clip, 20)
    np.testing.assert_allclose(out.quats[:20], clip.quats[:20], atol=1e-6)
    np.testing.assert_allclose(out.root_pos[:20], clip.root_pos[:20], atol=1e-6)
    out = apps.inbetween(model, enc, clip, 10)
    for sl in (slice(0, 10), slice(86, 96)):
        np.testing.assert_allclose(np.abs((out.quats[sl] * clip.quats[sl]).sum(-1)), 1.0, atol=1e-6)
        np.testing.assert_allclose(out.root_pos[sl], clip.root_pos[sl], atol=1e-4)


def test_long_clip_high_frame_rate_and_foreign_skeleton(setup, tmp_path):
    model = setup["model"]
    enc = load_encoder(setup["enc"], model)
    long = tmp_path / "long.bvh"
    long.write_text(walk_text(n_frames=200, seed=3, turn=0.2))
    clip = apps.load_clip(long, model)
    for out in (apps.invert_clip(model, enc, clip), apps.complete(model, enc, clip, 30),
                apps.inbetween(model, enc, clip, 12), apps.complete(model, enc, clip, 30, frames=260)):
        assert out.num_frames in (200, 260) and np.isfinite(out.quats).all() and np.isfinite(out.root_pos).all()
    fast = tmp_path / "fast.bvh"
    fast.write_text(walk_text(n_frames=240, fps=120.0, seed=4))
    assert _cli(setup, "invert", fast, "--out", tmp_path / "fast_out.bvh") == 0
    data = read_bvh(tmp_path / "fast_out.bvh")
    assert data.num_frames == 60 and abs(data.fps - 30.0) < 1e-6
    short = tmp_path / "short.bvh"
    short.write_text(walk_text(n_frames=40, seed=5))
    assert _cli(setup, "complete", short, "--prefix", 10, "--out", tmp_path / "short_out.bvh") == 0
    assert read_bvh(tmp_path / "short_out.bvh").num_frames == 40
    foreign = tmp_path / "foreign.bvh"
    foreign.write_text(walk_text(n_frames=80).replace("LowerArm_L", "ForeArm_L").replace("Toes_R", "ToeBase_R"))
    with pytest.raises(SkeletonError, match="LowerArm_L.*Toes_R"):
        apps.load_clip(foreign, model)
    assert _cli(setup, "invert", foreign, "--out", tmp_path / "x.bvh") == 2


def test_window_blending_is_exact_for_a_perfect_generator(setup, monkeypatch):
    """With G(I(x)) = x, the windowed projection of a long clip and prefix completion return the input."""
    model = setup["model"]
    monkeypatch.setattr(apps, "_generate", lambda model, enc, w, masks=None, *a: np.asarray(w, np.float64))
    clip = bvh_to_clip(walk_bvh(n_frames=170, seed=6, turn=0.3), model.skeleton)
    rep = apps.to_rep(clip)
    out = apps.project(model, None, rep)
    np.testing.assert_allclose(np.abs((out[:21] * rep[:21]).sum(1)), 1.0, atol=1e-9)
    np.testing.assert_allclose(out[21:], rep[21:], atol=1e-9)
    wins = np.load(setup["data"])["train"][:4].astype(np.float64)
    masked = build_encoder(model, EncoderConfig(mask="prefix:8-40"))  # read one way only: masked
    np.testing.assert_allclose(apps.complete_windows(model, masked, wins, 20), wins, atol=1e-9)


def test_prefix_seam_is_c1_continuous(setup, monkeypatch):
    """A generator that gets the pose wrong by a constant rotation / height: after the seam
    correction the frames after the cut continue the prefix without a velocity jump."""
    from modi.apps.inversion import joint_speed_stats
    from modi.motion.rotations import quat_mul

    model = setup["model"]
    j = model.skeleton.num_joints
    tilt = np.array([np.cos(0.1), np.sin(0.1), 0.0, 0.0])  # ~11 degrees on every joint

    def wrong(model, enc, w, masks=None, *a):
        w = np.asarray(w, np.float64).copy()
        q = np.moveaxis(w[:, :j], 2, -1)
        w[:, :j] = np.moveaxis(quat_mul(np.broadcast_to(tilt, q.shape).copy(), q), -1, 2)
        w[:, j, 1] += 5.0
        return w

    monkeypatch.setattr(apps, "_generate", wrong)
    wins = np.load(setup["data"])["train"][:6].astype(np.float64)
    out = apps.complete_windows(model, build_encoder(model, EncoderConfig(mask="prefix:8-40")), wins, 24)
    np.testing.assert_allclose(out[..., :24], wins[..., :24])
    _, jump_in = joint_speed_stats(torch.as_tensor(wins), model.skeleton)
    _, jump_out = joint_speed_stats(torch.as_tensor(out), model.skeleton)
    assert ((jump_out[:, 22:24] - jump_in[:, 22:24]).abs() < 1.0).all()  # cm/frame², the cut adds ~nothing
    naive = np.concatenate([wins[..., :24], wrong(None, None, wins)[..., 24:]], -1)
    _, jump_naive = joint_speed_stats(torch.as_tensor(naive), model.skeleton)
    assert ((jump_naive[:, 22:24] - jump_in[:, 22:24]).abs().amax(-1) > 5.0).all()  # what it corrects
    np.testing.assert_allclose(out[..., 40:], wrong(None, None, wins)[..., 40:], atol=1e-9)  # blend over


def test_unmasked_encoder_keeps_the_smoother_of_two_readings(setup, monkeypatch):
    """An encoder trained without masks reads a prefix window masked and with the last pose held;
    prediction keeps, per window, the reading that joins the prefix more smoothly."""
    from modi.apps.inversion import joint_speed_stats

    model = setup["model"]
    j = model.skeleton.num_joints
    wins = np.load(setup["data"])["train"][:4].astype(np.float64)
    enc = load_encoder(setup["enc"], model)
    assert len(apps._candidates(model, enc, wins, np.ones((4, 64)))) == 2
    assert len(apps._candidates(model, build_encoder(model, EncoderConfig(mask="prefix:8-40")), wins,
                                np.ones((4, 64)))) == 1

    def reading(model, enc, w, masks=None, *a):
        """Masked windows 0, 2 come back with a jolt (every joint flips 90 degrees from frame 30 on),
        masked 1, 3 and all whole readings as given (held windows 0, 2: calm; 1, 3: see below)."""
        w = np.asarray(w, np.float64).copy()
        bad = [i for i in ([0, 2] if masks is not None else [1, 3]) if i < len(w)]
        jolt = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])
        q = np.moveaxis(w[bad, :j, :, 30:], 2, -1)
        w[bad, :j, :, 30:] = np.moveaxis(apps.quat_mul(np.broadcast_to(jolt, q.shape).copy(), q), -1, 2)
        return w

    monkeypatch.setattr(apps, "_generate", reading)
    out = apps.complete_windows(model, enc, wins, 24)
    held = np.stack([apps.pad_rep(w[..., :24], j, 64) for w in wins])
    np.testing.assert_allclose(out[[0, 2]], held[[0, 2]], atol=1e-9)   # the whole (held) reading
    np.testing.assert_allclose(out[[1, 3]], wins[[1, 3]], atol=1e-9)   # the masked reading
    clip = bvh_to_clip(walk_bvh(n_frames=90, seed=3), model.skeleton)
    done = apps.complete(model, enc, clip, 24)  # the same choice window by window
    monkeypatch.setattr(apps, "_sees_masks", lambda enc: True)  # the masked reading alone
    jolted = apps.complete(model, enc, clip, 24)
    jump = [float(joint_speed_stats(torch.as_tensor(apps.to_rep(c)[None]), model.skeleton)[1][0, 20:].max())
            for c in (done, jolted)]
    assert jump[0] < 10.0 < jump[1], jump


def test_prediction_never_keeps_a_windows_last_frames(setup, monkeypatch):
    """A generated window's last EDGE frames drift (zero padding); a long completion is built
    from the other frames of each window only, the last window included."""
    from modi.apps.inversion import joint_speed_stats

    model = setup["model"]
    j = model.skeleton.num_joints
    flip = np.array([0.0, 1.0, 0.0, 0.0])  # 180 degrees about x: a jolt no seam correction hides

    def drifting(model, enc, w, masks=None, *a):
        w = np.asarray(w, np.float64).copy()
        q = np.moveaxis(w[:, :j, :, -apps.EDGE:], 2, -1)
        w[:, :j, :, -apps.EDGE:] = np.moveaxis(apps.quat_mul(np.broadcast_to(flip, q.shape).copy(), q), -1, 2)
        return w

    monkeypatch.setattr(apps, "_generate", drifting)
    enc = load_encoder(setup["enc"], model)
    clip = bvh_to_clip(walk_bvh(n_frames=200, seed=4), model.skeleton)
    _, jump_in = joint_speed_stats(torch.as_tensor(apps.to_rep(clip)[None]), model.skeleton)
    for prefix, frames in ((30, None), (60, 171), (20, 64)):
        out = apps.complete(model, enc, clip, prefix, frames)
        _, jump = joint_speed_stats(torch.as_tensor(apps.to_rep(out)[None]), model.skeleton)
        assert float(jump.max()) < float(jump_in.max()) + 5.0, (prefix, frames)


def test_optimisation_batched_equals_single_and_eval(setup):
    model = setup["model"]
    ds_raw = np.load(setup["data"])["train"][:3]
    torch.manual_seed(0)
    both = optimize_wplus(model, torch.as_tensor(ds_raw), steps=4, batch=3)
    one = optimize_wplus(model, torch.as_tensor(ds_raw[1:2]), steps=4, batch=1)
    assert (both[1:2] - one).abs().max() < 0.02 < (both[0] - both[1]).abs().max()  # batching changes nothing
    from modi.data.dataset import load_dataset

    enc = load_encoder(setup["enc"], model)
    res = eval_encoder(model, enc, load_dataset(setup["data"]), n=4, steps=(2, 3), progress=False,
                       official_steps=(2,))
    for k in ("mpjpe_cm_encoder", "mpjpe_cm_opt2", "mpjpe_cm_opt3", "ms_per_clip_encoder", "ms_per_clip_opt3",
              "mpjpe_cm_opt2_official", "ms_per_clip_opt2_official",
              "rot_deg_encoder", "mpjpe_global_cm_encoder", "cut_jump_cm_max", "data_jump_cm_p99"):
        assert np.isfinite(res[k]), k
    assert invert(model, torch.as_tensor(ds_raw), enc).shape == (3, model.n_latent, 32)


def test_half_precision_encoder_export_loads_and_agrees(setup, tmp_path):
    from modi.io.checkpoint import export_generator

    small = tmp_path / "enc16.safetensors"
    export_generator(setup["enc"], small)
    assert small.stat().st_size < setup["enc"].stat().st_size * 0.6
    full, half = load_encoder(setup["enc"], setup["model"]), load_encoder(small, setup["model"])
    for (name, a), (_, b) in zip(full.state_dict().items(), half.state_dict().items()):
        assert torch.allclose(a.float(), b.float(), atol=2e-3, rtol=2e-3), name


def test_refinement_from_a_near_code_keeps_the_trajectory(setup):
    """refine_wplus from a perturbed W+ of a reachable target (G's own motion) lowers both errors,
    and its global-position term changes the fit (it is no no-op) towards a smaller global error."""
    from modi.apps.inversion import pose_errors, refine_wplus

    model = setup["model"]
    torch.manual_seed(3)
    w_true = model.broadcast(model.sample_w(range(4))) + 0.3 * torch.randn(4, model.n_latent, 32)
    target = model.synthesize_raw(w_true).cpu()
    start = w_true + 0.6 * torch.randn_like(w_true)

    def errors(w):
        e = pose_errors(model.synthesize_raw(w).cpu(), target, model.skeleton)
        return float(e["mpjpe_cm"].mean()), float(e["mpjpe_global_cm"].mean())

    before = errors(start)
    refined = refine_wplus(model, target, start, 30, batch=4)
    local_only = optimize_wplus(model, target, steps=30, lr=0.03, init=start, batch=4)
    after, without = errors(refined), errors(local_only)
    assert after[0] < before[0] and after[1] < before[1], (before, after)
    assert (refined - local_only).abs().max() > 1e-4
    assert after[1] <= without[1], (after, without)
