"""InterFaceGAN-style linear SVM directions in latent space (MoDi reference §7.2).

A direction is the unit normal n̂ of a linear boundary n̂·w + offset = 0 separating
high-score from low-score latent codes; G(w + α n̂) should raise the attribute for α > 0.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

from modi.errors import ModiError
from modi.io.atomic import atomic_write_bytes

__all__ = ["Direction", "fit_direction", "score_normal", "orthogonalize", "cosine_matrix",
           "save_directions", "load_directions"]

_FORMAT = "modi-directions"
_VERSION = 1


@dataclass
class Direction:
    """Unit normal (D,) float32 of the boundary n̂·w + offset = 0; positive side = high score.

    A direction in W+ has a normal (L, D), one vector per synthesis slot, at Frobenius norm √L (a
    step α moves each slot by α on average); its boundary is measured on W codes through
    :attr:`w_normal`, the unit sum over slots (a W code sits in every slot).

    val_accuracy: held-out accuracy on the extreme samples; remaining_accuracy: accuracy on the
    middle samples labelled against the midpoint of the extreme scores (nan when none).
    """

    normal: np.ndarray
    offset: float
    val_accuracy: float
    remaining_accuracy: float
    n_train: int
    attr: str = ""
    metadata: dict = field(default_factory=dict)

    @property
    def w_normal(self) -> np.ndarray:
        """(D,) float64 unit: the normal itself in W, the normalised sum over slots in W+."""
        n = np.asarray(self.normal, dtype=np.float64)
        if n.ndim == 1:
            return n
        s = n.sum(0)
        return s / max(float(np.linalg.norm(s)), 1e-12)

    def distance(self, w) -> np.ndarray:
        """Signed distance to the boundary: w (N, D) or (D,) -> (N,) or scalar float64."""
        return np.asarray(w, dtype=np.float64) @ self.w_normal + self.offset


def _fit_linear(x: np.ndarray, y: np.ndarray, method: str, c: float) -> tuple[np.ndarray, float]:
    """Linear classifier on x (n, D) / y (n,) in {0, 1}; returns raw (coef (D,), intercept)."""
    mu = x.mean(0)
    xc = x - mu  # translation only: keeps the normal in latent space, makes the intercept cheap
    if method == "linear_svc":
        from sklearn.svm import LinearSVC
        clf = LinearSVC(C=c, dual=False, intercept_scaling=10.0, max_iter=10_000)
    elif method == "svc":
        from sklearn.svm import SVC
        clf = SVC(kernel="linear", C=c)
    else:
        raise ModiError(f"unknown SVM method {method!r} (use 'linear_svc' or 'svc')")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # liblinear convergence chatter
        clf.fit(xc, y)
    coef = np.asarray(clf.coef_, dtype=np.float64).ravel()
    return coef, float(clf.intercept_[0]) - float(coef @ mu)


def fit_direction(latents, scores, ratio: float = 0.2, val_fraction: float = 0.3,
                  seed: int = 0, attr: str = "", method: str = "linear_svc",
                  c: float = 1.0) -> Direction:
    """Fit the boundary between the top and bottom ``ratio`` of samples by score.

    latents (N, D), scores (N,). ratio ≤ 1 is a fraction of N per side, > 1 a count. Each
    side is split (1 − val_fraction)/val_fraction into train/validation (seeded). method:
    'linear_svc' (liblinear primal squared hinge, C=c; default: ~0.2 s at 4k×512 where
    libsvm's SVC needs ~90 s on overlapping classes) or 'svc' (SVC(kernel='linear'), the
    reference). Nothing is standardised; only the mean is subtracted internally and folded
    back into the offset, so n̂ and offset are in latent coordinates.
    """
    w, s, split = _extreme_split(latents, scores, ratio, val_fraction, seed)
    tr, y_tr = split["train"], split["y_train"]
    coef, icpt = _fit_linear(w[tr], y_tr, method, c)
    norm = np.linalg.norm(coef)
    if not norm > 0:
        raise ModiError("SVM returned a zero normal")
    normal, offset = coef / norm, icpt / norm
    return _direction(w, s, split, normal, offset, attr,
                      {"ratio": ratio, "val_fraction": val_fraction, "seed": seed, "method": method, "C": c})


def score_normal(latents, scores, normal, ratio: float = 0.2, val_fraction: float = 0.3, seed: int = 0,
                 attr: str = "") -> Direction:
    """A Direction for a given unit ``normal`` (D,) found some other way (e.g. from gradients),
    measured like :func:`fit_direction`: the same extreme-sample split; the offset is the
    threshold on n̂·w that best separates the training extremes; the same accuracies."""
    w, s, split = _extreme_split(latents, scores, ratio, val_fraction, seed)
    normal = np.asarray(normal, dtype=np.float64).ravel()
    if normal.shape != (w.shape[1],) or not np.linalg.norm(normal) > 0:
        raise ModiError(f"normal of shape {normal.shape} does not fit latents of dimension {w.shape[1]}")
    normal = normal / np.linalg.norm(normal)
    proj, y = w[split["train"]] @ normal, split["y_train"] > 0.5
    order = np.argsort(proj, kind="stable")
    # threshold between sorted[i-1] and sorted[i]: correct = lows below (i - positives among them) + highs above
    pos_below = np.r_[0, np.cumsum(y[order])]
    correct = (np.arange(len(y) + 1) - pos_below) + (y.sum() - pos_below)
    i = int(np.argmax(correct))
    ps = proj[order]
    cut = ps[0] - 1.0 if i == 0 else ps[-1] + 1.0 if i == len(ps) else 0.5 * (ps[i - 1] + ps[i])
    return _direction(w, s, split, normal, -float(cut), attr,
                      {"ratio": ratio, "val_fraction": val_fraction, "seed": seed, "method": "given"})


def _extreme_split(latents, scores, ratio: float, val_fraction: float, seed: int):
    """Validate (N, D) latents and (N,) scores; the top/bottom ``ratio`` split into seeded
    train/validation parts -> (w, s, {"train", "val", "mid" indices, "y_train", "y_val", "n"})."""
    w = np.asarray(latents, dtype=np.float64)
    s = np.asarray(scores, dtype=np.float64).reshape(-1)
    if w.ndim != 2 or len(w) != len(s):
        raise ModiError(f"latents (N, D) and scores (N,) expected, got {w.shape} and {s.shape}")
    if not (np.all(np.isfinite(w)) and np.all(np.isfinite(s))):
        raise ModiError("latents or scores contain NaN/inf")
    n = len(s)
    k = int(ratio) if ratio > 1 else int(round(ratio * n))
    k = min(k, n // 2)
    if k < 2:
        raise ModiError(f"too few samples per side ({k}) for N={n}, ratio={ratio}")
    order = np.argsort(s, kind="stable")
    neg, pos, mid = order[:k], order[-k:], order[k:n - k]
    if s[pos].min() <= s[neg].max():
        raise ModiError("top and bottom score groups overlap (scores nearly constant)")
    rng = np.random.default_rng(seed)
    n_val = int(round(val_fraction * k))
    if not 0 <= n_val < k:
        raise ModiError(f"val_fraction {val_fraction} leaves no training samples")
    pos, neg = rng.permutation(pos), rng.permutation(neg)
    tr = np.concatenate([pos[n_val:], neg[n_val:]])
    va = np.concatenate([pos[:n_val], neg[:n_val]])
    y_tr = np.r_[np.ones(k - n_val), np.zeros(k - n_val)]
    y_va = np.r_[np.ones(n_val), np.zeros(n_val)]
    return w, s, {"train": tr, "val": va, "mid": mid, "y_train": y_tr, "y_val": y_va, "n": n}


def _direction(w, s, split, normal, offset: float, attr: str, meta: dict) -> Direction:
    def acc(idx, y):
        return float(np.mean((w[idx] @ normal + offset > 0) == (y > 0.5))) if len(idx) else float("nan")

    mid, midpoint = split["mid"], 0.5 * (s.min() + s.max())
    return Direction(
        normal=np.asarray(normal, dtype=np.float32), offset=float(offset),
        val_accuracy=acc(split["val"], split["y_val"]), remaining_accuracy=acc(mid, s[mid] >= midpoint),
        n_train=int(len(split["train"])), attr=attr,
        metadata={**meta, "n_samples": split["n"], "score_midpoint": float(midpoint),
                  "train_accuracy": acc(split["train"], split["y_train"])})


def orthogonalize(direction: Direction, others: Iterable[Direction | np.ndarray],
                  tol: float = 1e-6) -> Direction:
    """Remove the span of the others' normals from direction.normal (Gram-Schmidt), renormalise.

    The others are orthonormalised first (dependent ones are skipped), so overlapping others
    are handled. offset and accuracies are kept from the input boundary;
    metadata['orthogonal_to'] lists the others' attrs.
    """
    n = direction.normal.astype(np.float64)
    basis: list[np.ndarray] = []
    names = []
    for o in others:
        v = np.asarray(o.normal if isinstance(o, Direction) else o, dtype=np.float64).ravel()
        if v.shape != n.shape:
            raise ModiError(f"direction dims differ: {v.shape} vs {n.shape}")
        names.append(o.attr if isinstance(o, Direction) else "")
        for b in basis:
            v = v - (v @ b) * b
        if np.linalg.norm(v) > tol:
            basis.append(v / np.linalg.norm(v))
    for b in basis:
        n = n - (n @ b) * b
    norm = np.linalg.norm(n)
    if norm < tol:
        raise ModiError(f"direction {direction.attr!r} lies in the span of the others")
    meta = dict(direction.metadata)
    meta["orthogonal_to"] = list(meta.get("orthogonal_to", [])) + names
    return replace(direction, normal=(n / norm).astype(np.float32), metadata=meta)


def cosine_matrix(directions: Sequence[Direction]) -> np.ndarray:
    """(K, K) float64 cosine similarities between the normals. With any W+ normal (L, D) among
    them, W normals count as the same vector in every slot."""
    if not directions:
        return np.zeros((0, 0))
    normals = [np.asarray(d.normal, dtype=np.float64) for d in directions]
    slots = {n.shape[0] for n in normals if n.ndim == 2}
    if len(slots) > 1:
        raise ModiError(f"W+ directions with different slot counts {sorted(slots)}")
    if slots:
        L = slots.pop()
        normals = [np.broadcast_to(n, (L, n.shape[-1])) for n in normals]
    m = np.stack([n.ravel() for n in normals])
    m /= np.linalg.norm(m, axis=1, keepdims=True)
    return m @ m.T


def save_directions(path, directions: Mapping[str, Direction]) -> None:
    """Write {name: Direction} as one .safetensors file, atomically (temp + os.replace).

    Normals are float32 tensors keyed by name; everything else is JSON in the safetensors
    header metadata under 'modi_directions'.
    """
    from safetensors.numpy import save
    tensors, meta = {}, {}
    for name, d in directions.items():
        tensors[name] = np.ascontiguousarray(d.normal, dtype=np.float32)
        meta[name] = {"offset": d.offset, "val_accuracy": d.val_accuracy,
                      "remaining_accuracy": d.remaining_accuracy, "n_train": d.n_train,
                      "attr": d.attr, "metadata": d.metadata}
    header = json.dumps({"format": _FORMAT, "version": _VERSION, "directions": meta},
                        default=lambda o: o.item() if isinstance(o, np.generic) else str(o))
    atomic_write_bytes(Path(path), save(tensors, metadata={"modi_directions": header}))


def load_directions(path) -> dict[str, Direction]:
    """Read a file written by :func:`save_directions`; raises ModiError naming the file."""
    from safetensors.numpy import load
    path = Path(path)
    try:
        raw = path.read_bytes()
        tensors = load(raw)
        hlen = int.from_bytes(raw[:8], "little")
        header = json.loads(raw[8:8 + hlen])["__metadata__"]["modi_directions"]
        info = json.loads(header)
    except Exception as e:  # OSError, JSON, KeyError and safetensors errors alike
        raise ModiError(f"{path}: not a readable directions file ({e})") from e
    if info.get("format") != _FORMAT:
        raise ModiError(f"{path}: unexpected format {info.get('format')!r}")
    out = {}
    for name, m in info["directions"].items():
        if name not in tensors:
            raise ModiError(f"{path}: metadata names {name!r} but no tensor holds it")
        out[name] = Direction(normal=tensors[name].astype(np.float32), offset=float(m["offset"]),
                              val_accuracy=float(m["val_accuracy"]),
                              remaining_accuracy=float(m["remaining_accuracy"]),
                              n_train=int(m["n_train"]), attr=m.get("attr", ""),
                              metadata=dict(m.get("metadata", {})))
    return out
