"""Bring your own BVH (worker side): read, map to the model's skeleton, cut a 64-frame window,
encode it into W+.

    BVH --modi.io.bvh.read_bvh--> BVHData --modi.motion.representation.bvh_to_clip--> Clip (model joints by name,
    30 fps; SkeletonError names the missing joints) --> representation (E, 4, T), held up to 64
    frames --> window [start, start + 64), rebased (its trajectory starts at x = z = 0, like every
    generated motion) --> W+ by the encoder and its default refinement steps (``modi.encode_window``,
    about 0.25 s), else by optimisation.

Which encoder: the path given (an error if it does not load), else $MODI_ENCODER, else
``<ckpt stem>.encoder.safetensors`` / ``encoder.safetensors`` beside the checkpoint (the shipped
``assets/encoder.safetensors`` sits beside ``assets/default.safetensors``), else the shipped asset.
Candidates trained for another generator are skipped (``modi.nn.encoder.check_generator``).  With
none, or with method 'optimisation', ``modi.apps.inversion.optimize_wplus`` runs Adam on W+ in chunks
(progress and cancellation between them; the peak learning rate decays over the chunks).

The original is shown through ``Model.decode`` of the same window, so it is placed and scaled
exactly like the generated reconstruction it is compared with.
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import numpy as np

from modi import CheckpointError, ModiError, encoder_candidates

from .params import OPT_STEPS
from .requests import IMPORT_WINDOW, ClipInfo

OPT_CHUNK = 20


class ClipCache:
    """Clips read from disk, keyed by path + modification time + size (thread-safe)."""

    def __init__(self, size: int = 4):
        self._lock = threading.Lock()
        self._clips: dict = {}
        self._windows: dict = {}
        self.size = size

    def clip(self, model, path: str):
        from modi import bvh_to_clip, read_bvh

        p = Path(path)
        try:
            st = p.stat()
        except FileNotFoundError:
            raise ModiError(f"{path}: no such BVH file") from None
        except OSError as exc:
            raise ModiError(f"{path}: cannot read ({exc})") from exc
        key = (str(p.resolve()), st.st_mtime_ns, st.st_size, model.skeleton.signature())
        with self._lock:
            hit = self._clips.get(key)
        if hit is not None:
            return hit
        data = read_bvh(p)
        clip = bvh_to_clip(data, model.skeleton)
        info = ClipInfo(str(p.resolve()), p.name, clip.num_frames, data.num_frames, float(data.fps))
        with self._lock:
            if len(self._clips) >= self.size:
                self._clips.pop(next(iter(self._clips)))
                self._windows.clear()
            self._clips[key] = (clip, info)
        return clip, info

    def window(self, model, path: str, start: int) -> tuple[np.ndarray, ClipInfo, int]:
        """The rebased raw window (E, 4, 64) float32, the clip info and the start actually used."""
        clip, info = self.clip(model, path)
        start = int(np.clip(start, 0, info.max_start))
        return window_rep(clip, model.skeleton.num_joints, start), info, start

    def original(self, model, path: str, start: int) -> tuple[np.ndarray, np.ndarray]:
        """(joints (64, J, 3) metres, contacts (64, 2)) of the window, as the scene draws it."""
        clip, info = self.clip(model, path)
        start = int(np.clip(start, 0, info.max_start))
        key = (info.path, start, model.hash)
        with self._lock:
            hit = self._windows.get(key)
        if hit is not None:
            return hit
        raw = window_rep(clip, model.skeleton.num_joints, start)
        b = model.decode(raw[None])
        out = (np.asarray(b.joints[0], np.float32), np.asarray(b.contacts[0], np.float32))
        with self._lock:
            self._windows[key] = out
        return out


def window_rep(clip, n_joints: int, start: int) -> np.ndarray:
    """Clip -> raw window (E, 4, 64) from ``start`` (short clips hold their last pose), rebased."""
    from modi import clip_to_representation, pad_rep, rebase_window

    rep = pad_rep(clip_to_representation(clip).astype(np.float64), n_joints, IMPORT_WINDOW)
    return rebase_window(rep[..., start:start + IMPORT_WINDOW], n_joints).astype(np.float32)


# ------------------------------------------------------------------------------- encoders
class EncoderCache:
    def __init__(self):
        self._lock = threading.Lock()
        self._enc: dict = {}

    def load(self, path: Path, model):
        from modi import load_encoder

        key = (str(path.resolve()), path.stat().st_mtime_ns, model.hash)
        with self._lock:
            enc = self._enc.get(key)
        if enc is None:
            enc = load_encoder(path, model)
            with self._lock:
                self._enc = {key: enc}
        return enc


def find_encoder(model, cache: EncoderCache, path: str | None = None):
    """(encoder, file, note): the given file (ModiError if it does not load for this model), else
    the first candidate that loads; (None, '', why) when there is none."""
    if path:
        p = Path(path)
        if not p.is_file():
            raise ModiError(f"{p}: no such encoder file")
        return cache.load(p, model), str(p), ""
    why = []
    for p in encoder_candidates(model.path or None):
        if not p.is_file():
            continue
        try:
            return cache.load(p, model), str(p), ""
        except CheckpointError as exc:
            why.append(str(exc).split(";")[0])
    if not why:
        return None, "", "no encoder for this checkpoint (looked for encoder.safetensors beside it, $MODI_ENCODER, " \
                         "assets/encoder.safetensors)"
    return None, "", "no matching encoder: " + " | ".join(why)


def optimise(model, raw: np.ndarray, steps: int = OPT_STEPS.default, chunk: int = OPT_CHUNK, init=None,
             progress=None, cancelled=None) -> np.ndarray | None:
    """W+ (L, D) of one raw window by Adam (modi.apps.inversion.optimize_wplus) in chunks of ``chunk``
    steps, peak lr 0.1 decaying (cosine) over the chunks; None when cancelled."""
    import torch

    from modi import optimize_wplus

    x = torch.as_tensor(np.asarray(raw, np.float32))[None]
    w = None if init is None else torch.as_tensor(np.asarray(init, np.float32))[None]
    steps, chunk = max(1, int(steps)), max(1, int(chunk))
    sizes = [chunk] * (steps // chunk) + ([steps % chunk] if steps % chunk else [])
    done = 0
    for i, size in enumerate(sizes):
        if progress is not None:
            progress(done / steps, f"optimising W+: step {done}/{steps}")
        if cancelled is not None and cancelled():
            return None
        lr = 0.1 * (0.55 + 0.45 * math.cos(math.pi * i / len(sizes)))
        with torch.enable_grad():
            w = optimize_wplus(model, x, steps=size, lr=lr, init=w, batch=1)
        done += size
    return w[0].detach().cpu().numpy().astype(np.float32)


def fit_errors(model, raw: np.ndarray, w_plus: np.ndarray) -> dict:
    """How closely G(W+) reproduces the rebased window raw (E, 4, 64): mean joint error in cm with
    the root aligned per frame (the pose) and without (the pose plus the trajectory), and the mean
    joint-rotation error in degrees (modi.apps.inversion.pose_errors); ``frame_cm`` is the pose
    error of every frame (T,) (modi.frame_errors_cm), shown under the panel's fit line."""
    import torch

    from modi import frame_errors_cm, pose_errors

    rec = model.synthesize_raw(torch.as_tensor(w_plus)[None])
    gt = torch.as_tensor(raw)[None]
    err = pose_errors(rec, gt, model.skeleton)
    return {"pose_cm": float(err["mpjpe_cm"][0]), "global_cm": float(err["mpjpe_global_cm"][0]),
            "rot_deg": float(err["rot_deg"][0]),
            "frame_cm": frame_errors_cm(rec, gt, model.skeleton)[0].numpy().astype(np.float32)}


def encode_window(model, raw: np.ndarray, method: str, enc_cache: EncoderCache, encoder_path: str | None = None,
                  steps: int = OPT_STEPS.default, progress=None, cancelled=None) -> tuple[np.ndarray | None, str, str, str]:
    """(W+ (L, D) or None if cancelled, method used, encoder file, note)."""
    note = ""
    if method != "optimisation":
        enc, file, note = find_encoder(model, enc_cache, encoder_path)
        if enc is not None:
            import modi

            return modi.encode_window(model, enc, raw), "encoder", file, ""
    t0 = time.perf_counter()
    w = optimise(model, raw, steps=steps, progress=progress, cancelled=cancelled)
    if w is not None and note:
        note += f"; used optimisation-based inversion ({steps} steps, {time.perf_counter() - t0:.1f} s)"
    return w, "optimisation", "", note
