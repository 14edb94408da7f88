import json

import numpy as np
import pytest

from modi.cli import main
from modi.io.bvh import read_bvh
from modi.model import Model
from modi.nn.generator import ModelConfig


@pytest.fixture(scope="module")
def tiny_ckpt(tmp_path_factory):
    from synth import small_trainer, walk_dataset

    root = tmp_path_factory.mktemp("gen")
    tr = small_trainer(walk_dataset(root, n_clips=4, n_frames=100, prefix="w"), root / "run", iters=1)
    tr.step()
    return tr.save()


def test_generate_is_deterministic_and_writes_bvh_npz_png(tiny_ckpt, tmp_path):
    for out in ("a", "b"):
        assert main(["generate", "--ckpt", str(tiny_ckpt), "--n", "3", "--seed", "7", "--truncation", "0.7",
                     "--out", str(tmp_path / out)]) == 0
    a, b = np.load(tmp_path / "a" / "motions.npz"), np.load(tmp_path / "b" / "motions.npz")
    np.testing.assert_array_equal(a["joints"], b["joints"])
    files = sorted((tmp_path / "a").glob("*.bvh"))
    assert len(files) == 3 and (tmp_path / "a" / "contact_sheet.png").stat().st_size > 1000
    data = read_bvh(files[0])
    assert data.num_frames == 64 and data.fps == pytest.approx(30.0)


def test_feet_are_cleaned_by_default(tiny_ckpt, tmp_path):
    """modi generate plants the feet unless --no-clean-feet: its joints are clean_batch of the raw ones."""
    from modi import clean_batch

    for flag, out in (([], "on"), (["--clean-feet"], "asked"), (["--no-clean-feet"], "off")):
        assert main(["generate", "--ckpt", str(tiny_ckpt), "--n", "2", *flag, "--out", str(tmp_path / out)]) == 0
        assert len(list((tmp_path / out).glob("*.bvh"))) == 2
    on, asked, off = (np.load(tmp_path / d / "motions.npz")["joints"] for d in ("on", "asked", "off"))
    model = Model.load(tiny_ckpt)
    raw = model.synthesize(model.sample_w(np.load(tmp_path / "on" / "motions.npz")["seeds"].tolist()))
    np.testing.assert_allclose(off, raw.joints, atol=1e-6)
    np.testing.assert_allclose(on, clean_batch(model, raw).joints, atol=1e-6)
    np.testing.assert_array_equal(on, asked)
    assert np.abs(on - off).max() > 1e-4


def test_export_half_precision_loads(tiny_ckpt, tmp_path):
    out = tmp_path / "small.safetensors"
    assert main(["export", "--ckpt", str(tiny_ckpt), "--out", str(out)]) == 0
    assert out.stat().st_size < tiny_ckpt.stat().st_size / 3
    full, small = Model.load(tiny_ckpt), Model.load(out)
    a = full.synthesize(full.sample_w([1]))
    b = small.synthesize(small.sample_w([1]))
    assert np.abs(a.joints - b.joints).max() < 0.05  # metres; fp16 weights


def test_bench_json_keys(capsys):
    from modi.evaluation.bench import run_model_bench

    res = run_model_bench(quick=True, config=ModelConfig(width=0.25, latent_dim=32, n_mlp=2))
    for key in ("device", "g_latency_b1_ms", "g_forward_b16_ms", "g_throughput_b64_per_s", "train_iter_b16_s",
                "peak_rss_mb"):
        assert key in res
    assert res["g_latency_b1_ms"] > 0 and res["train_iter_b16_s"] > 0
    json.dumps(res)


def test_missing_checkpoint_is_a_clear_error(tmp_path, capsys):
    assert main(["generate", "--ckpt", str(tmp_path / "nope.safetensors"), "--out", str(tmp_path)]) == 2
    assert "no such checkpoint" in capsys.readouterr().err


def test_many_motions_get_paginated_contact_sheets(tiny_ckpt, tmp_path):
    assert main(["generate", "--ckpt", str(tiny_ckpt), "--n", "17", "--out", str(tmp_path)]) == 0
    sheets = sorted(tmp_path.glob("contact_sheet*.png"))
    assert [p.name for p in sheets] == ["contact_sheet_001.png", "contact_sheet_002.png"]
    from PIL import Image

    tall, short = (Image.open(p).size[1] for p in sheets)
    assert tall > short  # 16 rows on the first page, 1 on the second


@pytest.mark.parametrize("argv", [["--n", "0"], ["--n", "-1"], ["--truncation", "-5"], ["--truncation", "nan"],
                                  ["--seed", "x"]])
def test_bad_numbers_are_refused_before_anything_is_written(tmp_path, capsys, argv):
    out = tmp_path / "out"
    assert main(["generate", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and argv[0] in err and "Traceback" not in err
    assert not out.exists()
