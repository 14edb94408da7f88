"""Controller intents for the camera, files, imported BVHs and edits (mixed into ``Controller``;
they use its ``state``, ``motion``, ``worker`` and message methods)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from modi import ModiError

from .latents import motion_spec
from .render.camera import OrbitCamera
from .scene_build import camera_for, follow_offset, framing_points, reference_camera
from .state import IMPORT_VIEWS, MAX_EDIT_STEP, Imported, Latent, encode_w, load_state, save_state


class CameraIntents:
    def camera(self, aspect: float | None = None):
        return camera_for(self.state, self.motion, aspect or self.aspect)

    def _edit_camera(self, fn) -> None:
        """Apply fn to the reference camera (before following) and store it."""
        if self.state.camera is None and self.motion is None:
            return
        cam = reference_camera(self.state, self.motion, self.aspect)
        fn(cam)
        self.state.camera = cam.to_dict()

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
        cam.frame(framing_points(self.state, self.motion), self.aspect, 1.2)
        self.state.camera = cam.to_dict()

    def reset_camera(self) -> None:
        self.state.camera = None

    def toggle_follow(self) -> None:
        self.set_follow(not self.state.style.follow)

    def set_follow(self, on: bool) -> None:
        """Follow the main character or stop; a stored camera keeps showing what it shows now."""
        st = self.state
        on = bool(on)
        if on != st.style.follow and st.camera is not None and self.motion is not None:
            shown = camera_for(st, self.motion, self.aspect)
            st.style.follow = on
            shown.target = shown.target - follow_offset(st, self.motion)
            st.camera = shown.to_dict()
        st.style.follow = on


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
        self.clip_info, self._clip_info_needed = None, ("info" if new.imported is not None else False)
        self.curve, self._curve_key = None, None
        if self.directions is not None and new.edit.selected not in self.directions.names:
            new.edit.selected = next((n for n in self.directions.names if n in new.edit.steps),
                                     self.directions.names[0])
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


class ImportIntents:
    """Bring your own BVH: import (worker job 'import'), window start, view mode, reuse as A/B."""

    IMPORT_METHODS = ("auto", "encoder", "optimisation")

    def _init_import(self) -> None:
        self.clip_info = None  # explorer.imports.ClipInfo of state.imported
        self.import_method = "auto"  # auto: the encoder when one fits the checkpoint, else optimisation
        self.encoder_path = ""  # '' = look for one (explorer.imports.encoder_candidates)
        self.opt_steps = 200  # optimisation-based inversion: Adam steps
        self._import_version = 0
        self._clip_info_needed = False
        self.last_import = None  # the last ImportResult (method, note, seconds)

    def set_import_options(self, method: str | None = None, encoder: str | None = None,
                           steps: int | None = None) -> None:
        """Inversion for the next import: 'auto' | 'encoder' | 'optimisation', an encoder file
        ('' = look for one), Adam steps of the optimisation."""
        if method is not None:
            if method not in self.IMPORT_METHODS:
                raise ModiError(f"import method must be one of {', '.join(self.IMPORT_METHODS)}")
            self.import_method = method
        if encoder is not None:
            self.encoder_path = str(encoder)
        if steps is not None:
            self.opt_steps = int(np.clip(int(steps), 1, 20000))

    @property
    def import_pending(self) -> bool:
        return self.worker is not None and self.worker.busy("import")

    def import_bvh(self, path, window_start: int = 0) -> None:
        """Read, map, cut and encode a BVH in the worker; the result becomes the current latent."""
        text = str(path).strip() if path is not None else ""
        if not text:
            self.error("import: type the path of a .bvh file (or drop one onto the window)")
            return
        p = Path(text).expanduser()
        if not p.is_file():
            self.error(f"import: {p}: no such file")
            return
        if p.suffix.lower() != ".bvh":
            self.error(f"import: {p.name} is not a .bvh file")
            return
        if self.model_info is None:
            self.error("import: load a checkpoint first")
            return
        if self.import_method not in self.IMPORT_METHODS:
            raise ModiError(f"import method must be one of {', '.join(self.IMPORT_METHODS)}")
        payload = {"path": str(p.resolve()), "start": max(0, int(window_start)), "method": self.import_method,
                   "encoder": self.encoder_path.strip(), "steps": int(self.opt_steps)}
        self._import_version = self.worker.submit("import", payload)
        self.note(f"importing {p.name} (frames {payload['start']}..{payload['start'] + 63}) ...")

    def set_import_window(self, start: int) -> None:
        """Encode another 64-frame window of the imported clip (applied when the result arrives)."""
        im = self.state.imported
        if im is None:
            self.error("import a BVH first")
            return
        if self.clip_info is not None:
            start = int(np.clip(start, 0, self.clip_info.max_start))
        if int(start) == im.window_start and not self.import_pending:
            return
        self.import_bvh(im.path, int(start))

    def set_import_view(self, mode: str) -> None:
        if mode not in IMPORT_VIEWS:
            raise ModiError(f"import view must be one of {', '.join(IMPORT_VIEWS)}, got {mode!r}")
        if self.state.imported is None:
            self.error("import a BVH first")
            return
        self.state.imported.view_mode = mode

    def imported_latent(self) -> Latent | None:
        im = self.state.imported
        if im is None or im.w is None:
            return None
        return Latent(seed=None, w=im.w, label=f"imported {im.label}")

    def use_imported(self, which: str = "current") -> None:
        """The imported clip's W+ as the current latent or as endpoint A / B."""
        lat = self.imported_latent()
        if lat is None:
            self.error("import a BVH first")
            return
        if which in ("A", "B"):
            self.set_endpoint(which, lat)
            return
        self.state.latent = lat
        self.state.map.selected = self.state.map.cluster = None
        if self.state.view not in ("single", "psi_strip"):
            self.state.view = "single"
        self._mark_click()

    def clear_import(self) -> None:
        self.state.imported, self.clip_info = None, None

    def _request_clip_info(self) -> None:
        """After a state or checkpoint load, once the checkpoint is in: read the imported clip's
        length (for the window slider), or encode it again when the checkpoint changed."""
        im = self.state.imported
        if not self._clip_info_needed or self.model_info is None or self.worker.busy("load"):
            return
        need, self._clip_info_needed = self._clip_info_needed, False
        if im is None:
            return
        if need == "encode":
            self.note("the checkpoint changed: encoding the imported clip again")
            self.import_bvh(im.path, im.window_start)
            return
        self._import_version = self.worker.submit("import", {"path": im.path, "start": im.window_start,
                                                             "encode": False})

    def _on_import(self, r) -> None:
        if r.version != self._import_version:
            return  # an older import (a newer window or file was asked for since)
        if r.error:
            self.error(f"import: {r.error}")
            return
        res = r.value
        self.clip_info = res.info
        if res.w_plus is None:
            return
        self.last_import = res
        info, st = res.info, self.state
        prev = st.imported
        mode = prev.view_mode if prev is not None and prev.path == info.path else "side_by_side"
        label = f"{info.name} [{res.start}-{res.start + 63}] ({res.method})"
        w = encode_w(np.asarray(res.w_plus, np.float32).reshape(-1))
        st.imported = Imported(path=info.path, window_start=res.start, view_mode=mode, w=w, method=res.method,
                               label=label)
        self.use_imported("current")
        if st.psi != 1.0:
            st.psi = 1.0
            self.note("ψ set to 1: the reconstruction is shown untruncated")
        if res.note:
            self.note(res.note)
        length = f"{info.n_frames} frames at 30 fps" + (
            f" (resampled from {info.source_frames} at {info.source_fps:g} fps)" if abs(info.source_fps - 30) > 1e-3
            else "")
        self.note(f"imported {label} of {length} in {res.seconds:.1f} s")


