"""Crash safety: ``modi train``, ``modi train-encoder`` and the explorer's state save are SIGKILLed at
random moments (a seeded RNG), and, for certain, in the middle of writing their file: between the
temp file's creation and its rename, which $MODI_TEST_PAUSE_BEFORE_RENAME holds off. After every
kill the file on disk loads (the old or the new version, never a torn one), a resume starts from it
and loses at most one checkpoint interval, and the run resumed to the end equals an uninterrupted one
bit for bit.

Run as a script (``test_crash.py write-states PATH MODE``) this file is the explorer-side child: it
saves explorer states to PATH until it is killed.
"""
from __future__ import annotations

import json
import os
import random
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PAUSE_ENV = "MODI_TEST_PAUSE_BEFORE_RENAME"  # modi.io.atomic.PAUSE_ENV (not imported: the child stays light)
SEED = 23
TINY = ["--width", "0.25", "--n-mlp", "2", "--device", "cpu", "--quiet", "--threads", "1"]
EVERY = ["--ckpt-every", "1", "--log-every", "1"]


def _env(pause: str | None = None) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    env.pop(PAUSE_ENV, None)
    if pause:
        env[PAUSE_ENV] = f"{pause}:300"
    return env


def _cli(*args) -> list[str]:
    return [sys.executable, "-m", "modi.cli", *map(str, args)]


def _completed(log: Path, offset: int, logged_before_step: bool) -> int | None:
    """The last iteration that the log rows written after byte ``offset`` say was completed."""
    if not log.exists():
        return None
    with open(log, "rb") as fh:
        fh.seek(offset)
        lines = fh.read().decode(errors="replace").splitlines()
    done = None
    for line in lines:
        try:
            row = json.loads(line)
        except ValueError:  # a row the kill cut short
            continue
        if "kind" not in row:
            done = row["iter"] + (1 if logged_before_step else 0)
    return done


def _wait(cond, proc, what: str, timeout: float = 240.0) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if proc.poll() is not None:
            raise AssertionError(f"ended before {what}: " + proc.stdout.read()[-3000:])
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


def _temps(folder: Path, name: str) -> list[Path]:
    return sorted(folder.glob(f".{name}.*"))


def _crash(cmd, run: Path, rng: random.Random, *, mid_write: bool, logged_before_step: bool) -> dict:
    """Start ``cmd`` and SIGKILL it: with ``mid_write`` at a random moment of its first checkpoint
    write (temp file made, rename held off), else 2 or 3 logged iterations in (a new run has a
    checkpoint by then) plus a random fraction of an iteration."""
    log = run / "log.jsonl"
    offset = log.stat().st_size if log.exists() else 0
    start = sum(1 for _ in _temps(run, "checkpoint.safetensors"))
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=REPO,
                            env=_env("checkpoint.safetensors" if mid_write else None))
    try:
        if mid_write:
            _wait(lambda: len(_temps(run, "checkpoint.safetensors")) > start, proc, "the checkpoint write")
            time.sleep(rng.uniform(0.0, 0.2))
        else:
            k, seen = rng.randint(2, 3), []  # (time, iteration) of the first and the latest row seen

            def progressed():
                done = _completed(log, offset, logged_before_step)
                if done is not None and (not seen or done != seen[-1][1]):
                    seen[1:] = [(time.monotonic(), done)]
                return len(seen) == 2 and seen[1][1] >= seen[0][1] + k - 1

            _wait(progressed, proc, f"{k} iterations")
            (t0, i0), (t1, i1) = seen
            time.sleep(rng.uniform(0.0, 1.0) * (t1 - t0) / (i1 - i0))
        assert proc.poll() is None, "it finished before the kill: give it more iterations"
        proc.kill()
        out = proc.communicate()[0]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return {"out": out, "done": _completed(log, offset, logged_before_step),
            "temps": len(_temps(run, "checkpoint.safetensors")) - start}


def _check_after_kill(run: Path, crash: dict, mid_write: bool) -> int:
    """The checkpoint loads and holds the last completed iteration or the one before it; -> its iteration."""
    from modi.io.checkpoint import load_checkpoint

    it = int(load_checkpoint(run / "checkpoint.safetensors")[1]["iteration"])
    done = crash["done"]
    if mid_write:
        assert crash["temps"] >= 1 and it == done - 1, (crash, it)  # killed writing `done`: the old one stays
    else:
        assert done - 1 <= it <= done, (crash, it)  # at most one checkpoint interval lost
    return it


def _kill_and_resume(cmd_new, cmd_resume, run: Path, rng, plan: list[bool], resumed_from: str,
                     logged_before_step: bool) -> None:
    """Kill a new run, then resumes of it as ``plan`` says (True: in a checkpoint write), checking
    the checkpoint after each kill and that the next resume starts from it; then run it to the end."""
    it = None
    for i, mid_write in enumerate(plan):
        crash = _crash(cmd_new if i == 0 else cmd_resume, run, rng, mid_write=mid_write,
                       logged_before_step=logged_before_step)
        if i:
            assert resumed_from.format(it) in crash["out"], crash["out"][-2000:]
        it = _check_after_kill(run, crash, mid_write)
    res = subprocess.run(cmd_resume, capture_output=True, text=True, timeout=300, cwd=REPO, env=_env(), check=False)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-4000:]
    assert resumed_from.format(it) in res.stdout, res.stdout


