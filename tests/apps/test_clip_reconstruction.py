"""Whole-clip reconstruction (modi.apps.clips.reconstruct_clip, modi invert, modi eval-clips) on a tiny
generator and synthetic walks; the real-data check skips without ../shared/data."""
import json

import numpy as np
import pytest
import torch
from synth import SMALL

from modi.apps import clips as apps
from modi.apps.inversion import joint_speed_stats
from modi.cli import main
from modi.data.synthetic import walk_bvh, walk_dataset, walk_text
from modi.evaluation.clip_eval import parse_method, summarize, whole_clip_errors
from modi.model import Model
from modi.motion.representation import bvh_to_clip, clip_to_representation
from modi.nn.encoder import build_encoder, save_encoder
from modi.nn.generator import ModelConfig
from modi.train.gan import TrainConfig, Trainer


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """An untrained SMALL generator and an untrained encoder for it (which returns w̄), on files."""
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("recon")
    data = walk_dataset(root, n_clips=4, n_frames=100, turn_step=0.3)
    gen = Trainer(str(data), str(root / "gen"), ModelConfig(**SMALL), TrainConfig(iters=0, device="cpu"),
                  progress=False).save()
    model = Model.load(gen)
    enc = build_encoder(model)
    save_encoder(root / "enc.safetensors", enc, model)
    return {"root": root, "gen": gen, "enc_path": root / "enc.safetensors", "model": model, "enc": enc}


def walk(model, n_frames=150, seed=3):
    return bvh_to_clip(walk_bvh(n_frames=n_frames, seed=seed, turn=0.2), model.skeleton)


def test_reconstruction_covers_the_clip_and_keeps_the_input_root(tiny):
    model, enc = tiny["model"], tiny["enc"]
    clip = walk(model)
    rec = apps.reconstruct_clip(model, enc, clip, steps=1, stride=48)
    assert rec.clip.num_frames == 150 and rec.frame_error_cm.shape == (150,)
    assert np.isfinite(rec.frame_error_cm).all() and (rec.frame_error_cm >= 0).all()
    assert rec.starts == [0, 48, 86] and rec.wplus.shape == (3, model.n_latent, model.latent_dim)
    np.testing.assert_allclose(np.linalg.norm(rec.clip.quats, axis=-1), 1.0, atol=1e-6)
    np.testing.assert_array_equal(rec.clip.root_pos, clip.root_pos)  # root='input': the trajectory is the input's
    np.testing.assert_allclose(rec.frame_error_cm, apps.frame_errors_cm(rec.clip, clip, model.skeleton), atol=1e-9)
    other = apps.reconstruct_clip(model, enc, clip, steps=1, stride=48, root="model")
    assert np.abs(other.clip.root_pos - clip.root_pos).max() > 1.0  # the generator's own path
    np.testing.assert_allclose(other.clip.quats, rec.clip.quats, atol=1e-6)  # the pose does not depend on it
    # the default path of invert_clip is reconstruct_clip with the library defaults
    np.testing.assert_allclose(apps.invert_clip(model, enc, clip).quats,
                               apps.reconstruct_clip(model, enc, clip).clip.quats, atol=1e-6)
    short = apps.reconstruct_clip(model, enc, walk(model, 40), steps=1)
    assert short.clip.num_frames == 40 and short.frame_error_cm.shape == (40,) and short.starts == [0]
    with pytest.raises(ValueError, match="stride"):
        apps.reconstruct_clip(model, enc, clip, stride=0)
    with pytest.raises(ValueError, match="root"):
        apps.reconstruct_clip(model, enc, clip, root="world")


def test_refinement_steps_lower_the_error(tiny):
    """From w̄ (the untrained encoder) a few joint Adam steps must fit the walk better, and the
    error must keep falling with more of them."""
    model, enc = tiny["model"], tiny["enc"]
    clip = walk(model, 130, seed=5)
    errs = [apps.reconstruct_clip(model, enc, clip, steps=s, stride=32, ref_error=0).frame_error_cm.mean()
            for s in (0, 3, 10)]
    assert errs[1] < 0.95 * errs[0] and errs[2] < 0.9 * errs[1], errs


