"""File intents (``ctl.files``): save / load the state, export the shown motion as BVH (worker job
'export') or as a video (a headless child process)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from modi import ModiError

from .edit_intents import EditIntents
from .import_intents import ImportIntents
from .intents import Host
from .params import VIDEO_FRAMES, VIDEO_SIZE
from .requests import ExportRequest
from .state import load_state, save_state
from .video_job import VideoJob, start_video


def write_problem(path) -> str | None:
    """Why ``path`` cannot be written, seen before trying: it is a folder, or a folder above it is a file."""
    p = Path(path).expanduser()
    if p.is_dir():
        return "it is a folder"
    for parent in p.parents:
        if parent.exists():
            return None if parent.is_dir() else f"{parent.name} is a file, not a folder"
    return None


class FileIntents:
    def __init__(self, host: Host, imports: ImportIntents, edits: EditIntents):
        self.host = host
        self.imports, self.edits = imports, edits  # told when a loaded state replaces theirs
        self.video: VideoJob | None = None  # the running video export

    def save_state(self, path) -> Path | None:
        h = self.host
        why = write_problem(path)
        if why:
            h.error(f"could not save the state to {path}: {why}")
            return None
        try:
            out = save_state(h.state, path)
        except ModiError as exc:
            h.error(f"could not save the state: {exc}")
            return None
        except OSError as exc:  # e.g. a read-only folder
            h.error(f"could not save the state to {path}: {exc.strerror or exc}")
            return None
        h.note(f"saved state to {out}")
        return out

    def load_state(self, path) -> bool:
        h = self.host
        try:
            new = load_state(path)
        except ModiError as exc:
            h.error(str(exc))
            return False
        cur = h.model_info.hash if h.model_info else ""
        h.state = new
        self.imports.state_loaded()
        self.edits.state_loaded()
        if new.checkpoint_hash and new.checkpoint_hash != cur and Path(new.checkpoint).is_file():
            h.load_checkpoint(new.checkpoint)
        elif h.model_info is not None:
            new.checkpoint, new.checkpoint_hash = h.model_info.path, h.model_info.hash
        h.request_map()
        h.note(f"loaded state {path}")
        return True

    def export_bvh(self, path, index: int = 0) -> None:
        h = self.host
        if h.motion is None:
            h.error("nothing to export yet")
            return
        why = write_problem(path)
        if why:
            h.error(f"could not export {path}: {why}")
            return
        stream = h.stream if h.motion.endless and h.stream.raw is not None else None
        if stream is not None and stream.known < h.motion.n_frames:
            stream = None  # not continued yet: the stream holds less than the window shown
        raw = None if stream is None else stream.raw.astype(np.float32)  # everything played so far and ahead
        planted = h.motion.feet is not None  # shown planted: the BVH gets modi's clean-up (a pinned batch has it)
        h.worker.submit_request(ExportRequest(str(path), int(index), h.motion.batch, raw, planted))

    def export_video(self, path, frames: int = VIDEO_FRAMES.default, size=VIDEO_SIZE) -> None:
        """Record in a child process through the headless path (the window keeps running)."""
        h = self.host
        if self.video is not None and self.video.poll() is None:
            h.error("a video export is already running")
            return
        try:
            self.video = start_video(h.state, path, frames, size)
            h.note(f"recording {frames} frames to {path} ...")
        except ModiError as exc:
            h.error(str(exc))

    def poll_video(self) -> None:
        """Once per frame: report a finished video export."""
        if self.video is not None and self.video.poll() is not None:
            ok, msg = self.video.result()
            self.host.note(msg) if ok else self.host.error(msg)
            self.video = None
