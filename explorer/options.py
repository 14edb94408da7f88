"""Command-line helpers shared by the window and the headless path (no heavy imports here, so
bad arguments fail before torch loads)."""

from __future__ import annotations

import os

from modi import ModiError

from .params import VIDEO_FRAMES
from .render.errors import RenderError


def parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ModiError(f"--size: expected WIDTHxHEIGHT like 1280x720, got {text!r}") from None
    if not (0 < w <= 8192 and 0 < h <= 8192):
        raise ModiError(f"--size: {w}x{h} is out of range (1..8192)")
    return w, h


def check_outputs(screenshot, video, frames: int, size) -> None:
    """Fail fast (before loading anything) on requests that cannot produce a file."""
    if not screenshot and not video:
        raise ModiError("--headless needs --screenshot OUT.png and/or --video OUT.mp4")
    if video:
        if frames < VIDEO_FRAMES.lo:
            raise RenderError(f"{video}: --frames must be at least {VIDEO_FRAMES.lo}, got {frames}")
        if size[0] % 2 or size[1] % 2:
            raise RenderError(f"{video}: video size must be even (libx264/yuv420p), got {size[0]}x{size[1]}; "
                              f"try --size {size[0] + size[0] % 2}x{size[1] + size[1] % 2}")


def limit_threads() -> None:
    """One BLAS thread (OpenBLAS' spinning workers make numpy ~10x slower when the UI, the
    generator and the embedding share the CPU) and the same torch thread count in the window and
    headless paths, so both synthesise bit-identical motions."""
    import torch
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    torch.set_num_threads(max(1, min(4, (os.cpu_count() or 2) - 1)))