def test_windows_hand_over_smoothly(tiny):
    """Frames that one window covers alone are that window's output; where windows hand over, the
    velocity jumps are far smaller than those of the same windows cut hard (each frame from the
    window whose centre is nearest) and the error stays at the level of the windows'."""
    model, enc = tiny["model"], tiny["enc"]
    j, sk = model.skeleton.num_joints, model.skeleton
    clip = walk(model, 160, seed=7)
    rep = apps.to_rep(clip)
    out, w, starts, seams = apps.reconstruct_rep(model, enc, rep, steps=2, stride=32, trim=4)
    assert starts == [0, 32, 64, 96]
    outs = model.synthesize_raw(w, fast=True).double().numpy()
    quats = np.ascontiguousarray(np.moveaxis(rep[:j], -1, 0))
    per_win = apps.window_errors_cm(outs, quats, starts, sk)  # (N, 64)
    err = apps.frame_errors_cm(apps.to_clip(out, model, clip.root_pos[0]), clip, sk)
    np.testing.assert_allclose(err[:36], per_win[0, :36], atol=1e-3)  # window 1 starts at 32 + trim 4
    np.testing.assert_allclose(err[124:], per_win[3, 28:], atol=1e-3)  # window 2 ends at 128 - trim 4
    assert err.mean() <= 1.1 * per_win.mean()
    hard = out.copy()
    centre = np.array(starts) + 32
    for f in range(rep.shape[-1]):
        i = int(np.argmin(np.abs(centre - f - 0.5)))
        hard[:j, :, f] = outs[i, :j, :, f - starts[i]]
    cuts = [int(c) for c in (centre[:-1] + centre[1:]) // 2]

    def jumps(r):
        return joint_speed_stats(torch.as_tensor(r[None]), sk)[1][0].numpy()

    soft, sharp = jumps(out), jumps(hard)
    assert max(sharp[b - 2:b].max() for b in cuts) > 1.5 * max(soft[b - 2:b].max() for b in cuts)
    assert seams == [36, 60, 68, 92, 100, 124]  # where each window's trimmed tent begins and ends


def test_whole_clip_errors_rows_and_methods(tiny):
    model, enc = tiny["model"], tiny["enc"]
    clips = {"a": walk(model, 100, 1), "b": walk(model, 70, 2)}
    rows = whole_clip_errors(model, enc, clips, "steps=1,stride=48", warmup=False)
    assert [r["clip"] for r in rows] == ["a", "b"] and [r["frames"] for r in rows] == [100, 70]
    for r in rows:
        assert r["err_cm"] > 0 and r["s_per_10s"] > 0 and r["cpu_s_per_10s"] > 0 and r["p99"] > 0
        assert 0 <= r["seams_visible"] <= r["seams_above_p99"] <= r["seams"]
    old = whole_clip_errors(model, enc, clips, "windows", p99=rows[0]["p99"], warmup=False)
    assert old[0]["world_cm"] > old[0]["err_cm"]  # the old path takes the generator's root: the path drifts
    assert rows[0]["world_cm"] == pytest.approx(rows[0]["err_cm"], abs=0.05)
    s = summarize(rows)
    assert s["clips"] == 2 and s["frames"] == 170 and s["err_cm_max"] >= s["err_cm_mean"]
    for bad in ("steps", "speed=3", "windows+x"):
        with pytest.raises(ValueError):
            parse_method(bad)


def test_invert_and_eval_clips_commands(tiny, tmp_path, capsys):
    bvh = tmp_path / "walk.bvh"
    bvh.write_text(walk_text(n_frames=120, seed=4))
    common = ["--ckpt", str(tiny["gen"]), "--encoder", str(tiny["enc_path"])]
    assert main(["invert", str(bvh), "--out", str(tmp_path / "out.bvh"), "--steps", "1", *common]) == 0
    out = capsys.readouterr().out
    assert "fit:" in out and "cm mean joint error" in out and "120 frames" in out
    assert main(["eval-clips", str(bvh), "--no-data", "--json", "--method", "steps=0,stride=32,trim=0", "--method", "windows",
                 *common]) == 0
    res = json.loads(capsys.readouterr().out)
    assert [r["method"] for r in res] == ["steps=0,stride=32,trim=0", "windows"]
    assert res[0]["clips"][0]["err_cm"] == pytest.approx(res[1]["clips"][0]["err_cm"], abs=1e-3)  # same W+


def test_one_window_clips_get_the_step_budget(tiny):
    """A clip of one window is refined for default_steps(1) = 2 steps, a longer one for 6;
    encode_window is that one-window path and returns the W+ reconstruct_clip used."""
    model, enc = tiny["model"], tiny["enc"]
    assert (apps.default_steps(1), apps.default_steps(2), apps.default_steps(9)) == (2, 6, 6)
    clip = walk(model, 64)
    rep = apps.to_rep(clip)
    _, w_default, starts, _ = apps.reconstruct_rep(model, enc, rep, root="model")
    _, w_two, _, _ = apps.reconstruct_rep(model, enc, rep, steps=2, root="model")
    _, w_one, _, _ = apps.reconstruct_rep(model, enc, rep, steps=1, root="model")
    assert starts == [0]
    torch.testing.assert_close(w_default, w_two)
    assert not torch.allclose(w_default, w_one)
    w = apps.encode_window(model, enc, rep)
    assert w.shape == (model.n_latent, model.latent_dim) and w.dtype == np.float32
    np.testing.assert_allclose(w, w_two[0].numpy(), atol=1e-6)
    with pytest.raises(ValueError, match="64-frame window"):
        apps.encode_window(model, enc, rep[..., :40])
    longer = apps.to_rep(walk(model, 130))  # four windows: the same six steps on every machine
    _, w_long, starts, _ = apps.reconstruct_rep(model, enc, longer, root="model")
    _, w_six, _, _ = apps.reconstruct_rep(model, enc, longer, steps=6, root="model")
    assert len(starts) > 1
    torch.testing.assert_close(w_long, w_six)


def test_help_shows_the_library_defaults():
    from modi.cli import encoder as cli_encoder

    assert (cli_encoder.INVERT_STEPS, cli_encoder.INVERT_ONE_WINDOW_STEPS, cli_encoder.INVERT_STRIDE) == (
        apps.RECON_CLIP_STEPS, apps.RECON_ONE_WINDOW_STEPS, apps.RECON_STRIDE)
    assert (apps.default_steps(1), apps.default_steps(5)) == (apps.RECON_ONE_WINDOW_STEPS, apps.RECON_CLIP_STEPS)


def test_unseen_real_walk_reconstructs_within_bounds(bandai_dir):
    """A walk held out of training (dataset-1_walk_normal_001, test split): the default path beats the
    encoder alone and stays under 3.5 cm per frame; no seam jumps beyond the input's own or the
    data's 99th percentile (7.09 cm/frame²)."""
    import modi

    torch.set_num_threads(1)
    model = modi.load_model()
    enc = modi.load_encoder(modi.resolve_encoder(), model)
    clip = apps.load_clip(bandai_dir / "dataset-1_walk_normal_001.bvh", model)
    enc_only = apps.reconstruct_clip(model, enc, clip, steps=0).frame_error_cm.mean()
    rec = apps.reconstruct_clip(model, enc, clip)
    assert rec.frame_error_cm.mean() < min(3.5, 0.9 * enc_only)
    jumps = joint_speed_stats(torch.as_tensor(clip_to_representation(rec.clip))[None], model.skeleton)[1][0]
    own = joint_speed_stats(torch.as_tensor(clip_to_representation(clip))[None], model.skeleton)[1][0]
    for b in rec.seams:
        assert jumps[b - 2:b].max() <= max(7.09, float(own[b - 2:b].max()))
