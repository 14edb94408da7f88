from pathlib import Path

import numpy as np
import pytest
import torch

from modi.apps.endless import KEPT, LIVELINESS, LIVELINESS_RANGE, STEP, MotionStream, liveliness, seam_jumps
from modi.apps.inversion import joint_speed_stats
from modi.cli import main
from modi.io.bvh import read_bvh
from modi.model import Model


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """(checkpoint, encoder file) of a tiny generator and an encoder trained 2 steps against it."""
    from synth import small_trainer, walk_dataset

    from modi.nn.encoder import EncoderConfig
    from modi.train.encoder import EncoderTrainConfig, EncoderTrainer

    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("endless")
    data = walk_dataset(root, n_clips=4, n_frames=100, prefix="w")
    tr = small_trainer(data, root / "run", iters=2)
    for _ in range(2):
        tr.step()
    ckpt = tr.save()
    cfg = EncoderTrainConfig(batch=4, iters=2, ckpt_every=1000, eval_every=1000, sample_every=1000, log_every=1,
                             n_eval=4, device="cpu", minutes=None)
    enc = EncoderTrainer(str(ckpt), str(data), str(root / "enc"), EncoderConfig(), cfg, progress=False)
    for _ in range(2):
        enc.step()
    enc.save()
    return ckpt, root / "enc" / "encoder.safetensors"


@pytest.fixture(scope="module")
def model_and_encoder(tiny):
    from modi.nn.encoder import load_encoder

    model = Model.load(tiny[0])
    return model, load_encoder(tiny[1], model)


def test_a_stream_keeps_its_window_and_grows_by_steps(model_and_encoder):
    model, enc = model_and_encoder
    w = model.sample_w([3, 4])
    stream = MotionStream.from_w(model, enc, w)
    assert stream.n_frames == KEPT
    stream.extend_to(KEPT + 2 * STEP)
    raw = stream.raw
    assert raw.shape[-1] == stream.n_frames == KEPT + 2 * STEP and stream.seams == [KEPT, KEPT + STEP]
    np.testing.assert_allclose(raw[..., :KEPT], model.synthesize_raw(w).double().numpy()[..., :KEPT], atol=1e-6)
    np.testing.assert_array_equal(stream.tail(40), raw[..., -40:])
    assert np.isfinite(raw).all()


def test_seams_join_like_the_frames_inside_a_window(model_and_encoder):
    """The continuation is offset so pose and velocity carry on: the velocity jump at a seam is of
    the size of the generator's own frame-to-frame jumps, not a cut (a cut measures ~10x larger)."""
    model, enc = model_and_encoder
    stream = MotionStream.from_w(model, enc, model.sample_w(list(range(4))))
    stream.extend_to(KEPT + 3 * STEP)
    seams = seam_jumps(model, stream.raw, stream.seams)
    _, inside = joint_speed_stats(torch.as_tensor(stream.raw[..., :KEPT]), model.skeleton)
    assert seams.shape == (4, 3)
    assert seams.max() <= 3 * float(inside.max())
    # against an unjoined cut: the next window generated from scratch
    cut = np.concatenate([stream.raw[..., :KEPT], model.synthesize_raw(model.sample_w([9, 10, 11, 12])).numpy()],
                         axis=-1)
    assert seam_jumps(model, cut, [KEPT]).mean() > 2 * seams.mean()


def test_liveliness_holds_speed():
    target = np.array([5.0, 5.0, 5.0])
    a = liveliness(target, np.array([5.0, 2.0, 20.0]))
    assert a[0] == pytest.approx(LIVELINESS)
    assert a[1] == LIVELINESS_RANGE[1] and a[2] == LIVELINESS_RANGE[0]   # slowed: pushed harder; sped up: not


def test_generate_seconds_writes_long_bvh(tiny, tmp_path, capsys):
    ckpt, enc = tiny
    assert main(["generate", "--ckpt", str(ckpt), "--encoder", str(enc), "--n", "2", "--seconds", "4",
                 "--out", str(tmp_path), "--quiet"]) == 0
    files = sorted(tmp_path.glob("*.bvh"))
    assert len(files) == 2 and read_bvh(files[0]).num_frames == 120
    npz = np.load(tmp_path / "motions.npz")
    assert npz["joints"].shape[:2] == (2, 120)
    hips = npz["joints"][0, :, 0]
    step = np.linalg.norm(np.diff(hips, axis=0), axis=-1)
    assert step[KEPT - 1:].max() < 4 * step[:KEPT - 1].max() + 1e-3  # the trajectory carries on, no jump
    assert main(["generate", "--ckpt", str(ckpt), "--seconds", "0", "--out", str(tmp_path / "x")]) == 2
    assert "--seconds" in capsys.readouterr().err


def test_feet_in_streams_compares_generated_planted_and_offline_feet():
    """modi.evaluation.endless_eval.feet_in_streams on the shipped model: the three variants are
    measured over the same hand-overs, and planting cuts the skate of the feet in contact."""
    from modi import load_model
    from modi.evaluation.endless_eval import feet_in_streams
    from modi.nn.encoder import load_encoder

    torch.set_num_threads(1)
    model = load_model()
    encoder = load_encoder(Path(__file__).parents[2] / "assets" / "encoder.safetensors", model)
    out = feet_in_streams(model, encoder, p99=7.0, n=6, windows=3, batch=3)
    assert {"generated", "planted", "offline"} <= out.keys()
    assert all(out[k]["seams"] == 6 * 3 for k in ("generated", "planted", "offline"))
    assert out["planted"]["contact_skate_cm_s_mean"] < 0.5 * out["generated"]["contact_skate_cm_s_mean"]
    assert out["offline"]["contact_skate_cm_s_mean"] < 0.5 * out["generated"]["contact_skate_cm_s_mean"]
