import io
import json
import tarfile
import time
import zipfile

import numpy as np
import pytest
from synth import walk_text

from modi.data.dataset import is_test_clip, load_dataset, prepare_dataset
from modi.errors import DataError


def make_folder(root, n=12):
    root.mkdir()
    for i in range(n):
        (root / f"set_walk_style{i}_{i:03d}.bvh").write_text(walk_text(n_frames=130, seed=i))
        (root / f"set_walk_style{i}_{i:03d}.json").write_text(json.dumps({"content": i % 2, "style": 0}))
    (root / "broken.bvh").write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n")
    (root / "short.bvh").write_text(walk_text(n_frames=40))
    return root


def test_prepare_folder_split_and_summary(tmp_path):
    src = make_folder(tmp_path / "clips")
    out = tmp_path / "ds.npz"
    summary = prepare_dataset([str(src)], str(out), workers=1, progress=False)
    skipped = dict(summary.skipped)
    assert "broken" in skipped and "broken.bvh:5:" in skipped["broken"]
    assert "short" in skipped and "64" in skipped["short"]
    assert summary.clips["train"] + summary.clips["test"] == 12
    assert summary.windows["train"] + summary.windows["test"] == 12 * 3  # floor(130/32) - 1 = 3 each
    t = time.perf_counter()
    ds = load_dataset(out)
    assert time.perf_counter() - t < 2.0
    assert ds.train.shape[1:] == (24, 4, 64)
    train_clips = {str(ds.clip_names[i]) for i in ds.train_clip}
    test_clips = {str(ds.clip_names[i]) for i in ds.test_clip}
    assert not train_clips & test_clips, "no clip in both splits"
    assert all(is_test_clip(c) for c in test_clips) and not any(is_test_clip(c) for c in train_clips)
    assert set(ds.labels("train").tolist()) <= {0, 1}
    assert ds.skeleton.num_joints == 21


def test_prepare_reads_archives_without_unpacking(tmp_path):
    texts = {f"a/walk_{i}.bvh": walk_text(n_frames=100, seed=i) for i in range(4)}
    zpath = tmp_path / "clips.zip"
    with zipfile.ZipFile(zpath, "w") as zf:
        for name, text in texts.items():
            zf.writestr(name, text)
        zf.writestr("a/junk.bvh", b"\x00\xff binary junk")
    tpath = tmp_path / "clips.tar.gz"
    with tarfile.open(tpath, "w:gz") as tf:
        for name, text in texts.items():
            raw = text.encode()
            info = tarfile.TarInfo("b/" + name.replace("walk", "tarwalk"))
            info.size = len(raw)
            tf.addfile(info, io.BytesIO(raw))
    out = tmp_path / "ds.npz"
    summary = prepare_dataset([str(zpath), str(tpath)], str(out), workers=2, progress=False)
    assert summary.clips["train"] + summary.clips["test"] == 8
    assert [n for n, _ in summary.skipped] == ["junk"]
    assert load_dataset(out).clip_names.size == 8


def test_bad_sources_and_files_give_clear_errors(tmp_path):
    with pytest.raises(DataError, match="no such"):
        prepare_dataset([str(tmp_path / "missing")], str(tmp_path / "x.npz"), progress=False)
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(DataError, match="bad.npz"):
        load_dataset(bad)
    with pytest.raises(DataError, match="prepare"):
        load_dataset(tmp_path / "nope.npz")


def test_cli_prepare_and_info(tmp_path, capsys):
    from modi.cli import main

    src = make_folder(tmp_path / "clips", n=3)
    assert main(["data", "prepare", str(src), "--out", str(tmp_path / "d.npz"), "--quiet", "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert "windows" in out and "skipped: 2 files" in out
    assert main(["info", str(src / "set_walk_style0_000.bvh")]) == 0
    out = capsys.readouterr().out
    assert "frames:     130" in out and "[5, 6, 10, 14, 24]" in out
    assert main(["info", str(src / "broken.bvh")]) == 2
    err = capsys.readouterr().err
    assert "broken.bvh:5:" in err and "Traceback" not in err


@pytest.mark.realdata
def test_real_first_dataset_prepares(bandai_dir, tmp_path):
    out = tmp_path / "bandai1.npz"
    summary = prepare_dataset([str(bandai_dir.parent)], str(out), progress=False)
    assert summary.windows["train"] > 300 and summary.windows["test"] > 50
    ds = load_dataset(out)
    assert "walk" in ds.content_names
    assert np.isfinite(ds.train).all()


def test_atomic_writes_keep_normal_permissions(tmp_path):
    import os
    import stat

    from modi.io.atomic import atomic_write_text

    p = tmp_path / "x.txt"
    atomic_write_text(p, "a")
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~umask
    os.chmod(p, 0o600)
    atomic_write_text(p, "b")
    assert stat.S_IMODE(p.stat().st_mode) == 0o600 and p.read_text() == "b"
    assert [f.name for f in tmp_path.iterdir()] == ["x.txt"]
