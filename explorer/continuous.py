"""Continuous playback: the shown motion goes on past its 64 frames.

While ``playback.continuous`` is on, the controller asks the worker for the next frames of every
character (an ``ExtendRequest`` carrying the last frames of the representation) whenever the
playhead gets within ``LOOKAHEAD`` frames of the end, and appends what comes back. The stream
starts at frame ``MotionStream.KEPT`` of the generated window (its last frames drift to a
shared pose), so the first extension replaces them. A motion showing an imported original is not
continued (its frames are data, not the model's) and loops instead; so does a cluster being played
(one member per loop) and a motion with joint pins (they are frames of its 64-frame window).
"""

from __future__ import annotations

import numpy as np

from modi import MotionStream

from .latents import ORIGINAL_ROLES
from .requests import ExtendRequest, MotionResult

LOOKAHEAD = 48        # frames: ask for more when the playhead is this close to the end
MAX_FRAMES = 30 * 60 * 10  # ten minutes; older frames are not dropped, the stream just stops growing


def continuable(motion: MotionResult | None) -> bool:
    return (motion is not None and motion.batch is not None and motion.n_frames >= MotionStream.KEPT
            and not any(r in ORIGINAL_ROLES for r in motion.roles)
            and not (motion.spec.get("latent") or {}).get("pins"))  # pins belong to the 64-frame window


class ContinuousPlayback:
    """The stream of the shown motion: its raw representation so far and the pending request."""

    def __init__(self, ctl):
        self.ctl = ctl
        self.raw: np.ndarray | None = None     # (B, E, 4, known) un-normalised
        self.root_xz: np.ndarray | None = None  # (B, 2) summed root velocity of the known frames
        self.anchor: np.ndarray | None = None   # (B, L, D) the W+ each character started from
        self.target_speed = None                # (B,) joint speed to hold, from the first continuation
        self.feet: np.ndarray | None = None     # (B, 2, S) foot planting's state at frame ``known``
        self.known = 0
        self.pending = False
        self.failed = ""                        # why the stream stopped (shown once)
        self.spec: dict | None = None
        self.stall_s = 0.0
        self.longest_stall_s = 0.0
        self.seconds: list[float] = []          # worker time of each continuation step

    @property
    def on(self) -> bool:
        return bool(self.ctl.state.playback.continuous)

    def active(self, motion: MotionResult | None = None) -> bool:
        """Whether ``motion`` (default the shown one) plays continuously rather than looping."""
        motion = motion if motion is not None else self.ctl.motion
        return (self.on and not self.failed and self.ctl.state.map.cluster is None and continuable(motion)
                and motion.endless)

    def reset(self, motion: MotionResult) -> None:
        """A new motion is shown: start its stream."""
        self.pending, self.failed, self.spec = False, "", motion.spec
        if not self.on or not continuable(motion) or self.ctl.state.map.cluster is not None:
            # off, an imported original, or playing a cluster (one member per loop): loop instead
            self.raw, self.known = None, 0
            motion.endless = False
            return
        j = len(self.ctl.skeleton.names) if self.ctl.skeleton is not None else motion.joints.shape[2]
        self.raw = np.asarray(motion.batch.raw, np.float64)[..., :MotionStream.KEPT]
        self.anchor = np.asarray(motion.w_plus, np.float32)
        self.target_speed = None  # the first continuation measures it on the window
        self.feet = motion.feet   # clean feet: the window was planted up to frame KEPT
        self.root_xz = self.raw[:, j, :, :][:, [0, 2]].sum(-1)
        self.known = MotionStream.KEPT
        motion.endless = True

    def max_offset(self, motion: MotionResult) -> int:
        return int(np.max(motion.offsets)) if len(motion.offsets) else 0

    def request(self) -> None:
        """Ask for the next frames when the playhead nears the end of what is known."""
        ctl, motion = self.ctl, self.ctl.motion
        if self.pending or self.raw is None or not self.active() or ctl.worker is None:
            return
        if self.known >= MAX_FRAMES:
            return
        ahead = self.known - (ctl.state.playback.frame + self.max_offset(motion))
        if ahead > LOOKAHEAD:
            return
        tail = self.raw[..., -MotionStream.CONTEXT:].astype(np.float32)
        ctl.worker.submit_request(ExtendRequest(self.spec, self.known, tail, self.root_xz.astype(np.float64),
                                                self.anchor, self.target_speed, self.feet))
        self.pending = True

    def on_result(self, r) -> None:
        """Append an ExtendResult to the shown motion (or drop it when that motion has changed)."""
        self.pending = False
        motion = self.ctl.motion
        if r.error:
            if self.spec == (motion.spec if motion is not None else None):
                self.failed = r.error
                if motion is not None:
                    motion.endless = False
                self.ctl.note(f"endless playback is off for this motion, it loops instead: {r.error}")
            return
        res = r.value
        if motion is None or res.spec != self.spec or res.start != self.known or self.raw is None:
            return
        j = self.raw.shape[1] - 3
        start = res.start
        motion.joints = np.concatenate([motion.joints[:, :start], res.joints], axis=1)
        motion.contacts = np.concatenate([motion.contacts[:, :start], res.contacts], axis=1)
        self.raw = np.concatenate([self.raw, res.raw.astype(np.float64)], axis=-1)
        self.root_xz = self.root_xz + res.raw[:, j][:, [0, 2]].sum(-1)
        self.known = self.raw.shape[-1]
        if self.target_speed is None:
            self.target_speed = res.target_speed
        self.feet = res.feet
        self.seconds.append(res.seconds)

    def hold_frame(self, f: float, dt: float = 0.0) -> float:
        """Where the playhead may go: no further than the last known frame (minus the largest
        crowd offset), so it waits for the next frames instead of wrapping. A wait is a stall:
        ``stall_s`` is the current one, ``longest_stall_s`` the longest so far."""
        motion = self.ctl.motion
        last = self.known - 1 - self.max_offset(motion)
        if f > last:
            self.stall_s += dt
            self.longest_stall_s = max(self.longest_stall_s, self.stall_s)
            return float(max(last, 0))
        self.stall_s = 0.0
        return f
