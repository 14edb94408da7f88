"""How the latent map is coloured and labelled (pure numpy): per-point colours, legends, cluster
labels and the NMI of clusters with predicted actions.

Colour modes: ``cluster`` (K-means id, the scene's palette, as the character is tinted),
``attribute`` (one attribute score through viridis, clipped at its 1st/99th percentiles) and
``action`` (the evaluation classifier's predicted action, a 20-colour categorical palette).  Their
inputs come from ``MapMotion``: what the map job measured of every sample's motion.  A mode whose
input is missing (no classifier for this skeleton, motions still being synthesised) falls back to
cluster colours and says why in ``Legend.note``.

    col = colouring(map_data, motion, "attribute", "root_speed")
    col.colors  # (N, 3) float32 in [0, 1]; col.legend.vmin / vmax; col.labels: "walk 72%" per cluster
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

MODES = ("cluster", "attribute", "action")
SPACES = ("w", "classifier", "attributes")  # what the map embeds and clusters
SPACE_NAMES = {"w": "W", "classifier": "classifier features", "attributes": "attribute scores"}
PREVIEW_GREY = 0.7  # points before their colour is known

_VIRIDIS = np.array([
    [0.267, 0.005, 0.329], [0.282, 0.095, 0.417], [0.279, 0.175, 0.483], [0.259, 0.252, 0.525],
    [0.230, 0.322, 0.546], [0.199, 0.388, 0.555], [0.173, 0.449, 0.558], [0.149, 0.508, 0.557],
    [0.128, 0.567, 0.551], [0.121, 0.626, 0.533], [0.158, 0.684, 0.502], [0.246, 0.739, 0.452],
    [0.369, 0.789, 0.383], [0.516, 0.831, 0.294], [0.678, 0.864, 0.190], [0.846, 0.887, 0.100],
    [0.993, 0.906, 0.144]], np.float32)  # matplotlib's viridis at 17 stops (≤ 0.021 off between them)
_TAB20 = np.array([
    [0.122, 0.467, 0.706], [1.0, 0.498, 0.055], [0.173, 0.627, 0.173], [0.839, 0.153, 0.157],
    [0.580, 0.404, 0.741], [0.549, 0.337, 0.294], [0.890, 0.467, 0.761], [0.498, 0.498, 0.498],
    [0.737, 0.741, 0.133], [0.090, 0.745, 0.812], [0.682, 0.780, 0.910], [1.0, 0.733, 0.471],
    [0.596, 0.875, 0.541], [1.0, 0.596, 0.588], [0.773, 0.690, 0.835], [0.769, 0.612, 0.580],
    [0.969, 0.714, 0.824], [0.780, 0.780, 0.780], [0.859, 0.859, 0.553], [0.620, 0.855, 0.898]],
    np.float32)  # matplotlib's tab20, the dark half first


# ----------------------------------------------------------------------------------- what motions do
@dataclass(eq=False)
class MapMotion:
    """Per-sample measurements of the map's N motions (seeds 0..N−1, W untruncated).

    pred (N,) int32 predicted action ids into ``actions`` and features (N, F) float32 classifier
    features, both None without a usable classifier (``note`` says why); scores: attribute name ->
    (N,) float32."""

    ckpt_hash: str
    n: int
    actions: list = field(default_factory=list)
    pred: np.ndarray | None = None
    features: np.ndarray | None = None
    scores: dict = field(default_factory=dict)
    note: str = ""
    classifier: str = ""  # digest of the classifier file ('' without one)
    seconds: float = 0.0

    @property
    def has_actions(self) -> bool:
        return self.pred is not None and len(self.actions) > 0

    def space(self, name: str) -> np.ndarray | None:
        """(N, D) float32 data of map space ``name`` ('classifier' or 'attributes'), None if missing.

        Attribute scores are z-scored per attribute (constant ones become 0) so none dominates."""
        if name == "classifier":
            return None if self.features is None else np.asarray(self.features, np.float32)
        if name == "attributes" and self.scores:
            x = np.nan_to_num(np.stack([np.asarray(v, np.float64) for v in self.scores.values()], 1))
            sd = x.std(0)
            return ((x - x.mean(0)) / np.where(sd > 0, sd, 1.0)).astype(np.float32)
        return None


# ----------------------------------------------------------------------------------- colour maps
def viridis(t) -> np.ndarray:
    """t (...) in [0, 1] (clipped; NaN -> 0) -> (..., 3) float32 viridis colours."""
    t = np.nan_to_num(np.clip(np.asarray(t, np.float32), 0.0, 1.0))
    x = t * (len(_VIRIDIS) - 1)
    i = np.minimum(x.astype(np.int64), len(_VIRIDIS) - 2)
    f = (x - i)[..., None]
    return (_VIRIDIS[i] * (1 - f) + _VIRIDIS[i + 1] * f).astype(np.float32)


def categorical(k: int) -> np.ndarray:
    """(k, 3) float32: tab20, then golden-ratio hues past 20."""
    import colorsys

    out = np.zeros((max(int(k), 1), 3), np.float32)
    for i in range(len(out)):
        out[i] = _TAB20[i] if i < len(_TAB20) else colorsys.hsv_to_rgb((i * 0.618034) % 1.0, 0.6, 0.9)
    return out


def _cluster_palette(k: int) -> np.ndarray:
    from .scene_build import cluster_colors  # the character's tint for its cluster

    return np.asarray(cluster_colors(k), np.float32)


# ----------------------------------------------------------------------------------- legends, labels
@dataclass
class Legend:
    """What the colours mean. Categorical modes list ``entries`` (name, rgb, count); the attribute
    mode has a colour ``bar`` (M, 3) from ``vmin`` (left) to ``vmax`` (right) and the scores'
    ``data_min`` / ``data_max``.  ``note`` explains a fallback or a pending input."""

    mode: str
    title: str
    entries: list = field(default_factory=list)
    vmin: float | None = None
    vmax: float | None = None
    data_min: float | None = None
    data_max: float | None = None
    bar: np.ndarray | None = None
    note: str = ""


@dataclass
class ClusterLabel:
    """A K-means cluster's majority predicted action and its share of the cluster (purity)."""

    cluster: int
    xy: tuple  # map position of the label: the member nearest the members' mean
    action: str
    purity: float
    size: int

    @property
    def text(self) -> str:
        return f"{self.action} {self.purity:.0%}"


