"""Fixtures for the explorer's tests: one EGL context (Mesa llvmpipe) for the session, a tiny real
checkpoint (synthetic walks -> `modi data prepare` -> 2 training iterations), a map-cache folder,
and Xvfb for the window test (which runs in a child process: EGL then GLX in one process crashes)."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def gl_ctx():
    """A standalone moderngl EGL context; the GL tests skip (with the reason) if none can be made."""
    from explorer.render.errors import RenderError

    try:
        from explorer.render.context import create_offscreen_context

        ctx = create_offscreen_context()
    except (RenderError, ImportError) as exc:
        pytest.skip(f"no OpenGL 3.3 context through EGL: {exc}")
    yield ctx
    ctx.release()


@pytest.fixture(scope="session")
def headless(gl_ctx):
    """A HeadlessRenderer (scene renderer + offscreen target) sharing the session context."""
    from explorer.render.headless import HeadlessRenderer

    r = HeadlessRenderer(gl_ctx)
    yield r
    r.release()


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory) -> Path:
    """A tiny prepared dataset (4 synthetic walks)."""
    from synth import walk_text

    from modi.cli import main as modi_main

    root = tmp_path_factory.mktemp("explorer_ckpt")
    clips = root / "clips"
    clips.mkdir()
    for i in range(4):
        (clips / f"walk_{i}.bvh").write_text(walk_text(n_frames=100, seed=i, turn=0.3 * i))
    assert modi_main(["data", "prepare", str(clips), "--out", str(root / "tiny.npz"), "--workers", "1",
                      "--quiet"]) == 0
    return root / "tiny.npz"


@pytest.fixture(scope="session")
def tiny_ckpt(tiny_data) -> Path:
    import torch

    from modi.nn.generator import ModelConfig
    from modi.train.gan import TrainConfig, Trainer

    root = tiny_data.parent
    torch.manual_seed(0)
    cfg = TrainConfig(batch=4, iters=2, ckpt_every=1000, sample_every=1000, log_every=1, d_reg_every=2,
                      g_reg_every=2, device="cpu")
    tr = Trainer(str(root / "tiny.npz"), str(root / "run"), ModelConfig(width=0.25, latent_dim=32, n_mlp=2),
                 cfg, progress=False)
    for _ in range(2):
        tr.step()
    return tr.save()


@pytest.fixture(scope="session")
def tiny_encoder(tiny_ckpt, tiny_data) -> Path:
    """An encoder for tiny_ckpt, trained for 2 iterations by the encoder module's trainer (its
    head starts at zero, so 2 steps are enough to make W+ differ from w̄ a little)."""
    import torch

    from modi.nn.encoder import EncoderConfig
    from modi.train.encoder import EncoderTrainConfig, EncoderTrainer

    torch.manual_seed(0)
    out = tiny_data.parent / "encoder_run"
    cfg = EncoderTrainConfig(batch=4, iters=2, ckpt_every=1000, eval_every=1000, sample_every=1000, log_every=1,
                             n_eval=4, device="cpu", minutes=None)
    tr = EncoderTrainer(str(tiny_ckpt), str(tiny_data), str(out), EncoderConfig(), cfg, progress=False)
    for _ in range(2):
        tr.step()
    tr.save()
    return out / "encoder.safetensors"


@pytest.fixture()
def cache_dir(tmp_path, monkeypatch) -> Path:
    d = tmp_path / "map-cache"
    monkeypatch.setenv("MODI_EXPLORER_CACHE", str(d))
    return d


@pytest.fixture(scope="session")
def need_egl():
    """For tests that render in a child process: skip when this machine has no EGL."""
    code = "from explorer.render.context import create_offscreen_context as c; c().release()"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=60)
    if r.returncode != 0:
        pytest.skip(f"no EGL/OpenGL context: {(r.stderr.strip().splitlines() or ['?'])[-1]}")


@pytest.fixture(scope="session")
def xvfb_display():
    """Start Xvfb on a free display (-displayfd); the pipe stays open until teardown."""
    exe = shutil.which("Xvfb")
    if exe is None:
        pytest.skip("Xvfb is not installed (apt-get install xvfb)")
    rfd, wfd = os.pipe()
    proc = subprocess.Popen([exe, "-displayfd", str(wfd), "-screen", "0", "1920x1080x24", "-nolisten", "tcp"],
                            pass_fds=(wfd,), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    os.close(wfd)
    buf, t0 = b"", time.monotonic()
    with os.fdopen(rfd, "rb", buffering=0) as r:
        while not buf.endswith(b"\n") and time.monotonic() - t0 < 20:
            chunk = r.read(16)
            if not chunk:
                break
            buf += chunk
        if not buf.strip().isdigit():
            proc.kill()
            pytest.skip(f"Xvfb did not start: {proc.stderr.read().decode()[-300:] if proc.poll() else 'timeout'}")
        yield f":{buf.strip().decode()}"
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