def _same_tensors(got_path, want_path) -> None:
    import torch

    from modi.io.checkpoint import load_checkpoint

    (got, got_meta), (want, want_meta) = load_checkpoint(got_path), load_checkpoint(want_path)
    assert got_meta["iteration"] == want_meta["iteration"]
    assert got.keys() == want.keys()
    for k in want:
        assert torch.equal(got[k], want[k]), k


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    from synth import walk_dataset

    return walk_dataset(tmp_path_factory.mktemp("crash_data"), n_clips=6, n_frames=130, turn_step=0.3)


def test_gan_training_survives_kills_and_resumes_exactly(data, tmp_path):
    import torch

    from modi.nn.generator import ModelConfig
    from modi.train.gan import TrainConfig, Trainer

    iters, run = 11, tmp_path / "run"
    args = ["train", "--data", data, "--out", run, "--iters", iters, "--batch", 4, *EVERY, *TINY]
    _kill_and_resume(_cli(*args), _cli(*args, "--resume"), run, random.Random(SEED), [False, True, False],
                     "iteration {},", logged_before_step=True)
    torch.set_num_threads(1)
    ref = Trainer(str(data), str(tmp_path / "ref"), ModelConfig(width=0.25, n_mlp=2),
                  TrainConfig(batch=4, iters=iters, device="cpu"), progress=False)
    for _ in range(iters):
        ref.step()
    _same_tensors(run / "checkpoint.safetensors", ref.save(tmp_path / "ref.safetensors"))


def test_encoder_training_survives_kills_and_resumes_exactly(data, tmp_path):
    import torch
    from synth import small_trainer

    from modi.nn.encoder import EncoderConfig
    from modi.train.encoder import EncoderTrainConfig, EncoderTrainer

    gen = small_trainer(data, tmp_path / "gan", iters=1).save()
    iters, run = 10, tmp_path / "enc"
    args = ["train-encoder", "--ckpt", gen, "--data", data, "--out", run, "--minutes", 0, "--iters", iters,
            "--batch", 4, *EVERY, "--eval-every", 1000, "--sample-every", 1000, "--threads", 1, "--quiet",
            "--device", "cpu"]
    _kill_and_resume(_cli(*args), _cli(*args, "--resume"), run, random.Random(SEED + 1), [False, True],
                     "from iteration {}\n", logged_before_step=False)
    torch.set_num_threads(1)
    ref = EncoderTrainer(str(gen), str(data), str(tmp_path / "ref"), EncoderConfig(),
                         EncoderTrainConfig(batch=4, iters=iters, minutes=None, device="cpu"), progress=False)
    for _ in range(iters):
        ref.step()
    _same_tensors(run / "checkpoint.safetensors", ref.save())


def _states():
    """(old, new): two explorer states that differ throughout (the new one holds a W+)."""
    import numpy as np

    from explorer.state import ExplorerState, Latent, encode_w

    old = ExplorerState(psi=0.5, latent=Latent(seed=3, label="seed 3"))
    w = encode_w(np.linspace(-1.0, 1.0, 14 * 512, dtype=np.float32))
    new = ExplorerState(psi=1.25, view="interp", latent=Latent(seed=None, w=w, label="a W+"))
    return old, new


def test_explorer_state_file_is_always_the_old_or_the_new_state(tmp_path):
    """A process saving two states in turn over and over is killed 8 times (2 of them in a write whose
    rename is held off): the file always loads as one of the two states, the old one in those 2."""
    from explorer.state import load_state, save_state

    old, new = _states()
    path, rng = tmp_path / "state.json", random.Random(SEED + 2)
    for i in range(8):
        mid_write = i % 4 == 1
        save_state(old, path)
        before = len(_temps(tmp_path, "state.json"))
        proc = subprocess.Popen([sys.executable, __file__, "write-states", str(path)], cwd=REPO, text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                env=_env("state.json" if mid_write else None))
        try:
            if mid_write:
                _wait(lambda n=before: len(_temps(tmp_path, "state.json")) > n, proc, "the state write")
            else:
                assert proc.stdout.readline().strip() == "saving", "the child did not start"
            time.sleep(rng.uniform(0.0, 0.25))
            proc.kill()
            proc.wait()
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        got = load_state(path).to_dict()
        assert got in (old.to_dict(), new.to_dict()), f"kill {i}: the state file is neither state"
        if mid_write:
            assert got == old.to_dict(), "killed before the rename, the old state must stay"


if __name__ == "__main__" and sys.argv[1] == "write-states":
    from explorer.state import save_state

    target, (old, new) = Path(sys.argv[2]), _states()
    print("saving", flush=True)
    i = 0
    while True:  # until killed
        save_state(new if i % 2 == 0 else old, target)
        i += 1
