"""Controller intents for the camera and for files (mixed into ``Controller``; they use its
``state``, ``motion``, ``worker`` and message methods)."""

from __future__ import annotations

from pathlib import Path

from modi.errors import ModiError

from .render.camera import OrbitCamera
from .scene_build import auto_camera, camera_for, placed_joints
from .state import load_state, save_state


class CameraIntents:
    def camera(self, aspect: float | None = None):
        return camera_for(self.state, self.motion, aspect or self.aspect)

    def _edit_camera(self, fn) -> None:
        st = self.state
        if st.camera is None:
            cam = auto_camera(self.motion, self.aspect) if self.motion is not None else None
            if cam is None:
                return
        else:
            cam = OrbitCamera.from_dict(st.camera)
        fn(cam)
        st.camera = cam.to_dict()

    def orbit(self, dx_deg: float, dy_deg: float) -> None:
        self._edit_camera(lambda c: c.rotate(dx_deg, dy_deg))

    def pan(self, dx: float, dy: float) -> None:
        self._edit_camera(lambda c: c.pan(dx, dy))

    def zoom(self, steps: float) -> None:
        self._edit_camera(lambda c: c.zoom(steps))

    def frame_camera(self) -> None:
        """F: frame every character over the whole clip, keeping the viewing direction."""
        if self.motion is None:
            return
        cam = OrbitCamera.from_dict(self.state.camera) if self.state.camera else OrbitCamera()
        cam.frame(placed_joints(self.motion).reshape(-1, 3), self.aspect, 1.05)
        self.state.camera = cam.to_dict()

    def reset_camera(self) -> None:
        self.state.camera = None

    def toggle_follow(self) -> None:
        self.state.style.follow = not self.state.style.follow



class FileIntents:
    def save_state(self, path) -> Path | None:
        try:
            out = save_state(self.state, path)
        except (ModiError, OSError) as exc:
            self.error(f"could not save the state: {exc}")
            return None
        self.note(f"saved state to {out}")
        return out

    def load_state(self, path) -> bool:
        try:
            new = load_state(path)
        except ModiError as exc:
            self.error(str(exc))
            return False
        cur = self.model_info.hash if self.model_info else ""
        self.state = new
        if new.checkpoint_hash and new.checkpoint_hash != cur and Path(new.checkpoint).is_file():
            self.load_checkpoint(new.checkpoint)
        elif self.model_info is not None:
            new.checkpoint, new.checkpoint_hash = self.model_info.path, self.model_info.hash
        self.request_map()
        self.note(f"loaded state {path}")
        return True

    def export_bvh(self, path, index: int = 0) -> None:
        if self.motion is None:
            self.error("nothing to export yet")
            return
        self.worker.submit("export", {"path": str(path), "index": int(index), "motion": self.motion})

    def export_video(self, path, frames: int = 64, size=(1280, 720)) -> None:
        """Record in a child process through the headless path (the window keeps running)."""
        from .video_job import start_video
        if self._video is not None and self._video.poll() is None:
            self.error("a video export is already running")
            return
        try:
            self._video = start_video(self.state, path, frames, size)
            self.note(f"recording {frames} frames to {path} ...")
        except ModiError as exc:
            self.error(str(exc))

    def _poll_video(self) -> None:
        if self._video is not None and self._video.poll() is not None:
            ok, msg = self._video.result()
            self.note(msg) if ok else self.error(msg)
            self._video = None
