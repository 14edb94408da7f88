"""Headless rendering: frames to numpy / PNG (atomic write) and an mp4 writer (imageio-ffmpeg)."""

from __future__ import annotations

import os
import threading
from pathlib import Path

import numpy as np

from .context import OffscreenTarget, create_offscreen_context
from .errors import RenderError
from .scene import SceneFrame, SceneRenderer

_lock = threading.Lock()
_shared: dict = {}


class HeadlessRenderer:
    """An EGL context + SceneRenderer + offscreen target, re-created only when the size changes."""

    def __init__(self, ctx=None, shader_dir=None, **renderer_kwargs):
        self.ctx = ctx or create_offscreen_context()
        self.scene = SceneRenderer(self.ctx, shader_dir, **renderer_kwargs)
        self.target: OffscreenTarget | None = None

    def render(self, frame: SceneFrame, camera, size=(1280, 720)) -> np.ndarray:
        w, h = int(size[0]), int(size[1])
        if self.target is None or self.target.size != (w, h):
            if self.target is not None:
                self.target.release()
            self.target = OffscreenTarget(self.ctx, w, h)
        self.target.use()
        self.scene.draw(frame, camera, w, h)
        return self.target.read()

    def release(self) -> None:
        if self.target is not None:
            self.target.release()
        self.scene.release()


def default_renderer() -> HeadlessRenderer:
    """A process-wide HeadlessRenderer (lazily created)."""
    with _lock:
        if "renderer" not in _shared:
            _shared["renderer"] = HeadlessRenderer()
        return _shared["renderer"]


def render_image(frame: SceneFrame, camera, size=(1280, 720), renderer: HeadlessRenderer | None = None) -> np.ndarray:
    """(H, W, 3) uint8 image of ``frame`` seen by ``camera``, row 0 at the top."""
    return (renderer or default_renderer()).render(frame, camera, size)


def _atomic_tmp(path: Path) -> Path:
    return path.with_name(f".{path.stem}.{os.getpid()}.partial{path.suffix}")


def save_png(image: np.ndarray, path) -> Path:
    """Write an (H, W, 3|4) uint8 array as PNG atomically (temp file, then os.replace)."""
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _atomic_tmp(path)
    try:
        Image.fromarray(np.ascontiguousarray(image)).save(tmp, format="PNG")
        os.replace(tmp, path)
    except Exception as exc:
        tmp.unlink(missing_ok=True)
        raise RenderError(f"{path}: could not write PNG ({exc})") from exc
    return path


def render_frame_png(frame: SceneFrame, camera, size=(1280, 720), path="frame.png",
                     renderer: HeadlessRenderer | None = None) -> Path:
    return save_png(render_image(frame, camera, size, renderer), path)


class VideoWriter:
    """mp4 (libx264, yuv420p) writer; even sizes only. Output appears at ``path`` only on success.

    Use as a context manager; an exception inside the block deletes the partial file."""

    def __init__(self, path, size, fps: float = 30.0, quality: float = 7.0, codec: str = "libx264"):
        w, h = int(size[0]), int(size[1])
        if w <= 0 or h <= 0 or w % 2 or h % 2:
            raise RenderError(f"{path}: video size must be positive and even for {codec}/yuv420p, got {w}x{h}")
        self.path = Path(path)
        self.size = (w, h)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = _atomic_tmp(self.path)
        self.frames = 0
        self._gen = None
        try:
            import imageio_ffmpeg

            self._gen = imageio_ffmpeg.write_frames(
                str(self._tmp), self.size, fps=fps, codec=codec, quality=quality, macro_block_size=1,
                pix_fmt_out="yuv420p", ffmpeg_log_level="error",
            )  # fmt: skip
            self._gen.send(None)
        except Exception as exc:
            self._tmp.unlink(missing_ok=True)
            raise RenderError(f"{self.path}: could not start ffmpeg ({exc})") from exc

    def write(self, image: np.ndarray) -> None:
        img = np.asarray(image)
        if img.shape != (self.size[1], self.size[0], 3) or img.dtype != np.uint8:
            self.abort()
            raise RenderError(f"{self.path}: frame must be uint8 {(self.size[1], self.size[0], 3)}, got {img.dtype} {img.shape}")
        try:
            self._gen.send(np.ascontiguousarray(img))
        except Exception as exc:
            self.abort()
            raise RenderError(f"{self.path}: ffmpeg failed at frame {self.frames} ({exc})") from exc
        self.frames += 1

    def close(self) -> Path:
        if self._gen is None:
            return self.path
        try:
            self._gen.close()
            self._gen = None
            if self.frames == 0:
                raise RenderError(f"{self.path}: no frames were written")
            os.replace(self._tmp, self.path)
        except Exception as exc:
            self.abort()
            raise exc if isinstance(exc, RenderError) else RenderError(f"{self.path}: ffmpeg failed ({exc})") from exc
        return self.path

    def abort(self) -> None:
        """Stop ffmpeg and delete the partial output."""
        if self._gen is not None:
            try:
                self._gen.close()
            except Exception:
                pass
            self._gen = None
        self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self.abort()
        else:
            self.close()