def cluster_labels(coords, clusters, pred, actions) -> list[ClusterLabel]:
    """One label per non-empty cluster: majority of ``pred`` (ids into ``actions``) and purity.

    coords (N, 2), clusters (N,), pred (N,) ints.  Ties go to the lower action id."""
    coords, clusters, pred = np.asarray(coords, np.float64), np.asarray(clusters), np.asarray(pred)
    out = []
    for c in np.unique(clusters):
        idx = np.flatnonzero(clusters == c)
        counts = np.bincount(pred[idx], minlength=len(actions))
        a = int(counts.argmax())
        pts = coords[idx]
        anchor = pts[np.argmin(((pts - pts.mean(0)) ** 2).sum(1))]
        name = actions[a] if a < len(actions) else str(a)
        out.append(ClusterLabel(int(c), (float(anchor[0]), float(anchor[1])), name, counts[a] / len(idx), len(idx)))
    return out


def spread_labels(xy, wh, gap: float = 1.0, x_range=None) -> np.ndarray:
    """Label centres xy (K, 2) with box sizes wh (K, 2), in pixels with y down, moved down just
    enough that no two boxes overlap (top to bottom, each below the placed ones it would hit);
    x_range (lo, hi) first keeps every box inside those columns."""
    xy, wh = np.array(xy, np.float64).reshape(-1, 2), np.asarray(wh, np.float64).reshape(-1, 2)
    if x_range is not None and len(xy):
        xy[:, 0] = np.maximum(np.minimum(xy[:, 0], x_range[1] - wh[:, 0] / 2), x_range[0] + wh[:, 0] / 2)
    placed: list[int] = []
    for i in np.argsort(xy[:, 1], kind="stable"):
        hit = True
        while hit:  # y only grows, so each placed box pushes at most once
            hit = False
            for j in placed:
                half = (wh[i] + wh[j]) / 2 + gap
                if abs(xy[i, 0] - xy[j, 0]) < half[0] and abs(xy[i, 1] - xy[j, 1]) < half[1]:
                    xy[i, 1], hit = xy[j, 1] + half[1], True
        placed.append(int(i))
    return xy


