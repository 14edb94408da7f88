"""The 2-D map of latent space: embedding, clustering, lookup and an on-disk cache.

Embeddings are normalised into [margin, 1 − margin]² with one uniform scale (the aspect ratio
is kept). Heavy dependencies (sklearn, umap-learn) are imported lazily.
"""

from __future__ import annotations

import hashlib
import inspect
import logging
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
from scipy.spatial import cKDTree

from modi.errors import ModiError
from modi.io.atomic import atomic_path

__all__ = ["embed_latents", "cluster_latents", "build", "MapData", "map_cache_key", "load_cached_map", "save_cached_map"]

log = logging.getLogger(__name__)
Progress = Callable[[float, str], None]
METHODS = ("pca", "umap", "tsne")
_CACHE_VERSION = 1


def fit_unit_square(xy: np.ndarray, margin: float) -> np.ndarray:
    """Uniformly scale/centre (N, 2) into [margin, 1 − margin]²; degenerate -> 0.5."""
    lo, hi = xy.min(0), xy.max(0)
    span = float((hi - lo).max())
    if not span > 0:
        return np.full(xy.shape, 0.5, dtype=np.float32)
    out = 0.5 + (xy - 0.5 * (lo + hi)) / span * (1.0 - 2.0 * margin)
    return out.astype(np.float32)


def embed_latents(w, method: str = "pca", seed: int = 0, progress: Progress | None = None,
          margin: float = 0.05, n_neighbors: int = 15, min_dist: float = 0.1,
          perplexity: float = 30.0) -> np.ndarray:
    """Embed latents w (N, D) to (N, 2) float32 in [margin, 1 − margin]².

    method: 'pca' (sklearn PCA), 'umap' (umap-learn, n_neighbors/min_dist, low_memory) or
    'tsne' (sklearn TSNE, init='pca', perplexity clipped to (N − 1)/3). progress(fraction,
    message) is called at the start and end of each stage. umap/tsne need N ≥ 5.
    """
    x = np.asarray(w, dtype=np.float32)
    if x.ndim != 2 or len(x) == 0 or not np.all(np.isfinite(x)):
        raise ModiError(f"embed_latents: expected finite (N, D) latents, got shape {x.shape}")
    if method not in METHODS:
        raise ModiError(f"embed_latents: unknown method {method!r}; use one of {METHODS}")
    report = progress or (lambda f, m: None)
    n = len(x)
    report(0.0, f"{method}: embedding {n} latents")
    if n == 1 or not np.ptp(x, axis=0).any():
        xy = np.zeros((n, 2))
    elif method == "pca" or x.shape[1] < 2:
        from sklearn.decomposition import PCA
        comps = min(2, x.shape[1], n)
        xy = np.zeros((n, 2))
        xy[:, :comps] = PCA(n_components=comps, random_state=seed).fit_transform(x)
    else:
        if n < 5:
            raise ModiError(f"embed_latents: {method} needs at least 5 points, got {n}")
        if method == "umap":
            import umap  # slow import (numba)
            report(0.1, "umap: fitting (first call compiles numba kernels)")
            kw = dict(n_neighbors=min(n_neighbors, n - 1), min_dist=min_dist, n_components=2,
                      random_state=seed, low_memory=True, n_jobs=1)
            if "compatibility_layout" in inspect.signature(umap.UMAP).parameters:
                kw["compatibility_layout"] = True  # umap-learn ≥ 0.6: keep the 0.5 pipeline
            model = umap.UMAP(**kw)
            xy = model.fit_transform(x)
        else:
            from sklearn.manifold import TSNE
            report(0.1, "tsne: fitting")
            xy = TSNE(n_components=2, init="pca", random_state=seed,
                      perplexity=min(perplexity, (n - 1) / 3.0)).fit_transform(x)
    out = fit_unit_square(np.asarray(xy, dtype=np.float64), margin)
    report(1.0, f"{method}: done")
    return out


def cluster_latents(w, k: int = 8, seed: int = 0) -> np.ndarray:
    """K-means labels (N,) int32 of latents w (N, D); k is clipped to N."""
    from sklearn.cluster import KMeans
    x = np.asarray(w, dtype=np.float32)
    if x.ndim != 2 or len(x) == 0:
        raise ModiError(f"cluster_latents: expected (N, D) latents, got shape {x.shape}")
    km = KMeans(n_clusters=max(1, min(int(k), len(x))), n_init="auto", random_state=seed)
    return km.fit_predict(x).astype(np.int32)


