"""State -> EGL offscreen -> PNG / MP4, through the same controller and ``build_scene`` as the window.

    modi-explorer --headless [--state S.json] --screenshot OUT.png [--size 1280x720]
    modi-explorer --headless [--state S.json] --video OUT.mp4 --frames 64
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from modi import ModiError

from .controller import Controller
from .jobs import Session, make_worker
from .options import check_outputs
from .scene_build import FPS, build_scene
from .state import ExplorerState, load_state


MAX_EXTENSIONS = 2000  # continuation steps one sync may wait for (a state saved minutes into a motion)


class HeadlessSession:
    """A controller + worker without a window or a map (the 3D view only)."""

    def __init__(self, ckpt: str, state: ExplorerState | None = None, timeout: float = 120.0):
        self.session = Session(embed_server=False)
        self.worker = make_worker(self.session)
        self.controller = Controller(state or ExplorerState(), self.worker, want_map=False)
        self.timeout = timeout
        self.controller.load_checkpoint(ckpt)
        self.sync()
        if self.controller.model_info is None:
            raise ModiError(self._errors() or f"{ckpt}: could not load the checkpoint")

    def _errors(self) -> str:
        return "; ".join(self.controller.errors)

    def sync(self, dt: float = 0.0) -> None:
        """Advance by dt, then wait until the motion for the resulting state is in."""
        c = self.controller
        c.update(dt)
        for _ in range(4 + MAX_EXTENSIONS):  # load -> motion request -> motion result (-> continuations)
            if not self.worker.wait_idle(self.timeout):
                raise ModiError(f"generation took longer than {self.timeout:.0f} s")
            c.update(0.0)
            if c.errors:
                raise ModiError(self._errors())
            if c.model_info is not None and not self.worker.busy() and not c.stream.pending:
                break

    def image(self, renderer, size) -> np.ndarray:
        c = self.controller
        if c.motion is None:
            raise ModiError(self._errors() or "no motion was generated")
        frame, cam, _ = build_scene(c.state, c.motion, c.skeleton, aspect=size[0] / size[1])
        return renderer.render(frame, cam, size)

    def close(self) -> None:
        self.worker.close()
        self.session.close()


def run(ckpt: str, state_path: str | None, screenshot: str | None, video: str | None, frames: int,
        size: tuple[int, int]) -> list[Path]:
    """Render what was asked; returns the written files. Raises ModiError with a clear message."""
    from .render.headless import HeadlessRenderer, VideoWriter, save_png

    check_outputs(screenshot, video, frames, size)
    state = load_state(state_path) if state_path else None
    hs = HeadlessSession(ckpt, state)
    out = []
    try:
        renderer = HeadlessRenderer()
        if screenshot:
            out.append(save_png(hs.image(renderer, size), screenshot))
        if video:
            st = hs.controller.state
            st.playback.playing = True
            with VideoWriter(video, size, fps=FPS) as vw:
                for i in range(frames):
                    vw.write(hs.image(renderer, size))
                    if i + 1 < frames:
                        hs.sync(1.0 / FPS)
            out.append(Path(video))
        renderer.release()
    finally:
        hs.close()
    return out
