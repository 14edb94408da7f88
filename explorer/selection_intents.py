"""Map selection intents (``ctl.selection``): box / lasso selection of map points, the filters
(predicted action, attribute range), and what a selection does: 'crowd from selection' (exactly
the selected samples' W, one character each) and the gallery window of their motions.

Everything is in ``state.map`` (selection, filters, gallery) and ``state.crowd`` (members and
their W), so a saved state reproduces it; ``explorer.map_select`` holds the maths.
"""

from __future__ import annotations

import numpy as np

from . import params as P
from .map_select import filter_mask, select_indices
from .mapgeo import nearest_allowed
from .state import encode_w

_KEEP = object()  # set_filter: leave this filter as it is


class SelectionIntents:
    def __init__(self, host):
        self.host = host  # explorer.controller.Controller (its map, map_motion, state)
        self._mask_key = None  # (filters, map, map motion) the cached mask was made for
        self._mask = None
        self._n_before = P.CROWD_N.default  # the crowd size before 'crowd from selection'
        self.version = 0  # +1 whenever the selection or the filters change (the map texture redraws)

    # ------------------------------------------------------------------ filters
    def mask(self) -> np.ndarray | None:
        """(N,) bool of the points the filters keep, None when none applies (cached)."""
        h, m = self.host, self.host.state.map
        if h.map is None:
            return None
        rng = None if m.filter_range is None else tuple(m.filter_range)
        key = (None if m.filter_actions is None else tuple(m.filter_actions), m.filter_attribute, rng)
        last = self._mask_key
        if last is None or last[0] != key or last[1] is not h.map or last[2] is not h.map_motion:
            self._mask_key = (key, h.map, h.map_motion)
            self._mask = filter_mask(len(h.map.w), h.map_motion, m.filter_actions, m.filter_attribute, rng)
        return self._mask

    def kept(self, i: int) -> bool:
        keep = self.mask()
        return keep is None or bool(keep[int(i)])

    def set_filter(self, actions=_KEEP, attribute=_KEEP, rng=_KEEP) -> None:
        """Filter by predicted actions (a list of names; None: all), by an attribute's score range
        (attribute name, [lo, hi]; rng None: off).  The selection loses the points filtered out."""
        trial = self.host.state.copy()
        t = trial.map
        if actions is not _KEEP:
            t.filter_actions = None if actions is None else [str(a) for a in actions]
        if attribute is not _KEEP:
            t.filter_attribute = attribute
        if rng is not _KEEP:
            t.filter_range = None if rng is None else [float(rng[0]), float(rng[1])]
        if t.filter_attribute is None:
            t.filter_range = None
        if not self.host.accepts(trial):
            return
        m = self.host.state.map
        m.filter_actions, m.filter_attribute, m.filter_range = t.filter_actions, t.filter_attribute, t.filter_range
        self.version += 1
        if m.selection:
            self.set([i for i in m.selection if self.kept(i)])

    def toggle_action(self, name: str) -> None:
        """Keep or drop one predicted action (starting from all of the map's actions)."""
        mm, m = self.host.map_motion, self.host.state.map
        every = list(mm.actions) if mm is not None and mm.has_actions else []
        kept = list(every if m.filter_actions is None else m.filter_actions)
        kept = [a for a in kept if a != name] if name in kept else kept + [name]
        self.set_filter(actions=None if every and set(kept) >= set(every) else [a for a in every if a in kept])

    def clear_filters(self) -> None:
        self.set_filter(actions=None, attribute=None, rng=None)

    def pick(self, xy, radius: float) -> int | None:
        """The kept map point within ``radius`` of xy (map coordinates), else None."""
        h = self.host
        if h.map is None:
            return None
        keep = self.mask()
        if keep is None:
            i, d = h.map.nearest(np.asarray(xy, np.float64).reshape(2), 1)
            i, d = int(i[0]), float(d[0])
        else:
            i, d = nearest_allowed(h.map.coords, xy, keep)
        return i if i is not None and d <= radius else None

    # ------------------------------------------------------------------ selection
    def set(self, indices) -> None:
        """Select these map indices (kept, existing, unique, sorted); an empty list clears."""
        h, m = self.host, self.host.state.map
        n = 0 if h.map is None else len(h.map.w)
        sel = sorted({int(i) for i in indices if 0 <= int(i) < n and self.kept(int(i))})[:P.MAP_N.hi]
        m.selection = sel or None
        self.version += 1
        if not sel:
            m.gallery = False

    def box(self, a, b) -> None:
        """Select the kept points in the box with corners a, b (map coordinates)."""
        if self.host.map is not None:
            self.set(select_indices(self.host.map.coords, ("box", a, b), self.mask()))

    def lasso(self, polygon) -> None:
        """Select the kept points inside the closed polygon (M, 2) (map coordinates)."""
        if self.host.map is not None:
            self.set(select_indices(self.host.map.coords, ("lasso", polygon), self.mask()))

    def clear(self) -> None:
        self.set([])

    def indices(self) -> list[int]:
        """The selection, limited to the shown map's points."""
        h, sel = self.host, self.host.state.map.selection or []
        n = 0 if h.map is None else len(h.map.w)
        return [i for i in sel if i < n]

    # ------------------------------------------------------------------ actions
    def crowd(self) -> None:
        """Crowd from selection: the selected samples' W, one character each (at most CROWD_N.hi), in
        the crowd's layout; the first is the current latent."""
        h = self.host
        sel = self.indices()[:P.CROWD_N.hi]
        if not sel:
            h.error("select map points first (Shift+drag: box, Ctrl+drag: lasso)")
            return
        c = h.state.crowd
        if c.members is None:
            self._n_before = c.n
        c.members, c.members_w, c.n = list(sel), encode_w(h.map.w[sel]), len(sel)
        h.state.latent = h._map_latent(sel[0])
        h.state.map.selected, h.state.map.cluster = sel[0], None
        if h.state.view != "single":
            h.state.view = "single"
        extra = len(self.indices()) - len(sel)
        if extra > 0:
            h.note(f"crowd: the first {len(sel)} of {len(sel) + extra} selected samples (the crowd maximum)")
        h.mark_click()

    def clear_crowd(self) -> None:
        """Back to the jittered crowd of the size it had before."""
        c = self.host.state.crowd
        if c.members is not None:
            c.members = c.members_w = None
            c.n = P.CROWD_N.clamp(self._n_before)

    def set_gallery(self, on: bool) -> None:
        """Open or close the gallery of the selection's motions."""
        if on and not self.indices():
            self.host.error("select map points first (Shift+drag: box, Ctrl+drag: lasso)")
            return
        self.host.state.map.gallery = bool(on)
