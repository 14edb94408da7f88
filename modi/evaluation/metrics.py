"""Generation metrics on feature arrays (MoDi reference §8) and a foot-skate measure.

All feature inputs are 2-D arrays (N, D), converted to float64. Every routine is vectorised;
distance matrices are computed in row chunks so memory stays bounded for large N.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy import linalg

from modi.errors import ModiError

__all__ = ["fid", "kid", "precision_recall", "diversity", "multimodality", "foot_skate", "contact_speeds"]

_CHUNK = 2048  # rows per distance-matrix block
_KID_FULL_GRAM = 3072 ** 2  # largest N·N for which KID precomputes the full kernel matrices


def _as_feat(x, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 2 or a.shape[0] == 0:
        raise ModiError(f"{name}: expected a non-empty (N, D) feature array, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ModiError(f"{name}: features contain NaN or inf")
    return a


def _check_dims(a: np.ndarray, b: np.ndarray) -> None:
    if a.shape[1] != b.shape[1]:
        raise ModiError(f"feature dimensions differ: {a.shape[1]} vs {b.shape[1]}")


def _sq_dists(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Squared Euclidean distances (Na, Nb), clipped at 0."""
    d = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * (a @ b.T)
    return np.maximum(d, 0.0)


def fid(feat_a, feat_b, eps: float = 1e-6) -> float:
    """Fréchet distance between Gaussians fitted to two feature sets.

    FID = ‖μa − μb‖² + tr(Σa + Σb − 2 (Σa Σb)^½). feat_a (N, D), feat_b (M, D), N, M ≥ 2.
    When sqrtm is not finite, eps·I is added to both covariances and it is retried; the real part
    of the square root is used.
    """
    a, b = _as_feat(feat_a, "feat_a"), _as_feat(feat_b, "feat_b")
    _check_dims(a, b)
    if len(a) < 2 or len(b) < 2:
        raise ModiError("fid needs at least 2 samples per set")
    mu1, mu2 = a.mean(0), b.mean(0)
    s1, s2 = np.atleast_2d(np.cov(a, rowvar=False)), np.atleast_2d(np.cov(b, rowvar=False))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", linalg.LinAlgWarning)
        covmean = linalg.sqrtm(s1 @ s2)
        if not np.all(np.isfinite(covmean)):
            off = np.eye(s1.shape[0]) * eps
            covmean = linalg.sqrtm((s1 + off) @ (s2 + off))
    covmean = np.real(covmean)
    diff = mu1 - mu2
    return float(diff @ diff + np.trace(s1) + np.trace(s2) - 2.0 * np.trace(covmean))


def kid(feat_real, feat_gen, n_subsets: int = 100, subset_size: int = 1000, seed: int = 0
        ) -> tuple[float, float]:
    """Kernel Inception Distance: unbiased MMD² with k(x, y) = (⟨x, y⟩/d + 1)³.

    feat_real (N, D), feat_gen (M, D). Each of n_subsets draws subset_size rows (clipped to
    min(N, M); without replacement inside a subset, subsets independent) from both sets.
    Returns (mean, std) over the subsets; the mean may be slightly negative for equal
    distributions.
    """
    x, y = _as_feat(feat_real, "feat_real"), _as_feat(feat_gen, "feat_gen")
    _check_dims(x, y)
    m = int(min(subset_size, len(x), len(y)))
    if m < 2:
        raise ModiError("kid needs at least 2 samples per set")
    d, nx, ny = x.shape[1], len(x), len(y)
    rng = np.random.default_rng(seed)
    picks = [(rng.choice(nx, m, replace=False), rng.choice(ny, m, replace=False))
             for _ in range(n_subsets)]

    def k(a, b):
        return (a @ b.T / d + 1.0) ** 3

    if max(nx, ny) ** 2 <= _KID_FULL_GRAM:
        # Kernels over the full sets once; each subset sum is cᵀKc with 0/1 selectors c.
        kxx, kyy, kxy = k(x, x), k(y, y), k(x, y)
        cx, cy = np.zeros((n_subsets, nx)), np.zeros((n_subsets, ny))
        rows = np.arange(n_subsets)[:, None]
        cx[rows, np.stack([p[0] for p in picks])] = 1.0
        cy[rows, np.stack([p[1] for p in picks])] = 1.0
        sxx = (np.einsum("sn,sn->s", cx @ kxx, cx) - cx @ np.diag(kxx)) / (m * (m - 1))
        syy = (np.einsum("sn,sn->s", cy @ kyy, cy) - cy @ np.diag(kyy)) / (m * (m - 1))
        vals = sxx + syy - 2.0 * np.einsum("sn,sn->s", cx @ kxy, cy) / (m * m)
    else:
        vals = np.empty(n_subsets)
        for i, (ix, iy) in enumerate(picks):  # vectorised (m, m) kernels per subset
            xs, ys = x[ix], y[iy]
            kxx, kyy = k(xs, xs), k(ys, ys)
            sxx = (kxx.sum() - np.trace(kxx)) / (m * (m - 1))
            syy = (kyy.sum() - np.trace(kyy)) / (m * (m - 1))
            vals[i] = sxx + syy - 2.0 * k(xs, ys).mean()
    return float(vals.mean()), float(vals.std())


