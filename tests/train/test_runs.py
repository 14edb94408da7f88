"""Runs live outside the checkout ($MODI_RUNS), and a resume says what it found."""
from pathlib import Path

import pytest
from synth import walk_dataset

from modi.cli import main
from modi.errors import CheckpointError
from modi.train.runs import known_runs, run_path, runs_root


def test_a_bare_run_name_lives_in_the_runs_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("MODI_RUNS", str(tmp_path / "runs"))
    assert runs_root() == tmp_path / "runs"
    assert run_path("main") == tmp_path / "runs" / "main"
    assert run_path("runs/main") == Path("runs/main") and run_path(str(tmp_path / "x")) == tmp_path / "x"
    monkeypatch.delenv("MODI_RUNS")
    assert runs_root() == Path.home() / ".cache" / "modi" / "runs"


def test_train_by_name_then_resume_says_what_it_found(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("MODI_RUNS", str(tmp_path / "runs"))
    data = walk_dataset(tmp_path, n_clips=4, n_frames=100, prefix="r")
    common = ["--data", str(data), "--out", "tiny", "--device", "cpu", "--quiet", "--batch", "4",
              "--width", "0.25", "--n-mlp", "2"]
    assert main(["train", *common, "--iters", "1"]) == 0
    assert (tmp_path / "runs" / "tiny" / "checkpoint.safetensors").is_file() and known_runs() == ["tiny"]
    capsys.readouterr()
    assert main(["train", *common, "--iters", "2", "--resume"]) == 0
    out = capsys.readouterr().out
    assert f"resuming {tmp_path / 'runs' / 'tiny'}: iteration 1," in out and "checkpoint saved" in out


def test_a_resume_from_another_folder_reads_the_dataset_the_run_recorded(tmp_path, monkeypatch, capsys):
    """A run started with a relative --data resumes without --data from anywhere (a new checkout):
    the checkpoint records the dataset's absolute path."""
    from modi.io.checkpoint import read_meta

    monkeypatch.setenv("MODI_RUNS", str(tmp_path / "runs"))
    monkeypatch.delenv("MODI_DATA", raising=False)
    (tmp_path / "checkout").mkdir()
    data = walk_dataset(tmp_path / "checkout", n_clips=4, n_frames=100, prefix="r")
    common = ["--out", "tiny", "--device", "cpu", "--quiet", "--batch", "4", "--width", "0.25", "--n-mlp", "2"]
    monkeypatch.chdir(tmp_path / "checkout")
    assert main(["train", "--data", Path(data).name, *common, "--iters", "1"]) == 0
    assert read_meta(tmp_path / "runs" / "tiny" / "checkpoint.safetensors")["data"] == str(Path(data).resolve())
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")
    capsys.readouterr()
    assert main(["train", *common, "--iters", "2", "--resume"]) == 0
    assert "iteration 1," in capsys.readouterr().out
    Path(data).unlink()  # the recorded file is gone: the error names it and the way out
    assert main(["train", *common, "--iters", "3", "--resume"]) == 2
    err = capsys.readouterr().err
    assert f"the checkpoint recorded {Path(data).resolve()}" in err and "--data" in err


def test_resuming_a_run_that_is_gone_names_the_runs_there_and_the_way_back(tmp_path, monkeypatch):
    monkeypatch.setenv("MODI_RUNS", str(tmp_path / "runs"))
    (tmp_path / "runs" / "kept").mkdir(parents=True)
    (tmp_path / "runs" / "kept" / "checkpoint.safetensors").write_bytes(b"x")
    data = walk_dataset(tmp_path, n_clips=4, n_frames=100, prefix="r")
    from modi.train.gan import Trainer

    with pytest.raises(CheckpointError, match=r"nothing to resume.*kept.*--init-gen"):
        Trainer(str(data), str(run_path("gone")), resume=True, progress=False)
