"""Import intents (``ctl.imports``): bring your own BVH (worker job 'import'), pick its 64-frame
window, show the original beside / over the reconstruction, reuse its W+ as the current latent or
as endpoint A / B."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from modi import ModiError

from .intents import Host
from .params import OPT_STEPS, WINDOW_START
from .requests import IMPORT_METHODS, IMPORT_WINDOW, ClipInfo, ImportRequest, ImportResult
from .state import IMPORT_VIEWS, Imported, Latent, encode_w


class ImportIntents:
    def __init__(self, host: Host):
        self.host = host
        self.method = IMPORT_METHODS[0]  # the inversion of the next import
        self.encoder_path = ""  # '' = look for one (explorer.imports.encoder_candidates)
        self.opt_steps: int = OPT_STEPS.default  # Adam steps of the optimisation-based inversion
        self.clip_info: ClipInfo | None = None  # of state.imported
        self.last_result: ImportResult | None = None  # the last import (method, note, seconds, fit)
        self._version = 0  # of the newest import request
        self._clip_info_needed: str | bool = False  # 'info' | 'encode' once the checkpoint is in

    def set_options(self, method: str | None = None, encoder: str | None = None, steps: int | None = None) -> None:
        """Inversion for the next import: 'auto' | 'encoder' | 'optimisation', an encoder file
        ('' = look for one), Adam steps of the optimisation."""
        if method is not None:
            if method not in IMPORT_METHODS:
                raise ModiError(f"import method must be one of {', '.join(IMPORT_METHODS)}")
            self.method = method
        if encoder is not None:
            self.encoder_path = str(encoder)
        if steps is not None:
            self.opt_steps = OPT_STEPS.clamp(steps)

    @property
    def pending(self) -> bool:
        w = self.host.worker
        return w is not None and w.busy("import")

    def import_bvh(self, path, window_start: int = 0) -> None:
        """Read, map, cut and encode a BVH in the worker; the result becomes the current latent."""
        h = self.host
        text = str(path).strip() if path is not None else ""
        if not text:
            h.error("import: type the path of a .bvh file (or drop one onto the window)")
            return
        p = Path(text).expanduser()
        if not p.is_file():
            h.error(f"import: {p}: no such file")
            return
        if p.suffix.lower() != ".bvh":
            h.error(f"import: {p.name} is not a .bvh file")
            return
        if h.model_info is None:
            h.error("import: load a checkpoint first")
            return
        if self.method not in IMPORT_METHODS:
            raise ModiError(f"import method must be one of {', '.join(IMPORT_METHODS)}")
        req = ImportRequest(str(p.resolve()), WINDOW_START.clamp(window_start), self.method,
                            self.encoder_path.strip(), OPT_STEPS.clamp(self.opt_steps))
        self._version = h.worker.submit_request(req)
        h.note(f"importing {p.name} (frames {req.start}..{req.start + IMPORT_WINDOW - 1}) ...")

    def set_window(self, start: int) -> None:
        """Encode another window of the imported clip (applied when the result arrives)."""
        h = self.host
        im = h.state.imported
        if im is None:
            h.error("import a BVH first")
            return
        if self.clip_info is not None:
            start = int(np.clip(start, 0, self.clip_info.max_start))
        if int(start) == im.window_start and not self.pending:
            return
        self.import_bvh(im.path, int(start))

    def set_view(self, mode: str) -> None:
        """The original 'side_by_side', 'overlay' (a ghost on the reconstruction) or 'hidden'."""
        if mode not in IMPORT_VIEWS:
            raise ModiError(f"import view must be one of {', '.join(IMPORT_VIEWS)}, got {mode!r}")
        if self.host.state.imported is None:
            self.host.error("import a BVH first")
            return
        self.host.state.imported.view_mode = mode

    def latent(self) -> Latent | None:
        """The imported window's W+ as a latent (None before an import)."""
        im = self.host.state.imported
        if im is None or im.w is None:
            return None
        return Latent(seed=None, w=im.w, label=f"imported {im.label}")

    def use(self, which: str = "current") -> None:
        """The imported clip's W+ as the current latent or as endpoint A / B."""
        h = self.host
        lat = self.latent()
        if lat is None:
            h.error("import a BVH first")
            return
        if which in ("A", "B"):
            h.set_endpoint(which, lat)
            return
        st = h.state
        st.latent = lat
        st.map.selected = st.map.cluster = None
        if st.view not in ("single", "psi_strip"):
            st.view = "single"
        h.mark_click()

    def clear(self) -> None:
        self.host.state.imported, self.clip_info = None, None

    # ------------------------------------------------------------------ controller hooks
    def state_loaded(self) -> None:
        """A state file replaced the state: its clip's length is read once the checkpoint is in."""
        self.clip_info = None
        self._clip_info_needed = "info" if self.host.state.imported is not None else False

    def checkpoint_loaded(self, changed: bool) -> None:
        """A checkpoint came in; the imported W+ belongs to the one it was encoded with."""
        if self.host.state.imported is not None:
            self._clip_info_needed = "encode" if changed else "info"

    def request_clip_info(self) -> None:
        """After a state or checkpoint load, once the checkpoint is in: read the imported clip's
        length (for the window slider), or encode it again when the checkpoint changed."""
        h = self.host
        im = h.state.imported
        if not self._clip_info_needed or h.model_info is None or h.worker.busy("load"):
            return
        need, self._clip_info_needed = self._clip_info_needed, False
        if im is None:
            return
        if need == "encode":
            h.note("the checkpoint changed: encoding the imported clip again")
            self.import_bvh(im.path, im.window_start)
            return
        self._version = h.worker.submit_request(ImportRequest(im.path, im.window_start, encode=False))

    def on_result(self, r) -> None:
        """An 'import' result (explorer.worker.Result of an ImportResult)."""
        h = self.host
        if r.version != self._version:
            return  # an older import (a newer window or file was asked for since)
        if r.error:
            h.error(f"import: {r.error}")
            return
        res = r.value
        self.clip_info = res.info
        if res.w_plus is None:
            return
        self.last_result = res
        info, st = res.info, h.state
        prev = st.imported
        mode = prev.view_mode if prev is not None and prev.path == info.path else "side_by_side"
        label = f"{info.name} [{res.start}-{res.start + IMPORT_WINDOW - 1}] ({res.method})"
        w = encode_w(np.asarray(res.w_plus, np.float32).reshape(-1))
        st.imported = Imported(path=info.path, window_start=res.start, view_mode=mode, w=w, method=res.method,
                               label=label)
        self.use("current")
        if st.psi != 1.0:
            st.psi = 1.0
            h.note("ψ set to 1: the reconstruction is shown untruncated")
        if res.note:
            h.note(res.note)
        length = f"{info.n_frames} frames at 30 fps" + (
            f" (resampled from {info.source_frames} at {info.source_fps:g} fps)" if abs(info.source_fps - 30) > 1e-3
            else "")
        h.note(f"imported {label} of {length} in {res.seconds:.1f} s")
