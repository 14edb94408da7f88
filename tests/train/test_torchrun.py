"""``modi train`` and ``modi train-encoder`` under real torchrun, 2 CPU ranks (gloo), tiny data: each
rank reads a disjoint shard of every global batch, the run equals one process training the whole
batch, only rank 0 writes, a resume is exact, and a rank that dies ends the run with a clear message
and the last checkpoint intact.

Run as a script (``torchrun ... test_torchrun.py RECORD [--shards] -- ARGS [-- ARGS ...]``) this file
is a torchrun worker: it records every file its rank changes under the run folders (a Python audit
hook) and, with --shards, the rows its Trainer draws, then runs ``modi ARGS`` in turn as
``python -m modi.cli ARGS`` would.
"""
from __future__ import annotations

import itertools
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest
import torch

REPO = Path(__file__).resolve().parents[2]
TINY = ["--width", "0.25", "--n-mlp", "2", "--device", "cpu", "--quiet", "--threads", "1"]
BATCH = 8  # 4 a rank: whole minibatch-stddev groups of D (4), so one process of 8 is the same computation
N = 4      # checkpoint interval of the torchrun run; it is resumed from N to 2N
DRAWS = 2  # global batches whose shards the worker records


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env() -> dict:
    return dict(os.environ, OMP_NUM_THREADS="1", MODI_DIST_TIMEOUT="60", PYTHONUNBUFFERED="1")


def _torchrun(*args) -> list[str]:
    return [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--rdzv-backend", "c10d",
            "--rdzv-endpoint", f"localhost:{_free_port()}", *map(str, args)]


def _worker(record: Path, *commands: list, shards: bool = False) -> list[str]:
    """torchrun of this file as the worker: ``modi COMMAND`` for each command in turn, writes (and
    with ``shards`` the rows of the first global batches) recorded in ``record``."""
    record.mkdir(parents=True, exist_ok=True)
    return _torchrun(__file__, record, *(["--shards"] if shards else []), *(x for c in commands for x in ("--", *c)))


def _run(cmd, timeout=300) -> subprocess.CompletedProcess:
    res = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=timeout, env=_env(), cwd=REPO)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-5000:]
    return res


def _writes(record: Path, rank: int, run: Path) -> list[str]:
    return [line for line in (record / f"writes_{rank}.txt").read_text().splitlines() if str(run) in line]


def _state(path) -> dict[str, torch.Tensor]:
    from modi.io.checkpoint import load_checkpoint

    return load_checkpoint(path)[0]


def _update_gap(got: dict, want: dict, start: dict, prefix: str) -> float:
    """|got - want| / |want - start| over the tensors named prefix.*: how far two runs' updates differ."""
    keys = [k for k in want if k.startswith(prefix + ".")]
    a = torch.cat([(got[k] - start[k]).double().flatten() for k in keys])
    b = torch.cat([(want[k] - start[k]).double().flatten() for k in keys])
    return float((a - b).norm() / b.norm())


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    from synth import walk_dataset

    return walk_dataset(tmp_path_factory.mktemp("torchrun_data"), n_clips=6, n_frames=130, turn_step=0.3)


def _children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except FileNotFoundError:
        return []


def _rank_pid(torchrun: int, rank: int) -> int:
    for child in _children(torchrun):
        try:
            env = Path(f"/proc/{child}/environ").read_bytes().split(b"\0")
        except (FileNotFoundError, ProcessLookupError):
            continue
        if f"RANK={rank}".encode() in env:
            return child
    raise AssertionError(f"no rank {rank} among torchrun's children {_children(torchrun)}")


def _iterations_logged(log: Path) -> int:
    """Iterations completed by the log: 1 + the last training row's "iter"."""
    if not log.exists():
        return 0
    done = 0
    for line in log.read_text().splitlines():
        try:
            row = json.loads(line)
        except ValueError:
            continue
        if "kind" not in row:
            done = row["iter"] + 1
    return done


@pytest.fixture(scope="module")
def first(data, tmp_path_factory):
    """A new run under torchrun through the recording worker, checkpointing every N iterations: the
    checkpoint of iteration N is kept (a hard link: the run replaces the file, the link keeps it), and
    once iteration 2N+1 is done (checkpoint 2N written) rank 1 is SIGKILLed."""
    root = tmp_path_factory.mktemp("torchrun")
    run, record = root / "run", root / "record"
    cmd = _worker(record, ["train", "--data", data, "--out", run, "--iters", 1000, "--batch", BATCH,
                           "--ckpt-every", N, "--log-every", 1, *TINY], shards=True)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=_env(), cwd=REPO)
    try:
        deadline = time.monotonic() + 300
        for done, then in ((N, lambda: os.link(run / "checkpoint.safetensors", root / "at_N.safetensors")),
                           (2 * N, lambda: os.kill(_rank_pid(proc.pid, 1), signal.SIGKILL))):
            while _iterations_logged(run / "log.jsonl") <= done:  # iteration done+1: checkpoint `done` written
                assert proc.poll() is None, proc.stdout.read()[-4000:]
                assert time.monotonic() < deadline, f"the run never got past iteration {done}"
                time.sleep(0.02)
            rank0 = _rank_pid(proc.pid, 0)
            then()
        killed = time.monotonic()
        out, _ = proc.communicate(timeout=120)
        took = time.monotonic() - killed
    finally:
        if proc.poll() is None:
            proc.kill()
    return {"root": root, "run": run, "record": record, "rc": proc.returncode, "out": out, "took": took,
            "rank0": rank0}