def nmi(a, b) -> float:
    """Normalised mutual information of two labelings (arithmetic mean of the entropies, as
    sklearn's ``normalized_mutual_info_score``); 1.0 when both put everything in one class."""
    a, b = np.asarray(a).reshape(-1), np.asarray(b).reshape(-1)
    if len(a) != len(b):
        raise ValueError(f"nmi: labelings of different lengths {len(a)} and {len(b)}")
    _, ai = np.unique(a, return_inverse=True)
    _, bi = np.unique(b, return_inverse=True)
    na, nb = (int(ai.max()) + 1, int(bi.max()) + 1) if len(a) else (0, 0)
    if na == nb and na <= 1:
        return 1.0
    p = np.zeros((na, nb))
    np.add.at(p, (ai.ravel(), bi.ravel()), 1.0)
    p /= len(a)
    pa, pb = p.sum(1), p.sum(0)
    nz = p > 0
    mi = float(max((p[nz] * np.log(p[nz] / np.outer(pa, pb)[nz])).sum(), 0.0))
    if mi == 0.0:
        return 0.0
    ha, hb = -(pa[pa > 0] * np.log(pa[pa > 0])).sum(), -(pb[pb > 0] * np.log(pb[pb > 0])).sum()
    return float(mi / ((ha + hb) / 2.0))


# ----------------------------------------------------------------------------------- colouring
@dataclass
class Colouring:
    """colors (N, 3) float32, or None while points have no colour yet (PCA preview, cluster mode);
    ``mode`` is the mode shown (a fallback when the chosen one lacks its input)."""

    mode: str
    colors: np.ndarray | None
    legend: Legend
    labels: list = field(default_factory=list)


def attribute_colours(scores, name: str) -> tuple[np.ndarray, Legend]:
    """Viridis colours (N, 3) of scores (N,) between their 1st and 99th percentiles, and the legend."""
    s = np.asarray(scores, np.float64)
    fin = s[np.isfinite(s)]
    if not len(fin):
        fin = np.zeros(1)
    lo, hi = (float(v) for v in np.percentile(fin, [1.0, 99.0]))
    t = (s - lo) / (hi - lo) if hi > lo else np.full(len(s), 0.5)
    leg = Legend("attribute", name, vmin=lo, vmax=hi, data_min=float(fin.min()), data_max=float(fin.max()),
                 bar=viridis(np.linspace(0.0, 1.0, 64)))
    return viridis(t), leg


def action_colours(pred, actions) -> tuple[np.ndarray, Legend]:
    """Categorical colours (N, 3) of predicted actions and the legend (actions present, most common first)."""
    pred = np.asarray(pred, np.int64)
    pal = categorical(len(actions))
    counts = np.bincount(pred, minlength=len(actions))
    order = [int(i) for i in np.argsort(-counts, kind="stable") if counts[i] > 0]
    leg = Legend("action", "predicted action",
                 entries=[(actions[i], tuple(float(v) for v in pal[i]), int(counts[i])) for i in order])
    return pal[pred], leg


def colouring(map_data, motion: MapMotion | None, mode: str, attribute: str = "", clustered: bool = True,
              palette=None) -> Colouring:
    """Colours, legend and cluster labels of map_data's N points in ``mode`` (see the module doc).

    motion: MapMotion of the same N samples, or None (not computed yet); clustered: False while the
    labels are placeholders (PCA preview); palette(k) -> (k, 3) cluster colours (default: the scene's)."""
    if mode not in MODES:
        raise ValueError(f"colour mode {mode!r} is not one of {', '.join(MODES)}")
    n = len(map_data.labels)
    if motion is not None and motion.n != n:
        motion = None
    note = ""
    if mode == "attribute":
        scores = None if motion is None else motion.scores.get(attribute)
        if scores is not None:
            cols, leg = attribute_colours(scores, attribute)
            return Colouring(mode, cols, leg, _labels(map_data, motion, clustered))
        note = ("the motions' attribute scores are being computed" if motion is None
                else f"no scores of {attribute!r} for this model")
    elif mode == "action":
        if motion is not None and motion.has_actions:
            cols, leg = action_colours(motion.pred, motion.actions)
            return Colouring(mode, cols, leg, _labels(map_data, motion, clustered))
        note = ("the motions' actions are being classified" if motion is None
                else f"action colouring off: {motion.note or 'no classifier'}")
    k = int(map_data.labels.max()) + 1 if n else 1
    if not clustered:
        return Colouring("cluster", None, Legend("cluster", "clusters pending", note=note))
    pal = (palette or _cluster_palette)(k)
    counts = np.bincount(map_data.labels, minlength=k)
    leg = Legend("cluster", f"K-means cluster (k={k})", note=note,
                 entries=[(str(c), tuple(float(v) for v in pal[c]), int(counts[c])) for c in range(k)])
    return Colouring("cluster", pal[map_data.labels].astype(np.float32), leg, _labels(map_data, motion, clustered))


def _labels(map_data, motion, clustered) -> list[ClusterLabel]:
    if not clustered or motion is None or not motion.has_actions:
        return []
    return cluster_labels(map_data.coords, map_data.labels, motion.pred, motion.actions)
