"""Where latents sit on the 2-D map: markers for the current W, A, B and the A→B path.

A W that is not a map sample is placed at the inverse-distance-weighted mean of the map positions
of its k nearest samples in W space (t-SNE has no transform, UMAP's costs seconds and would move
with every new point, and this works for every method).  A W+ (e.g. an imported BVH's encoding)
is placed by the mean of its slots: the map shows single W's, and the mean is the W+ closest to
them in the least-squares sense.
"""

from __future__ import annotations

import numpy as np

from .state import decode_w


def project(map_data, w: np.ndarray, k: int = 8) -> np.ndarray:
    """(M, D) or (D,) latents -> (M, 2) / (2,) map coordinates."""
    q = np.atleast_2d(np.asarray(w, np.float32))
    x = map_data.w
    d2 = (q * q).sum(1)[:, None] + (x * x).sum(1)[None] - 2.0 * q @ x.T
    d = np.sqrt(np.maximum(d2, 0.0))
    k = min(k, len(x))
    idx = np.argpartition(d, k - 1, axis=1)[:, :k]
    dk = np.take_along_axis(d, idx, 1)
    wt = 1.0 / np.maximum(dk, 1e-9)
    wt[dk < 1e-5 * (1.0 + np.sqrt((q * q).sum(1, keepdims=True)))] = 1e12  # on a sample: snap to it
    xy = (wt[..., None] * map_data.coords[idx]).sum(1) / wt.sum(1, keepdims=True)
    return xy[0] if np.ndim(w) == 1 else xy


class Projector:
    """Caches projections per map (they are recomputed only when the latents change)."""

    def __init__(self):
        self.map = None
        self._cache: dict = {}

    def clear(self) -> None:
        self.map, self._cache = None, {}

    def set_map(self, map_data) -> None:
        if map_data is not self.map:
            self.map, self._cache = map_data, {}

    def latent_w(self, lat) -> np.ndarray | None:
        """W of a state Latent if it can be known without the model (stored W or a map seed)."""
        if lat is None:
            return None
        if lat.w is not None:
            w = decode_w(lat.w)
            d = self.map.w.shape[1] if self.map is not None else len(w)
            if len(w) > d and len(w) % d == 0:  # a W+: its mean W
                w = w.reshape(-1, d).mean(0)
            return w
        m = self.map
        if m is not None and lat.seed is not None and lat.seed < len(m.seeds) and m.seeds[lat.seed] == lat.seed:
            return m.w[lat.seed]
        return None

    def _xy(self, lat, fallback_w=None):
        if lat is not None and lat.map_xy is not None:
            return tuple(lat.map_xy)
        w = self.latent_w(lat)
        if w is None:
            w = fallback_w
        if w is None or self.map is None or len(w) != self.map.w.shape[1]:
            return None
        key = np.asarray(w, np.float32).tobytes()
        if key not in self._cache:
            if len(self._cache) > 256:
                self._cache.clear()
            self._cache[key] = tuple(float(v) for v in project(self.map, w))
        return self._cache[key]

    def markers(self, state, motion) -> dict:
        out = {"current": None, "a": None, "b": None, "path": None}
        if self.map is None:
            return out
        it = state.interp
        out["a"], out["b"] = self._xy(it.a), self._xy(it.b)
        shown = None if motion is None else np.asarray(motion.main_w, np.float32).mean(0)
        if state.view in ("single", "psi_strip"):
            out["current"] = self._xy(state.latent, shown)
        elif shown is not None:
            out["current"] = self._xy(None, shown)
        wa, wb = self.latent_w(it.a), self.latent_w(it.b)
        if wa is not None and wb is not None and len(wa) == self.map.w.shape[1]:
            key = ("path", wa.tobytes(), wb.tobytes())
            if key not in self._cache:
                ts = np.linspace(0, 1, 17)[:, None]
                pts = project(self.map, (1 - ts) * wa[None] + ts * wb[None])
                pts[0], pts[-1] = out["a"] or pts[0], out["b"] or pts[-1]
                self._cache[key] = pts
            out["path"] = self._cache[key]
        return out


# ----------------------------------------------------------------------------------- selection shapes
def in_box(coords, a, b) -> np.ndarray:
    """(N,) bool: which points (N, 2) lie in the axis-aligned box with corners a and b (2,), edges included."""
    p = np.asarray(coords, np.float64).reshape(-1, 2)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    return np.all((p >= lo) & (p <= hi), axis=1)


def in_polygon(coords, poly) -> np.ndarray:
    """(N,) bool: which points (N, 2) lie inside the closed polygon (M, 2) (even-odd rule, so a
    self-crossing lasso keeps what it encloses an odd number of times); fewer than 3 vertices: none."""
    p = np.asarray(coords, np.float64).reshape(-1, 2)
    v = np.asarray(poly, np.float64).reshape(-1, 2)
    inside = np.zeros(len(p), bool)
    if len(v) < 3:
        return inside
    x, y = p[:, 0], p[:, 1]
    for (x0, y0), (x1, y1) in zip(v, np.roll(v, -1, axis=0)):
        crosses = (y0 > y) != (y1 > y)  # the edge spans the point's height (half-open: vertices count once)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
        inside ^= crosses & (x < xc)
    return inside


def nearest_allowed(coords, xy, allowed=None) -> tuple[int | None, float]:
    """(index, distance) of the point (N, 2) nearest xy (2,) among ``allowed`` (N,) bool (None: all);
    (None, inf) when none is allowed."""
    p = np.asarray(coords, np.float64).reshape(-1, 2)
    d = np.hypot(p[:, 0] - float(xy[0]), p[:, 1] - float(xy[1]))
    if allowed is not None:
        d = np.where(np.asarray(allowed, bool), d, np.inf)
    if not len(d) or not np.isfinite(d.min()):
        return None, float("inf")
    i = int(np.argmin(d))
    return i, float(d[i])
