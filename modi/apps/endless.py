"""Endless motion: generated motions that go on past their 64 frames.

A :class:`MotionStream` holds B motions as un-normalised representation (B, E, 4, T). Each
``extend`` predicts the next ``STEP`` frames of all of them at once, from their last ``CONTEXT``
frames, by prediction from a prefix through the encoder (``modi.apps.clips.complete_windows``:
the frames given are kept, the new ones are offset so pose and velocity continue across the seam).
The root is stored as velocity, so the trajectory accumulates and walkers keep walking.

The encoder reads the known frames with the rest masked. Read that way, W+ lies a little closer to
w̄ than the motion it came from, and window after window the motion calms down to a shuffle (joint
speed 6.4 -> 1.5 cm/frame over 12 windows on the shipped model); the filled-in reading instead
drifts into ever faster motion. So each prediction's W+ is pushed away from w̄ by a factor that
holds each motion's joint speed near that of its first window (``liveliness``) and then pulled
``MEMORY`` of the way back to the W+ the stream started from, so a walker keeps walking (without the
pull, 38 of 240 seams jumped more than the data's 99th percentile and walkers slowed from 1.6 to
0.45 m/s; with it none did and they kept 1.1 m/s). See docs/results.md (endless motion).

    stream = MotionStream.from_w(model, encoder, model.sample_w([0, 1]))
    stream.extend_to(30 * 60)          # a minute
    clip = stream.clip(model, 0)       # -> BVH with modi.apps.clips.save_clip
"""
from __future__ import annotations

import numpy as np
import torch

from modi.apps.clips import EDGE, WIN, _correct, _two, pad_rep, to_clip
from modi.apps.inversion import joint_speed_stats
from modi.motion.representation import Clip
from modi.nn.encoder import invert

CONTEXT = 32                    # known frames each prediction window sees
LIVELINESS = 1.25               # W+ of each prediction pushed this far from w̄ (1: as read) ...
LIVELINESS_RANGE = (1.0, 1.4)   # ... times target speed / recent speed, within this range
MEMORY = 0.6                    # ... then pulled this far back to the stream's own first W+
STEP = WIN - EDGE - CONTEXT     # new frames per prediction window (24: 0.8 s)
KEPT = WIN - EDGE               # of a generated window, the frames a stream starts from (the last
#                                 EDGE drift towards a shared pose, see modi.apps.clips.EDGE)