def _kth_radius_sq(a: np.ndarray, k: int) -> np.ndarray:
    """Squared distance of each row of a to its k-th non-self neighbour (self at index 0)."""
    out = np.empty(len(a))
    for s in range(0, len(a), _CHUNK):
        d = _sq_dists(a[s:s + _CHUNK], a)
        out[s:s + _CHUNK] = np.partition(d, k, axis=1)[:, k]
    return out


def _inside_any_ball(query: np.ndarray, centres: np.ndarray, radii_sq: np.ndarray) -> np.ndarray:
    """(Nq,) bool: query row lies within some centre's ball (distance ≤ radius)."""
    hit = np.empty(len(query), dtype=bool)
    for s in range(0, len(query), _CHUNK):
        d = _sq_dists(query[s:s + _CHUNK], centres)
        hit[s:s + _CHUNK] = (d <= radii_sq[None, :]).any(axis=1)
    return hit


def precision_recall(real, gen, k: int = 3, seed: int = 0) -> tuple[float, float]:
    """k-NN precision and recall (Kynkäänniemi et al.), as in MoDi's evaluation.

    Both sets are truncated to N = min(len(real), len(gen)) rows by a seeded random choice
    (the reference takes the first N). The radius of a sample is the distance to its k-th
    non-self neighbour within its own set. precision = fraction of gen rows inside some real
    ball; recall = fraction of real rows inside some gen ball. Requires N > k.
    """
    r, g = _as_feat(real, "real"), _as_feat(gen, "gen")
    _check_dims(r, g)
    n = min(len(r), len(g))
    if n <= k:
        raise ModiError(f"precision_recall needs more than k={k} samples per set, got {n}")
    rng = np.random.default_rng(seed)
    if len(r) > n:
        r = r[np.sort(rng.choice(len(r), n, replace=False))]
    if len(g) > n:
        g = g[np.sort(rng.choice(len(g), n, replace=False))]
    rad_r, rad_g = _kth_radius_sq(r, k), _kth_radius_sq(g, k)
    precision = _inside_any_ball(g, r, rad_r).mean()
    recall = _inside_any_ball(r, g, rad_g).mean()
    return float(precision), float(recall)


def diversity(feat, n_pairs: int = 200, seed: int = 0) -> float:
    """Mean Euclidean distance over n_pairs random index pairs (drawn with replacement)."""
    f = _as_feat(feat, "feat")
    rng = np.random.default_rng(seed)
    i, j = rng.integers(0, len(f), n_pairs), rng.integers(0, len(f), n_pairs)
    return float(np.linalg.norm(f[i] - f[j], axis=1).mean())


def multimodality(feat, labels, n_pairs: int = 20, seed: int = 0) -> float:
    """Mean within-label pair distance.

    feat (N, D), labels (N,) predicted class ids. For every label with ≥ 2 samples, n_pairs
    random pairs of distinct members are drawn; the per-label means are averaged.
    Returns nan when no label has 2 samples.
    """
    f = _as_feat(feat, "feat")
    lab = np.asarray(labels).reshape(-1)
    if len(lab) != len(f):
        raise ModiError(f"labels length {len(lab)} != number of features {len(f)}")
    rng = np.random.default_rng(seed)
    per_label = []
    for c in np.unique(lab):  # loop over classes only
        idx = np.flatnonzero(lab == c)
        if len(idx) < 2:
            continue
        a = rng.integers(0, len(idx), n_pairs)
        b = (a + rng.integers(1, len(idx), n_pairs)) % len(idx)  # distinct from a
        per_label.append(np.linalg.norm(f[idx[a]] - f[idx[b]], axis=1).mean())
    return float(np.mean(per_label)) if per_label else float("nan")