class EditIntents:
    """The Edit panel: a step per direction on a W+ slot range, the response curve, directions
    computed in the background when the checkpoint has none."""

    def _init_edit(self) -> None:
        self.directions = None  # explorer.edits.DirectionSet
        self.directions_note = ""
        self.curve = None  # {'name', 'attr', 'alphas', 'scores', 'slots'} of the selected direction
        self._curve_key = None
        self._curve_version = 0
        self._dir_version = 0
        self.directions_n = 2000

    @property
    def directions_pending(self) -> bool:
        return self.worker is not None and self.worker.busy("directions")

    def _set_directions(self, dset, note: str = "") -> None:
        self.directions, self.directions_note = dset, note
        self.curve, self._curve_key = None, None
        ed = self.state.edit
        if dset is not None and (ed.selected is None or ed.selected not in dset.names):
            ed.selected = next((n for n in dset.names if n in ed.steps), dset.names[0])
        if dset is not None and dset.note:
            self.note(f"directions: {dset.note}")
        self._spec = None  # edits may now apply: synthesise again

    def direction_radius(self, name: str) -> float:
        from .edits import DEFAULT_RADIUS

        d = self.directions
        return float(d.radius.get(name, DEFAULT_RADIUS)) if d is not None else DEFAULT_RADIUS

    def set_edit_step(self, name: str, step: float) -> None:
        step = float(np.clip(float(step), -MAX_EDIT_STEP, MAX_EDIT_STEP))
        steps = dict(self.state.edit.steps)
        if step == 0.0:
            steps.pop(name, None)
        else:
            steps[str(name)] = step
        self.state.edit.steps = steps
        if self.state.edit.selected is None:
            self.state.edit.selected = str(name)

    def reset_edits(self) -> None:
        self.state.edit.steps = {}

    def set_edit_slots(self, lo: int, hi: int) -> None:
        """Edit W+ slots lo..hi (inclusive); the whole range is stored as null (= all)."""
        n = self.model_info.n_latent if self.model_info else 14
        lo = int(np.clip(lo, 0, n - 1))
        hi = int(np.clip(hi, lo, n - 1))
        self.state.edit.slots = None if (lo, hi) == (0, n - 1) else [lo, hi]

    def select_direction(self, name: str | None) -> None:
        self.state.edit.selected = None if name is None else str(name)

    def compute_directions(self, n: int | None = None) -> None:
        """Fit directions for the loaded checkpoint in the background (written beside it)."""
        if self.model_info is None:
            self.error("load a checkpoint first")
            return
        if self.directions_pending:
            self.error("directions are already being computed")
            return
        n = int(n or self.directions_n)
        self._dir_version = self.worker.submit("directions", {"n": n})
        self.note(f"computing directions from {n} samples ...")

    def curve_spec(self) -> dict | None:
        """The motion spec the selected direction's response curve is computed around (its own
        step removed), or None when there is nothing to compute."""
        name = self.state.edit.selected
        if self.directions is None or name not in self.directions.names or self.model_info is None:
            return None
        spec = motion_spec(self.state)
        spec["edit"]["steps"].pop(name, None)
        slots = self.state.edit.slots
        spec["edit"]["slots"] = None if slots is None else list(slots)  # the curve's slots too
        spec.pop("original", None)
        return spec

    def request_curve(self, force: bool = False) -> None:
        spec = self.curve_spec()
        if spec is None or self.worker is None or not self.want_map:
            return  # (want_map is off headless: no panel shows a curve there)
        name = self.state.edit.selected
        key = hashlib.sha1(json.dumps([name, spec], sort_keys=True).encode()).hexdigest()
        if key == self._curve_key and not force:
            return
        self._curve_key = key
        self._curve_version = self.worker.submit(
            "curve", {"name": name, "spec": spec, "radius": self.direction_radius(name), "steps": 9, "key": key})

    def live_score(self, name: str) -> float | None:
        """The shown motion's score of the attribute behind direction ``name``."""
        if self.motion is None or self.directions is None:
            return None
        return self.motion.scores.get(self.directions.attrs.get(name, name))

    def _on_curve(self, r) -> None:
        if r.version != self._curve_version:
            return
        if r.error:
            self.note(f"response curve: {r.error}")
            return
        self.curve = r.value

    def _on_directions(self, r) -> None:
        if r.version != self._dir_version:
            return
        if r.error:
            self.error(f"directions: {r.error}")
            return
        d = r.value
        self._set_directions(d)
        self.note(f"directions: {len(d.names)} fitted in {d.seconds:.0f} s, saved to {d.path}")