@dataclass(eq=False)
class MapData:
    """A computed map: w (N, D) float32, seeds (N,) int64, coords (N, 2) float32 in [0, 1]²,
    labels (N,) int32 cluster ids, the embedding method, the cluster count k and the space that
    was embedded and clustered ('w', or e.g. 'classifier' for features of the samples' motions)."""

    w: np.ndarray
    seeds: np.ndarray
    coords: np.ndarray
    labels: np.ndarray
    method: str
    k: int
    space: str = "w"
    _tree: cKDTree | None = field(default=None, init=False, repr=False)

    def __post_init__(self):
        self.w = np.asarray(self.w, dtype=np.float32)
        self.seeds = np.asarray(self.seeds, dtype=np.int64).reshape(-1)
        self.coords = np.asarray(self.coords, dtype=np.float32)
        self.labels = np.asarray(self.labels, dtype=np.int32).reshape(-1)
        self.method, self.k, self.space = str(self.method), int(self.k), str(self.space)
        n = len(self.w)
        if (self.w.ndim != 2 or n == 0 or self.coords.shape != (n, 2)
                or len(self.seeds) != n or len(self.labels) != n):
            raise ModiError(f"MapData: inconsistent shapes w {self.w.shape}, seeds "
                            f"{self.seeds.shape}, coords {self.coords.shape}, "
                            f"labels {self.labels.shape}")

    @property
    def tree(self) -> cKDTree:
        if self._tree is None:
            self._tree = cKDTree(self.coords.astype(np.float64))
        return self._tree

    def nearest(self, xy, k: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """Indices and distances of the k nearest samples in map coordinates.

        xy (2,) -> (k,), (k,); xy (M, 2) -> (M, k), (M, k). k is clipped to N.
        """
        q = np.asarray(xy, dtype=np.float64)
        single = q.ndim == 1
        k = max(1, min(int(k), len(self.coords)))
        d, i = self.tree.query(np.atleast_2d(q), k=list(range(1, k + 1)))
        i, d = i.astype(np.int64), d.astype(np.float64)
        return (i[0], d[0]) if single else (i, d)

    def blend_at(self, xy, k: int = 8, eps: float = 1e-9) -> np.ndarray:
        """(D,) float32 inverse-distance-weighted mean of the k nearest samples' w.

        On (within eps of) a sample, that sample's w is returned.
        """
        i, d = self.nearest(np.asarray(xy, dtype=np.float64).reshape(2), k)
        if d[0] < eps:
            return self.w[i[0]].copy()
        wt = 1.0 / d
        return (wt @ self.w[i].astype(np.float64) / wt.sum()).astype(np.float32)

    def members(self, cluster_id: int) -> np.ndarray:
        """Indices (n,) int64 of the samples in cluster cluster_id."""
        return np.flatnonzero(self.labels == cluster_id)


def build(w, seeds, method: str = "pca", k: int = 8, seed: int = 0,
          progress: Progress | None = None, x=None, space: str = "w") -> MapData:
    """Embedding + K-means clusters into a MapData, both computed on x (N, F) (default: the
    latents w themselves); ``space`` names what x is."""
    x = w if x is None else x
    coords = embed_latents(x, method, seed=seed, progress=progress)
    return MapData(w, seeds, coords, cluster_latents(x, k, seed), method, k, space)


# ----------------------------------------------------------------------------------- cache
def map_cache_key(ckpt_hash: str, n: int, seed: int, method: str, k: int, truncation: float,
                  space: str = "w", extra: str = "") -> str:
    """Filename-safe key identifying a map: '<method>-n<n>-k<k>-<digest>' for a map of W,
    '<method>-<space>-n<n>-k<k>-<digest>' for another space (``extra``, e.g. the digest of the
    classifier whose features were mapped, goes into the digest)."""
    spec = f"v{_CACHE_VERSION}|{ckpt_hash}|{int(n)}|{int(seed)}|{method}|{int(k)}|{float(truncation)!r}"
    name = re.sub(r"[^A-Za-z0-9]", "", method)
    if space != "w":
        spec += f"|{space}|{extra}"
        name += "-" + re.sub(r"[^A-Za-z0-9]", "", space)
    digest = hashlib.sha256(spec.encode()).hexdigest()[:16]
    return f"{name}-n{int(n)}-k{int(k)}-{digest}"


def _cache_path(cache_dir, key: str) -> Path:
    if not re.fullmatch(r"[A-Za-z0-9._-]+", key):
        raise ModiError(f"invalid cache key {key!r}")
    return Path(cache_dir) / f"map-{key}.npz"


def save_cached_map(cache_dir, key: str, data: MapData) -> Path:
    """Write data to <cache_dir>/map-<key>.npz atomically (temp file + os.replace)."""
    path = _cache_path(cache_dir, key)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, w=data.w, seeds=data.seeds, coords=data.coords, labels=data.labels,
                 method=np.array(data.method), k=np.array(data.k), space=np.array(data.space), key=np.array(key),
                 version=np.array(_CACHE_VERSION))
    return path


def load_cached_map(cache_dir, key: str) -> MapData | None:
    """The cached MapData for key, or None when absent, unreadable, corrupt or stale."""
    path = _cache_path(cache_dir, key)
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["key"]) != key or int(z["version"]) != _CACHE_VERSION:
                return None
            space = str(z["space"]) if "space" in z.files else "w"
            return MapData(z["w"], z["seeds"], z["coords"], z["labels"], str(z["method"]), int(z["k"]), space)
    except Exception as e:  # corrupt zip, missing member, bad shapes: a cache miss
        log.warning("ignoring unreadable map cache %s: %s", path, e)
        return None