class MotionStream:
    """B motions that can be extended without end. raw (B, E, 4, T) un-normalised, T ≥ CONTEXT;
    anchor: the W+ (B, L, D) each prediction is pulled ``memory`` of the way to (None: no pull);
    target_speed (B,): the joint speed liveliness holds (default: that of ``raw``)."""

    CONTEXT, STEP, KEPT = CONTEXT, STEP, KEPT

    def __init__(self, model, encoder, raw: np.ndarray, anchor=None, memory: float = MEMORY, target_speed=None):
        raw = np.asarray(raw, dtype=np.float64)
        if raw.ndim != 4 or raw.shape[-1] < CONTEXT:
            raise ValueError(f"a stream starts from raw motion (B, E, 4, T ≥ {CONTEXT}), got {raw.shape}")
        self.model, self.encoder = model, encoder
        self.chunks = [raw]
        self.n_frames = raw.shape[-1]
        self.seams: list[int] = []   # first frame of each predicted chunk
        self.target_speed = mean_speed(model, raw) if target_speed is None else np.asarray(target_speed)
        self.anchor = None if anchor is None else torch.as_tensor(anchor).float()
        self.memory = memory

    @classmethod
    def from_w(cls, model, encoder, w: torch.Tensor, memory: float = MEMORY) -> MotionStream:
        """Streams starting from G(w), anchored at w: w (B, D) or W+ (B, L, D)."""
        w = torch.as_tensor(w)
        raw = model.synthesize_raw(w).double().cpu().numpy()
        return cls(model, encoder, raw[..., :KEPT], model.broadcast(w).float(), memory)

    @property
    def raw(self) -> np.ndarray:
        """(B, E, 4, T) everything so far."""
        if len(self.chunks) > 1:
            self.chunks = [np.concatenate(self.chunks, axis=-1)]
        return self.chunks[0]

    def tail(self, n: int) -> np.ndarray:
        """(B, E, 4, n) the last n frames."""
        parts, have = [], 0
        for c in reversed(self.chunks):
            parts.append(c[..., max(0, c.shape[-1] - (n - have)):])
            have += parts[-1].shape[-1]
            if have >= n:
                break
        return np.concatenate(parts[::-1], axis=-1)

    def extend(self) -> np.ndarray:
        """Predict and append the next STEP frames of every motion; returns them (B, E, 4, STEP)."""
        model, j = self.model, self.model.skeleton.num_joints
        known = self.tail(CONTEXT)
        windows = np.stack([pad_rep(k, j, WIN) for k in known])
        mask = np.zeros((len(windows), WIN))
        mask[:, :CONTEXT] = 1.0
        x = torch.as_tensor(windows).float()
        w = invert(model, x, self.encoder, torch.as_tensor(mask).float())
        w_avg = torch.as_tensor(model.w_avg).reshape(1, 1, -1).float().to(w.device)
        alpha = torch.as_tensor(liveliness(self.target_speed, mean_speed(model, known)), dtype=w.dtype)
        w = w_avg + alpha[:, None, None].to(w.device) * (w - w_avg)
        if self.anchor is not None and self.memory > 0:
            w = (1 - self.memory) * w + self.memory * self.anchor.to(w.device)
        gen = model.synthesize_raw(w).double().cpu().numpy()
        new = np.stack([_correct(g[..., CONTEXT:CONTEXT + STEP], _two(k, CONTEXT - 1, CONTEXT - 2),
                                 _two(g, CONTEXT - 1, CONTEXT - 2), j) for g, k in zip(gen, windows)])
        self.seams.append(self.n_frames)
        self.chunks.append(new)
        self.n_frames += STEP
        return new

    def extend_to(self, frames: int, progress=None) -> None:
        """Extend until at least ``frames`` frames; ``progress(done, total)`` after each step."""
        while self.n_frames < frames:
            self.extend()
            if progress:
                progress(min(self.n_frames, frames), frames)

    def clip(self, model, i: int, frames: int | None = None) -> Clip:
        """Motion i as a Clip (its first ``frames`` frames, default all), starting at the origin."""
        raw = self.raw[i] if frames is None else self.raw[i, ..., :frames]
        return to_clip(raw, model, np.zeros(3))


def mean_speed(model, raw: np.ndarray) -> np.ndarray:
    """(B,) mean over frames of the fastest joint's speed (cm/frame) of raw (B, E, 4, T)."""
    speed, _ = joint_speed_stats(torch.as_tensor(raw), model.skeleton)
    return speed.mean(-1).numpy()


def liveliness(target: np.ndarray, recent: np.ndarray) -> np.ndarray:
    """(B,) how far from w̄ to push each prediction's W+: LIVELINESS when a motion moves as fast as
    it started, more when it has slowed, less when it has sped up (within LIVELINESS_RANGE)."""
    ratio = np.asarray(target) / np.maximum(np.asarray(recent), 1e-3)
    return np.clip(LIVELINESS * ratio, *LIVELINESS_RANGE)


def seam_jumps(model, raw: np.ndarray, seams: list[int]) -> np.ndarray:
    """(B, S) largest joint velocity jump (cm/frame², global positions) touching each seam of raw
    (B, E, 4, T): the changes v(s-1) -> v(s) and v(s) -> v(s+1), where v(s) is the step s-1 -> s."""
    _, jump = joint_speed_stats(torch.as_tensor(raw), model.skeleton)  # jump[:, t]: v(t) -> v(t+1) steps
    cols = [jump[:, s - 2:s].amax(-1) for s in seams]
    return torch.stack(cols, dim=1).numpy() if cols else np.zeros((len(raw), 0))
