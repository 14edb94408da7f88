"""Which map points a filter keeps and which a box or lasso selects (pure numpy).

Filters come from the state's ``MapParams``: ``filter_actions`` (predicted-action names kept) and
``filter_attribute`` + ``filter_range`` (an attribute score's [lo, hi]).  Each applies only when the
map's ``MapMotion`` has its input (the classifier's actions, that attribute's scores); a filter
without its input keeps everything.  Points a filter drops are dimmed, not pickable, not selectable.

    keep = filter_mask(len(map.w), motion, ["walk"], "root_speed", [0.5, 2.0])  # (N,) bool or None
    sel = select_indices(map.coords, ("box", [0.1, 0.1], [0.4, 0.5]), keep)    # sorted map indices
"""

from __future__ import annotations

import numpy as np

from .mapgeo import in_box, in_polygon

DIM = 0.22  # colour factor of filtered-out points


def action_mask(motion, actions) -> np.ndarray | None:
    """(N,) bool: samples whose predicted action is one of ``actions`` (names); None without actions."""
    if actions is None or motion is None or not motion.has_actions:
        return None
    ids = [i for i, a in enumerate(motion.actions) if a in set(actions)]
    return np.isin(np.asarray(motion.pred), ids)


def range_mask(motion, attribute: str | None, rng) -> np.ndarray | None:
    """(N,) bool: samples whose ``attribute`` score lies in [lo, hi] (NaN: out); None without scores."""
    if attribute is None or rng is None or motion is None:
        return None
    from modi import ATTRIBUTE_ALIASES

    s = motion.scores.get(ATTRIBUTE_ALIASES.get(attribute, attribute))
    if s is None:
        return None
    s = np.asarray(s, np.float64)
    with np.errstate(invalid="ignore"):
        return (s >= float(rng[0])) & (s <= float(rng[1]))


def filter_mask(n: int, motion, actions=None, attribute=None, rng=None) -> np.ndarray | None:
    """(N,) bool of the points both filters keep, or None when no filter applies (see the module doc).
    ``motion`` (a MapMotion) is ignored unless it describes the same N samples."""
    if motion is None or motion.n != n:
        return None
    masks = [m for m in (action_mask(motion, actions), range_mask(motion, attribute, rng)) if m is not None]
    if not masks:
        return None
    return np.logical_and.reduce(masks)


def select_indices(coords, shape, keep=None) -> list[int]:
    """Sorted map indices inside ``shape`` and kept by ``keep`` (N,) bool (None: all).

    shape: ("box", corner (2,), corner (2,)) or ("lasso", polygon (M, 2)), map coordinates."""
    kind = shape[0]
    if kind == "box":
        inside = in_box(coords, np.asarray(shape[1], np.float64), np.asarray(shape[2], np.float64))
    elif kind == "lasso":
        inside = in_polygon(coords, shape[1])
    else:
        raise ValueError(f"selection shape {kind!r} is not 'box' or 'lasso'")
    if keep is not None:
        inside &= np.asarray(keep, bool)
    return [int(i) for i in np.flatnonzero(inside)]


def dimmed(colors, keep) -> np.ndarray:
    """colors (N, 3) with the points ``keep`` (N,) bool drops darkened (a copy); grey when colors is None."""
    keep = np.asarray(keep, bool)
    out = np.full((len(keep), 3), 0.7, np.float32) if colors is None else np.array(colors, np.float32)
    out[~keep] *= DIM
    return out
