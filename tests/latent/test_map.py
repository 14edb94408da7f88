import time

import numpy as np
import pytest

from modi.errors import ModiError
from modi.latent import map as L


def _blobs(n=240, d=32, centres=4, seed=0):
    rng = np.random.default_rng(seed)
    c = 10 * rng.standard_normal((centres, d))
    lab = np.arange(n) % centres
    return (c[lab] + rng.standard_normal((n, d))).astype(np.float32), lab


def _in_unit(xy, margin=0.05):
    return xy.min() >= margin - 1e-6 and xy.max() <= 1 - margin + 1e-6


def test_pca_shape_range_and_progress():
    w, _ = _blobs()
    calls = []
    xy = L.embed_latents(w, "pca", progress=lambda f, m: calls.append(f))
    assert xy.shape == (240, 2) and xy.dtype == np.float32 and _in_unit(xy)
    assert np.isclose(xy.min(), 0.05, atol=1e-6) or np.isclose(xy.max(), 0.95, atol=1e-6)
    assert calls[0] == 0.0 and calls[-1] == 1.0
    assert np.array_equal(L.embed_latents(np.ones((5, 4)), "pca"), np.full((5, 2), 0.5, np.float32))
    with pytest.raises(ModiError):
        L.embed_latents(w, "mds")


def test_tsne_small():
    w, _ = _blobs(n=60, d=8)
    xy = L.embed_latents(w, "tsne")
    assert xy.shape == (60, 2) and _in_unit(xy)


def test_cluster_count():
    w, lab = _blobs()
    labels = L.cluster_latents(w, k=4)
    assert labels.shape == (240,) and len(np.unique(labels)) == 4
    # well separated blobs are recovered exactly (up to renaming)
    assert all(len(np.unique(labels[lab == c])) == 1 for c in range(4))
    assert len(np.unique(L.cluster_latents(w[:3], k=8))) <= 3


def _map():
    w, _ = _blobs()
    return L.build(w, np.arange(1000, 1240), "pca", k=4)


def test_nearest_and_blend_and_members():
    m = _map()
    i, d = m.nearest(m.coords[17])
    assert i.shape == (1,) and i[0] == 17 and d[0] == pytest.approx(0.0, abs=1e-7)
    i, d = m.nearest(m.coords[[3, 5]], k=3)
    assert i.shape == (2, 3) and list(i[:, 0]) == [3, 5] and np.all(np.diff(d, axis=1) >= 0)
    assert np.allclose(m.blend_at(m.coords[17]), m.w[17], atol=1e-5)
    b = m.blend_at(m.coords[17] + 1e-3)
    assert b.shape == (32,) and b.dtype == np.float32
    near = m.nearest(m.coords[17] + 1e-3, k=8)[0]
    lo, hi = m.w[near].min(0), m.w[near].max(0)
    assert np.all(b >= lo - 1e-5) and np.all(b <= hi + 1e-5)
    mem = [m.members(c) for c in range(4)]
    assert sum(len(x) for x in mem) == 240 and np.all(m.labels[mem[2]] == 2)


def test_cache_round_trip_and_corruption(tmp_path):
    m = _map()
    key = L.map_cache_key("abc123", 240, 0, "pca", 4, 0.7)
    assert key == L.map_cache_key("abc123", 240, 0, "pca", 4, 0.7)
    assert key != L.map_cache_key("abc123", 240, 0, "pca", 4, 1.0)
    assert key != L.map_cache_key("abd123", 240, 0, "pca", 4, 0.7)
    assert L.load_cached_map(tmp_path, key) is None
    path = L.save_cached_map(tmp_path / "maps", key, m)
    assert sorted(p.name for p in path.parent.iterdir()) == [path.name]
    back = L.load_cached_map(tmp_path / "maps", key)
    for f in ("w", "seeds", "coords", "labels"):
        assert np.array_equal(getattr(back, f), getattr(m, f))
    assert (back.method, back.k) == ("pca", 4)
    path.write_bytes(path.read_bytes()[:200])            # truncated file
    assert L.load_cached_map(tmp_path / "maps", key) is None
    path.write_bytes(b"not a zip at all")
    assert L.load_cached_map(tmp_path / "maps", key) is None
    L.save_cached_map(tmp_path / "maps", key, m)             # overwriting repairs it
    assert L.load_cached_map(tmp_path / "maps", key) is not None


@pytest.mark.slow
def test_umap_300():
    w, lab = _blobs(n=300, d=32, centres=3)
    t0 = time.perf_counter()
    xy = L.embed_latents(w, "umap", seed=0)
    assert xy.shape == (300, 2) and _in_unit(xy)
    # blobs stay separated: each point's map neighbour shares its blob
    m = L.MapData(w, np.arange(300), xy, lab, "umap", 3)
    i, _ = m.nearest(xy, k=2)
    assert np.mean(lab[i[:, 1]] == lab) > 0.95
    print(f"umap 300 points: {time.perf_counter() - t0:.1f} s")
