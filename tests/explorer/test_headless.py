"""The headless CLI in a subprocess (EGL): screenshots, videos and clear errors."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from explorer.state import ExplorerState, save_state

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.gl


def cli(*args, env=None, timeout=120):
    e = dict(os.environ, **(env or {}))
    return subprocess.run([sys.executable, "-m", "explorer.app", *map(str, args)], capture_output=True,
                          text=True, cwd=REPO, timeout=timeout, env=e)


def orange(img: np.ndarray) -> np.ndarray:
    """Where the default orange character is (the sky, ground and grid are grey/blue)."""
    r, b = img[..., 0].astype(int), img[..., 2].astype(int)
    return (r - b > 60) & (r > 90)


def character_pixels(img: np.ndarray) -> int:
    return int(orange(img).sum())


def test_screenshot_of_the_default_view(tiny_ckpt, tmp_path, need_egl):
    """The default view (the camera follows, framing the character over its whole clip) shows it
    large and whole: at least a third of the image tall, clear of every border."""
    from PIL import Image

    out = tmp_path / "shot.png"
    res = cli("--headless", "--ckpt", tiny_ckpt, "--screenshot", out, "--size", "640x360")
    assert res.returncode == 0, res.stderr
    img = np.asarray(Image.open(out).convert("RGB"))
    assert img.shape == (360, 640, 3)
    assert character_pixels(img) > 40, "a character is visible"
    rows, cols = np.nonzero(orange(img))
    assert rows.max() - rows.min() > 360 / 3, "the character fills much of the view"
    assert rows.min() > 2 and rows.max() < 357 and cols.min() > 2 and cols.max() < 637, "and all of it is in view"


def test_screenshot_of_a_state_and_a_video(tiny_ckpt, tmp_path, need_egl):
    st = ExplorerState()
    st.psi, st.crowd.n, st.style.shape = 0.5, 4, "skinned"
    save_state(st, tmp_path / "s.json")
    video = tmp_path / "clip.mp4"
    res = cli("--headless", "--ckpt", tiny_ckpt, "--state", tmp_path / "s.json", "--video", video,
              "--frames", 6, "--size", "320x240", "--screenshot", tmp_path / "s.png")
    assert res.returncode == 0, res.stderr
    frames = _ffmpeg_frames(video)
    assert len(frames) == 6 and frames[0].shape[:2] == (240, 320)
    assert (tmp_path / "s.png").stat().st_size > 1000


def _ffmpeg_frames(path):
    import imageio_ffmpeg

    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    return [np.frombuffer(f, np.uint8).reshape(meta["size"][1], meta["size"][0], 3) for f in gen]


def test_odd_video_size_is_a_clear_error_and_leaves_no_file(tiny_ckpt, tmp_path):
    video = tmp_path / "bad.mp4"
    res = cli("--headless", "--ckpt", tiny_ckpt, "--video", video, "--frames", 3, "--size", "321x240")
    assert res.returncode == 2
    assert "even" in res.stderr and "Traceback" not in res.stderr
    assert list(tmp_path.iterdir()) == []


def test_missing_checkpoint_is_a_clear_error(tmp_path):
    res = cli("--headless", "--ckpt", tmp_path / "nope.safetensors", "--screenshot", tmp_path / "x.png")
    assert res.returncode == 2 and "no such checkpoint" in res.stderr and "Traceback" not in res.stderr
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"version": 1, "psi": 9}))
    res = cli("--headless", "--state", bad, "--screenshot", tmp_path / "x.png", env={"MODI_CKPT": str(bad)})
    assert res.returncode == 2 and "Traceback" not in res.stderr


def test_checkpoint_resolution_order(tmp_path, monkeypatch):
    from modi import ModiError, resolve_checkpoint

    ck = tmp_path / "m.safetensors"
    ck.write_bytes(b"x")
    missing_default = tmp_path / "default.safetensors"
    monkeypatch.delenv("MODI_CKPT", raising=False)
    with pytest.raises(ModiError, match="MODI_CKPT"):
        resolve_checkpoint(None, default=missing_default)
    monkeypatch.setenv("MODI_CKPT", str(ck))
    assert resolve_checkpoint(None, default=missing_default) == ck.resolve()
    assert resolve_checkpoint(str(ck), default=missing_default) == ck.resolve()
