"""Camera intents (``ctl.camera``): orbit, pan, zoom, frame, reset, follow the main character."""

from __future__ import annotations

from .intents import Host
from .render.camera import OrbitCamera
from .scene_build import FRAME_MARGIN, camera_for, follow_offset, framing_points, reference_camera


class CameraIntents:
    def __init__(self, host: Host):
        self.host = host

    def current(self, aspect: float | None = None) -> OrbitCamera:
        """The camera the 3D view uses now (following, or framing the motion automatically)."""
        h = self.host
        return camera_for(h.state, h.motion, aspect or h.aspect)

    def _edit(self, fn) -> None:
        """Apply fn to the reference camera (before following) and store it."""
        h = self.host
        if h.state.camera is None and h.motion is None:
            return
        cam = reference_camera(h.state, h.motion, h.aspect)
        fn(cam)
        h.state.camera = cam.to_dict()

    def orbit(self, dx_deg: float, dy_deg: float) -> None:
        self._edit(lambda c: c.rotate(dx_deg, dy_deg))

    def pan(self, dx: float, dy: float) -> None:
        self._edit(lambda c: c.pan(dx, dy))

    def zoom(self, steps: float) -> None:
        self._edit(lambda c: c.zoom(steps))

    def frame(self) -> None:
        """F: frame every character over the whole clip, keeping the viewing direction."""
        h = self.host
        if h.motion is None:
            return
        cam = OrbitCamera.from_dict(h.state.camera) if h.state.camera else OrbitCamera()
        cam.frame(framing_points(h.state, h.motion), h.aspect, FRAME_MARGIN)
        h.state.camera = cam.to_dict()

    def reset(self) -> None:
        """Back to framing the motion automatically."""
        self.host.state.camera = None

    def toggle_follow(self) -> None:
        self.set_follow(not self.host.state.style.follow)

    def set_follow(self, on: bool) -> None:
        """Follow the main character or stop; a stored camera keeps showing what it shows now."""
        h = self.host
        st, on = h.state, bool(on)
        if on != st.style.follow and st.camera is not None and h.motion is not None:
            shown = camera_for(st, h.motion, h.aspect)
            st.style.follow = on
            shown.target = shown.target - follow_offset(st, h.motion)
            st.camera = shown.to_dict()
        st.style.follow = on
