"""Video export from the window: a child process renders through the headless path."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

from .params import VIDEO_FRAMES
from .render.errors import RenderError
from .state import ExplorerState, save_state


class VideoJob:
    def __init__(self, proc: subprocess.Popen, path: Path, state_file: str, log):
        self.proc, self.path, self.state_file, self.log = proc, path, state_file, log

    def poll(self):
        return self.proc.poll()

    def result(self) -> tuple[bool, str]:
        self.log.seek(0)
        text = self.log.read().decode(errors="replace").strip()
        self.log.close()
        Path(self.state_file).unlink(missing_ok=True)
        if self.proc.returncode == 0:
            return True, f"wrote video {self.path}"
        return False, f"video export failed: {text.splitlines()[-1] if text else self.proc.returncode}"


def start_video(state: ExplorerState, path, frames: int, size) -> VideoJob:
    w, h = int(size[0]), int(size[1])
    if w <= 0 or h <= 0 or w % 2 or h % 2:
        raise RenderError(f"{path}: video size must be positive and even, got {w}x{h}")
    if int(frames) < VIDEO_FRAMES.lo:
        raise RenderError(f"{path}: need at least one frame")
    if not state.checkpoint:
        raise RenderError("no checkpoint is loaded")
    path = Path(path).resolve()
    fd, tmp = tempfile.mkstemp(prefix="modi-video-", suffix=".json")
    os.close(fd)
    save_state(state, tmp)
    log = tempfile.TemporaryFile()
    cmd = [sys.executable, "-m", "explorer.app", "--headless", "--ckpt", str(Path(state.checkpoint).resolve()), "--state", tmp,
           "--video", str(path), "--frames", str(int(frames)), "--size", f"{w}x{h}"]
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
    return VideoJob(proc, Path(path), tmp, log)