@pytest.fixture(scope="module")
def single(data, tmp_path_factory):
    """The same run in one process (this one): the global batches it draws and its states at 0, N, 2N,
    and those of one process training one rank's BATCH / 2 windows."""
    from modi.nn.generator import ModelConfig
    from modi.train.gan import TrainConfig, Trainer

    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("single")

    def trainer(batch=BATCH):
        return Trainer(str(data), str(out), ModelConfig(width=0.25, n_mlp=2),
                       TrainConfig(batch=batch, iters=2 * N, device="cpu"), progress=False)

    def flat(tr):
        return {f"{p}.{k}": v.detach().clone() for p, net in (("g", tr.G), ("d", tr.D))
                for k, v in net.state_dict().items()}

    tr = trainer()
    draws = [(tr._real_batch(), tr._latents(BATCH, tr.group)[1]) for _ in range(DRAWS)]
    states = {}
    for batch, steps in ((BATCH, N), (BATCH // 2, N)):
        tr = trainer(batch)
        states[batch, 0] = flat(tr)
        for _ in range(steps):
            tr.step()
        states[batch, steps] = flat(tr)
    return {"draws": draws, "states": states}


def test_each_rank_reads_a_disjoint_shard_of_every_global_batch(first, single):
    shards = [torch.load(first["record"] / f"shards_{r}.pt") for r in (0, 1)]
    rows = lambda t: Counter(x.numpy().tobytes() for x in t)
    for i, (real, z) in enumerate(single["draws"]):
        for name, whole in (("real", real), ("z", z)):
            mine, theirs = shards[0][name][i], shards[1][name][i]
            assert len(mine) == len(theirs) == BATCH // 2
            assert rows(mine) + rows(theirs) == rows(whole), f"draw {i}: the ranks' {name} rows are not the batch's"
        assert not set(rows(shards[0]["z"][i])) & set(rows(shards[1]["z"][i])), "the latent shards overlap"


def test_only_rank_0_writes(first):
    written = _writes(first["record"], 0, first["run"])
    assert any(line.startswith("os.rename") and line.endswith("checkpoint.safetensors") for line in written), written
    assert any("log.jsonl" in line for line in written) and any("samples" in line for line in written)
    assert _writes(first["record"], 1, first["run"]) == []


def test_two_ranks_train_as_one_process_of_the_global_batch(first, single):
    """The parameters after N iterations are those of one process training the 8-window batch, to float
    rounding (the lazy path-length penalty's gradient jumps with the last bits of its input, so the
    updates agree to ~1e-3, not bit for bit); one process training one rank's 4 windows is far off."""
    got, st = _state(first["root"] / "at_N.safetensors"), single["states"]
    for net in ("g", "d"):
        gap = _update_gap(got, st[BATCH, N], st[BATCH, 0], net)
        assert gap < 2e-2, (net, gap)
        assert _update_gap(st[BATCH // 2, N], st[BATCH, N], st[BATCH, 0], net) > 10 * max(gap, 2e-2)


def test_a_dead_rank_ends_the_run_with_the_last_checkpoint_intact(first):
    """Rank 1 SIGKILLed: rank 0 stops within seconds with a clear error and exits, torchrun fails, and
    the checkpoint on disk is the last one written (2N), whole."""
    from modi.io.checkpoint import load_checkpoint

    out = first["out"]
    assert first["rc"] != 0 and first["took"] < 60, (first["rc"], first["took"], out[-3000:])
    assert "lost the other ranks" in out and f"(iteration {2 * N}), is intact: continue with --resume" in out, out
    assert not Path(f"/proc/{first['rank0']}").exists(), "rank 0 outlived the run"
    assert load_checkpoint(first["run"] / "checkpoint.safetensors")[1]["iteration"] == 2 * N


@pytest.fixture(scope="module")
def second(first, data):
    """One torchrun launch (two processes cost less than four on this machine) running in turn: the
    checkpoint of iteration N resumed to 2N (``modi train --resume``), and ``modi train-encoder`` on 3
    iterations for the generator of iteration N."""
    root = first["root"]
    resumed, enc, record = root / "resumed", root / "enc", root / "record_2"
    resumed.mkdir()
    (resumed / "checkpoint.safetensors").write_bytes((root / "at_N.safetensors").read_bytes())
    res = _run(_worker(record, ["train", "--data", data, "--out", resumed, "--resume", "--iters", 2 * N, *TINY],
                       ["train-encoder", "--ckpt", root / "at_N.safetensors", "--data", data, "--out", enc,
                        "--minutes", 0, "--iters", 3, "--batch", BATCH, "--threads", 1, "--quiet", "--device", "cpu"]))
    return {"resumed": resumed, "enc": enc, "record": record, "out": res.stdout}


def test_resume_under_torchrun_is_exact(first, second):
    """Resuming the checkpoint of iteration N to 2N under torchrun gives the uninterrupted run's
    checkpoint 2N bit for bit: weights, EMA, Adam moments, RNG state."""
    assert f"iteration {N}," in second["out"] and f"(iteration {2 * N})" in second["out"], second["out"]
    got, want = _state(second["resumed"] / "checkpoint.safetensors"), _state(first["run"] / "checkpoint.safetensors")
    assert got.keys() == want.keys()
    for k in want:
        assert torch.equal(got[k], want[k]), k


def test_encoder_trains_under_torchrun_and_only_rank_0_writes(first, second, data, tmp_path):
    """train-encoder on 2 ranks: rank 0 alone writes, and the encoder is one process's of the whole batch."""
    from modi.nn.encoder import EncoderConfig
    from modi.train.encoder import EncoderTrainConfig, EncoderTrainer

    run, record = second["enc"], second["record"]
    assert "encoder:" in second["out"]
    written = _writes(record, 0, run)
    assert any(line.endswith("encoder.safetensors") for line in written), written
    assert _writes(record, 1, run) == [] and _writes(record, 1, second["resumed"]) == []
    one = EncoderTrainer(str(first["root"] / "at_N.safetensors"), str(data), str(tmp_path), EncoderConfig(),
                         EncoderTrainConfig(batch=BATCH, iters=3, minutes=None, device="cpu"), progress=False)
    start = {f"enc.{k}": v.detach().clone() for k, v in one.enc.state_dict().items()}
    for _ in range(3):
        one.step()
    want = {f"enc.{k}": v for k, v in one.enc.state_dict().items()}
    assert _update_gap(_state(run / "checkpoint.safetensors"), want, start, "enc") < 1e-3


# --- the torchrun worker ------------------------------------------------------------------------
def _record_writes(path: Path, under: str) -> None:
    """Append every file change under ``under`` this process makes (open for writing, rename,
    mkdir, remove, chmod) to ``path``: a Python audit hook, so it sees what the code does."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    writing_flags = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_APPEND | os.O_TRUNC
    changes = {"os.rename", "os.remove", "os.mkdir", "os.rmdir", "os.chmod", "os.truncate", "os.link", "os.symlink"}

    def hook(event, args):
        if event == "open":
            name, mode, flags = args
            if not (isinstance(mode, str) and any(c in mode for c in "wax+")) and not (mode is None and
                                                                                        flags & writing_flags):
                return
            names = [name]
        elif event in changes:
            names = [a for a in args[:2] if isinstance(a, (str, bytes, os.PathLike))]
        else:
            return
        for n in names:
            if isinstance(n, (str, bytes, os.PathLike)) and os.path.abspath(os.fsdecode(n)).startswith(under):
                os.write(fd, f"{event} {os.path.abspath(os.fsdecode(n))}\n".encode())

    sys.addaudithook(hook)


def _record_shards(path: Path, data: str) -> None:
    """The real windows and latents this rank's Trainer takes from the first DRAWS global batches."""
    from modi.nn.generator import ModelConfig
    from modi.train.gan import TrainConfig, Trainer

    tr = Trainer(data, str(path.parent / "unused"), ModelConfig(width=0.25, n_mlp=2),
                 TrainConfig(batch=BATCH, device="cpu"), progress=False)
    draws = [(tr._real_batch(), tr._latents(BATCH, tr.group)[1]) for _ in range(DRAWS)]
    torch.save({"real": [r for r, _ in draws], "z": [z for _, z in draws]}, path)


if __name__ == "__main__":
    record, rest = Path(sys.argv[1]), sys.argv[2:]
    cuts = [i for i, x in enumerate(rest) if x == "--"] + [len(rest)]
    commands = [rest[a + 1:b] for a, b in itertools.pairwise(cuts)]
    rank = int(os.environ["RANK"])
    torch.set_num_threads(1)
    if "--shards" in rest[:cuts[0]]:
        _record_shards(record / f"shards_{rank}.pt", commands[0][commands[0].index("--data") + 1])
    for args in commands:
        _record_writes(record / f"writes_{rank}.txt", os.path.abspath(args[args.index("--out") + 1]))
    from modi.cli import main
    from modi.train.distributed import leave_process

    code = next((1 for args in commands if main(args)), 0)
    sys.exit(leave_process(code))  # a rank leaves as modi.cli.run does
