"""Small looping motions of map samples for the hover tooltip and the gallery (``ctl.previews``).

Widgets say what they would draw (``want``) and read what is there (``get``); once per frame
``request()`` asks the worker (job ``preview``, a lane of its own) for the wanted samples it lacks,
most urgent first, at most ``batch`` per request so a hover never waits behind a whole gallery.
Figures are kept by map index in an LRU of ``capacity`` entries (re-hovering is instant) and
dropped when the map's W change.  A preview is the sample as the map holds it (ψ = 1, the W its
colours and scores were measured on).
"""

from __future__ import annotations

import time
from collections import OrderedDict

import numpy as np

from .requests import PreviewRequest
from .stickfig import bones, figure_frames

CAPACITY = 64  # figures kept (≥ the gallery's GALLERY_MAX plus hovers)
BATCH = 6  # samples per request
STALE_S = 10.0  # a request unanswered this long is asked again (e.g. the model process was restarted)
GALLERY_MAX = 36  # motions the gallery grid plays at once


class Previews:
    """See the module docstring; ``host`` is the controller (its map, worker, model_info, note)."""

    def __init__(self, host, capacity: int = CAPACITY, batch: int = BATCH):
        self.host, self.capacity, self.batch = host, int(capacity), int(batch)
        self.bones: np.ndarray | None = None  # (B, 2) child, parent
        self._figs: OrderedDict[int, np.ndarray] = OrderedDict()  # map index -> (T, J, 2) unit box, y down
        self._want: list[int] = []
        self._inflight: tuple = ()
        self._inflight_t = 0.0
        self._version = 0
        self._gen = 0  # +1 whenever the cache is cleared: older results are stale
        self._req_gen: dict[int, int] = {}
        self._w: np.ndarray | None = None
        self.requested_at: dict[int, float] = {}  # map index -> perf_counter() of its request
        self.seconds: list[float] = []  # worker time of each request
        self.error = ""

    # ------------------------------------------------------------------ cache
    def clear(self) -> None:
        self._figs.clear()
        self._inflight, self._gen, self._w = (), self._gen + 1, None
        self.requested_at.clear()

    def set_map(self, map_data) -> None:
        """Keep the figures while the map's W stay the same (its PCA, cluster and final stages)."""
        w = None if map_data is None else map_data.w
        if w is self._w:
            return
        if self._w is None or w is None or w.shape != self._w.shape or not np.array_equal(w, self._w):
            self.clear()
        self._w = w

    def get(self, i: int) -> np.ndarray | None:
        """The figure (T, J, 2) of map sample i, or None (not here yet); marks it recently used."""
        fig = self._figs.get(int(i))
        if fig is not None:
            self._figs.move_to_end(int(i))
        return fig

    def __contains__(self, i: int) -> bool:
        return int(i) in self._figs

    def __len__(self) -> int:
        return len(self._figs)

    def _store(self, i: int, fig: np.ndarray) -> None:
        self._figs[int(i)] = fig
        self._figs.move_to_end(int(i))
        while len(self._figs) > self.capacity:
            self._figs.popitem(last=False)

    # ------------------------------------------------------------------ requests
    def want(self, indices) -> None:
        """Samples a widget would draw this frame, most urgent first (the hovered point before a gallery)."""
        for i in np.atleast_1d(np.asarray(indices, np.int64)).tolist():
            if i not in self._want:
                self._want.append(int(i))

    def missing(self) -> list[int]:
        """Wanted samples not in the cache, most urgent first (valid map indices only)."""
        m = self.host.map
        n = 0 if m is None else len(m.w)
        return [i for i in self._want if 0 <= i < n and i not in self._figs]

    def request(self) -> None:
        """Once per frame: ask for the next batch of wanted, missing figures (unless already asked)."""
        h = self.host
        todo = self.missing()[:self.batch]
        self._want = []
        if not todo or h.worker is None or h.model_info is None:
            return
        if set(todo) <= set(self._inflight) and time.perf_counter() - self._inflight_t < STALE_S:
            return
        self.set_map(h.map)
        ws = np.ascontiguousarray(h.map.w[todo], np.float32)
        self._version = h.worker.submit_request(PreviewRequest(ws, tuple(todo)))
        self._req_gen[self._version] = self._gen
        now = time.perf_counter()
        self._inflight, self._inflight_t = tuple(todo), now
        for i in todo:
            self.requested_at[i] = now

    def on_result(self, r) -> None:
        gen = self._req_gen.pop(r.version, None)
        if r.version == self._version:
            self._inflight = ()
        if r.error:
            if r.error != self.error:
                self.error = r.error
                self.host.error(f"preview: {r.error}")
            return
        if gen != self._gen:
            return  # made for a map that is gone
        res = r.value
        self.bones = bones(res.parents)
        for i, joints in zip(res.keys, res.joints):
            self._store(int(i), figure_frames(joints))
        self.seconds.append(float(res.seconds))

    @property
    def pending(self) -> bool:
        return bool(self._inflight)