def foot_skate(foot_pos, contact, fps: float = 30.0, threshold: float = 0.5,
               horizontal: bool = True, toe_pos=None) -> float:
    """Mean foot speed (cm/s) while the foot is labelled in contact (:func:`contact_speeds`).
    Returns 0.0 when no pair is in contact."""
    speeds = contact_speeds(foot_pos, contact, fps, threshold, horizontal, toe_pos)
    return float(speeds.mean()) if speeds.size else 0.0


def contact_speeds(foot_pos, contact, fps: float = 30.0, threshold: float = 0.5,
                   horizontal: bool = True, toe_pos=None) -> np.ndarray:
    """Foot speeds (cm/s) of every (foot, frame) pair labelled in contact, flat (N,).

    foot_pos (B, T, F, 3) in metres, Y-up (F = 2 feet); contact (B, T, F) bool or in [0, 1].
    speed(t) = ‖p(t) − p(t−1)‖·fps·100 for t ≥ 1, using only the horizontal (x, z) components
    when horizontal=True. With toe_pos (B, T, F, 3) a foot's speed is the slower of its ankle and
    its toe: the planted point (a stance rolls from heel to toe). A (foot, t) pair counts when
    contact > threshold at BOTH t−1 and t.
    """
    p = np.asarray(foot_pos, dtype=np.float64)
    c = np.asarray(contact, dtype=np.float64)
    if p.ndim != 4 or p.shape[-1] != 3 or c.shape != p.shape[:-1]:
        raise ModiError(f"foot_skate: expected foot_pos (B,T,F,3) and contact (B,T,F), "
                        f"got {p.shape} and {c.shape}")
    if p.shape[1] < 2:
        return np.zeros(0)
    speed = _speed(p, fps, horizontal)
    if toe_pos is not None:
        speed = np.minimum(speed, _speed(np.asarray(toe_pos, dtype=np.float64).reshape(p.shape), fps, horizontal))
    on = (c[:, 1:] > threshold) & (c[:, :-1] > threshold)
    return speed[on]


def _speed(p: np.ndarray, fps: float, horizontal: bool) -> np.ndarray:
    """(B, T-1, F) cm/s of positions p (B, T, F, 3) metres."""
    v = np.diff(p, axis=1)
    if horizontal:
        v = v[..., [0, 2]]
    return np.linalg.norm(v, axis=-1) * fps * 100.0


def root_speed(root_pos, fps: float = 30.0) -> float:
    """Mean horizontal root speed (m/s): root_pos (B, T, 3) metres, Y-up; mean over motions and
    frames of ‖(x, z)(t) − (x, z)(t−1)‖·fps. The classifier features are root-relative, so this
    is the one number that shows whether a set travels (walks, runs) as much as the data."""
    p = np.asarray(root_pos, dtype=np.float64)
    if p.ndim != 3 or p.shape[-1] != 3:
        raise ModiError(f"root_speed: expected root_pos (B,T,3), got {p.shape}")
    if p.shape[1] < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(p[..., [0, 2]], axis=1), axis=-1).mean() * fps)


def joint_accel(joints, fps: float = 30.0) -> np.ndarray:
    """Per-motion mean joint acceleration (m/s²) of root-relative positions: joints (B, T, J, 3)
    metres, joint 0 the root -> (B,). ‖p(t+1) − 2p(t) + p(t−1)‖·fps², averaged over frames and
    joints. Jitter (frame-to-frame noise the data does not have) raises it; the classifier
    features, the FID and the foot metrics hide it only in part."""
    p = np.asarray(joints, dtype=np.float64)
    if p.ndim != 4 or p.shape[-1] != 3:
        raise ModiError(f"joint_accel: expected joints (B,T,J,3), got {p.shape}")
    if p.shape[1] < 3:
        return np.zeros(len(p))
    rel = p - p[:, :, :1]
    return np.linalg.norm(np.diff(rel, n=2, axis=1), axis=-1).mean(axis=(1, 2)) * fps ** 2
