"""Latent-map embeddings in a separate, pre-warmed process (UMAP/t-SNE hold the GIL for seconds).

Why a server: a fresh process pays ~20 s of numba compilation on its first UMAP call (~50 s more
when umap-learn builds its approximate k-NN graph with pynndescent, i.e. for N ≥ 4096).  So the
server (1) computes the exact k-NN graph itself with numpy and hands it to UMAP as
``precomputed_knn`` and (2) compiles everything once at start-up on a tiny warm-up set, while the
explorer is still loading the model and showing the PCA view.

Protocol (JSON lines): requests on stdin ``{"id", "in", "out", "method", "seed"}`` (IN.npy (N, D)
float32 -> OUT.npy (N, 2) coordinates in [0.05, 0.95]²); replies on stdout ``{"ready": true}``
once warm, then per request ``{"id", "p", "msg"}`` progress lines and ``{"id", "done": true}`` or
``{"id", "error": text}``.

    python -m explorer.embedder --serve          # what the worker runs
    python -m explorer.embedder IN OUT METHOD SEED
"""

from __future__ import annotations

import json
import os
import re
import sys
import time
import warnings

import numpy as np

N_NEIGHBORS, MIN_DIST = 15, 0.1


def _say(**msg) -> None:
    sys.stdout.write(json.dumps(msg) + "\n")
    sys.stdout.flush()


def exact_knn(x: np.ndarray, k: int, chunk: int = 1024) -> tuple[np.ndarray, np.ndarray]:
    """Exact Euclidean k nearest neighbours (self first): indices (N, k) int32, distances (N, k)."""
    x = np.asarray(x, np.float32)
    sq = np.einsum("ij,ij->i", x, x)
    idx = np.empty((len(x), k), np.int32)
    dst = np.empty((len(x), k), np.float32)
    for s in range(0, len(x), chunk):
        d2 = sq[s:s + chunk, None] + sq[None] - 2.0 * (x[s:s + chunk] @ x.T)
        np.maximum(d2, 0.0, out=d2)
        rows = np.arange(len(d2))
        d2[rows, s + rows] = -1.0  # self first
        part = np.argpartition(d2, k - 1, axis=1)[:, :k]
        order = np.argsort(np.take_along_axis(d2, part, 1), axis=1)
        idx[s:s + chunk] = np.take_along_axis(part, order, 1)
        dst[s:s + chunk] = np.sqrt(np.maximum(np.take_along_axis(d2, idx[s:s + chunk], 1), 0.0))
    return idx, dst


class _TqdmSink:
    """A file for tqdm that turns 'n/total' bar updates into progress lines."""

    def __init__(self, rid, lo: float, hi: float):
        self.rid, self.lo, self.hi, self.last = rid, lo, hi, -1.0

    def write(self, text: str) -> None:
        m = re.findall(r"(\d+)/(\d+)", text)
        if m:
            n, total = map(int, m[-1])
            f = self.lo + (self.hi - self.lo) * n / max(total, 1)
            if f - self.last >= 0.02:
                self.last = f
                _say(id=self.rid, p=round(f, 3), msg=f"umap: optimising layout, epoch {n}/{total}")

    def flush(self) -> None:
        pass


def umap_embed(x: np.ndarray, seed: int, rid=None) -> np.ndarray:
    import umap

    x = np.asarray(x, np.float32)
    k = min(N_NEIGHBORS, len(x) - 1)
    if rid is not None:
        _say(id=rid, p=0.05, msg=f"umap: exact {k}-NN graph of {len(x)} latents")
    knn = exact_knn(x, k)
    kw = dict(n_neighbors=k, min_dist=MIN_DIST, n_components=2, random_state=seed, low_memory=True,
              n_jobs=1, precomputed_knn=knn)
    if rid is not None:
        kw.update(verbose=False, tqdm_kwds={"disable": False, "file": _TqdmSink(rid, 0.25, 0.98),
                                            "mininterval": 0.25})
        _say(id=rid, p=0.2, msg="umap: fuzzy graph + spectral init")
    import inspect
    if "compatibility_layout" in inspect.signature(umap.UMAP).parameters:
        kw["compatibility_layout"] = True
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return umap.UMAP(**kw).fit_transform(x)


def embed(x: np.ndarray, method: str, seed: int = 0, rid=None) -> np.ndarray:
    """(N, D) -> (N, 2) float32 in [0.05, 0.95]² (UMAP here; t-SNE/PCA via modi.latent.map)."""
    from modi import embed_latents as lm_embed
    from modi import fit_unit_square

    if method == "umap" and len(x) >= 5 and np.ptp(x, axis=0).any():
        return fit_unit_square(np.asarray(umap_embed(x, seed, rid), np.float64), 0.05)
    report = (lambda f, m: _say(id=rid, p=f, msg=m)) if rid is not None else None
    return lm_embed(x, method, seed=seed, progress=report)


def warm_up() -> None:
    """Compile UMAP's numba kernels on a tiny random set (same dtypes as the real data)."""
    try:
        x = np.random.default_rng(0).normal(size=(200, 16)).astype(np.float32)
        umap_embed(x, 0)
    except ImportError:
        pass


def serve() -> int:
    t0 = time.perf_counter()
    warm_up()
    _say(ready=True, seconds=round(time.perf_counter() - t0, 2))
    for line in sys.stdin:
        if not line.strip():
            continue
        req = json.loads(line)
        rid = req.get("id")
        try:
            xy = embed(np.load(req["in"], allow_pickle=False), req["method"], int(req.get("seed", 0)), rid)
            tmp = req["out"] + ".partial.npy"
            np.save(tmp, np.asarray(xy, np.float32))
            os.replace(tmp, req["out"])
            _say(id=rid, done=True)
        except Exception as exc:  # reported to the worker, which shows it in the status bar
            _say(id=rid, error=f"{type(exc).__name__}: {exc}")
    return 0


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if args == ["--serve"]:
        return serve()
    if len(args) != 4:
        print("usage: python -m explorer.embedder --serve | IN.npy OUT.npy METHOD SEED", file=sys.stderr)
        return 2
    src, dst, method, seed = args
    np.save(dst, embed(np.load(src, allow_pickle=False), method, int(seed), rid=0))
    return 0


if __name__ == "__main__":
    sys.exit(main())
