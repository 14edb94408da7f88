import time

import numpy as np
import pytest

from modi.errors import ModiError
from modi.evaluation.metrics import diversity, fid, foot_skate, kid, multimodality, precision_recall, root_speed


def _exact_gaussian(rng, n, mean, std):
    """Samples whose empirical mean/covariance are exactly mean, diag(std²)."""
    z = rng.standard_normal((n, len(mean)))
    z -= z.mean(0)
    l = np.linalg.cholesky(np.cov(z, rowvar=False))
    z = z @ np.linalg.inv(l).T
    return z * std + mean


def test_fid_self_zero_and_monotone_in_shift():
    rng = np.random.default_rng(0)
    a = rng.standard_normal((500, 8))
    assert abs(fid(a, a)) < 1e-6
    vals = [fid(a, a + s) for s in (0.0, 0.5, 1.0, 2.0, 4.0)]
    assert all(x < y for x, y in zip(vals, vals[1:]))
    # pure shift: FID = ‖shift‖²
    assert fid(a, a + 1.0) == pytest.approx(8.0, rel=1e-6)


def test_fid_closed_form_diagonal():
    rng = np.random.default_rng(1)
    m1, s1 = np.array([0.0, 1.0, -2.0, 0.5]), np.array([1.0, 2.0, 0.5, 1.5])
    m2, s2 = np.array([1.0, 1.0, 0.0, 0.0]), np.array([2.0, 1.0, 0.5, 3.0])
    a, b = _exact_gaussian(rng, 3000, m1, s1), _exact_gaussian(rng, 2000, m2, s2)
    expect = np.sum((m1 - m2) ** 2) + np.sum((s1 - s2) ** 2)
    assert fid(a, b) == pytest.approx(expect, rel=1e-6, abs=1e-6)


def test_fid_rank_deficient_is_finite():
    rng = np.random.default_rng(2)
    a = np.zeros((50, 6)); a[:, 0] = rng.standard_normal(50)
    b = np.zeros((60, 6)); b[:, 1] = rng.standard_normal(60)
    assert np.isfinite(fid(a, b))


def test_kid_same_vs_shifted():
    rng = np.random.default_rng(3)
    a, b = rng.standard_normal((1500, 16)), rng.standard_normal((1500, 16))
    m_same, s_same = kid(a, b, n_subsets=20, subset_size=500)
    m_shift, _ = kid(a, b + 1.0, n_subsets=20, subset_size=500)
    assert abs(m_same) < 0.05 and s_same >= 0
    assert m_shift > 1.0 and m_shift > 20 * abs(m_same)


def test_kid_full_gram_matches_per_subset(monkeypatch):
    import modi.evaluation.metrics as M
    rng = np.random.default_rng(11)
    a, b = rng.standard_normal((300, 8)), rng.standard_normal((250, 8)) + 0.3
    fast = kid(a, b, n_subsets=10, subset_size=100, seed=3)
    monkeypatch.setattr(M, "_KID_FULL_GRAM", 0)
    slow = kid(a, b, n_subsets=10, subset_size=100, seed=3)
    assert fast == pytest.approx(slow, rel=1e-9, abs=1e-12)


def test_kid_clips_subset_size():
    rng = np.random.default_rng(4)
    m, s = kid(rng.standard_normal((30, 4)), rng.standard_normal((40, 4)), n_subsets=5)
    assert np.isfinite(m) and np.isfinite(s)


def test_precision_recall_identical_sets():
    rng = np.random.default_rng(5)
    a = rng.standard_normal((400, 8))
    assert precision_recall(a, a.copy()) == (1.0, 1.0)


def test_precision_recall_tight_subset_cluster():
    rng = np.random.default_rng(6)
    real = rng.standard_normal((600, 4))
    gen = real[0] + 0.01 * rng.standard_normal((600, 4))  # collapsed mode inside the data
    p, r = precision_recall(real, gen)
    assert p > 0.9 and r < 0.1


def test_precision_recall_truncates_unequal_sizes():
    rng = np.random.default_rng(7)
    p, r = precision_recall(rng.standard_normal((300, 4)), rng.standard_normal((200, 4)))
    assert 0.0 <= p <= 1.0 and 0.0 <= r <= 1.0
    with pytest.raises(ModiError):
        precision_recall(np.zeros((3, 2)), np.zeros((3, 2)))


def test_precision_recall_speed_2000():
    rng = np.random.default_rng(8)
    a, b = rng.standard_normal((2000, 256)), rng.standard_normal((2000, 256))
    t0 = time.perf_counter()
    precision_recall(a, b)
    assert time.perf_counter() - t0 < 3.0  # typically well under 1 s


def test_diversity_scales_linearly():
    rng = np.random.default_rng(9)
    f = rng.standard_normal((300, 16))
    d1 = diversity(f)
    assert d1 > 0
    assert diversity(3.0 * f) == pytest.approx(3.0 * d1, rel=1e-9)
    assert diversity(f + 7.0) == pytest.approx(d1, rel=1e-9)


def test_multimodality_within_label():
    rng = np.random.default_rng(10)
    f = np.concatenate([rng.standard_normal((50, 3)), 100 + 5 * rng.standard_normal((50, 3))])
    lab = np.repeat([0, 1], 50)
    mm = multimodality(f, lab, n_pairs=200)
    assert 1.0 < mm < 12.0  # within-cluster distances, not the 170 between clusters
    assert np.isnan(multimodality(f[:2], [0, 1]))


def test_foot_skate_counts_the_planted_point():
    t = np.arange(31) / 30.0
    ankle = np.zeros((1, 31, 1, 3))
    ankle[0, :, 0, 0] = 0.2 * t        # the heel swings forward at 20 cm/s ...
    toe = np.zeros((1, 31, 1, 3))
    toe[0, :, 0, 0] = 0.05 * t         # ... while the toe slides at 5 cm/s: the foot skates 5 cm/s
    contact = np.ones((1, 31, 1))
    assert foot_skate(ankle, contact) == pytest.approx(20.0)
    assert foot_skate(ankle, contact, toe_pos=toe) == pytest.approx(5.0)
    assert foot_skate(toe, contact, toe_pos=ankle) == pytest.approx(5.0)


def test_foot_skate_sliding_and_static():
    t = np.arange(31) / 30.0
    pos = np.zeros((1, 31, 2, 3))
    pos[0, :, 0, 0] = 0.1 * t          # left foot slides 0.1 m/s = 10 cm/s along x
    pos[0, :, 1, 1] = 0.05             # right foot static, off the floor but in contact
    contact = np.ones((1, 31, 2), bool)
    assert foot_skate(pos[:, :, :1], contact[:, :, :1]) == pytest.approx(10.0)
    assert foot_skate(pos, contact) == pytest.approx(5.0)      # mean over both feet
    assert foot_skate(pos[:, :, 1:], contact[:, :, 1:]) == 0.0
    # no contact anywhere -> 0; soft labels below threshold are ignored
    assert foot_skate(pos, np.full((1, 31, 2), 0.3)) == 0.0
    # vertical motion is ignored by default, counted when horizontal=False
    lift = np.zeros((1, 31, 1, 3)); lift[0, :, 0, 1] = 0.2 * t
    assert foot_skate(lift, np.ones((1, 31, 1))) == pytest.approx(0.0)
    assert foot_skate(lift, np.ones((1, 31, 1)), horizontal=False) == pytest.approx(20.0)


def test_root_speed_counts_horizontal_travel_only():
    t = np.arange(31)[None, :, None] / 30.0                  # one second at 30 fps
    walk = np.concatenate([1.5 * t, 0.9 + 0 * t, 0 * t], -1)   # 1.5 m/s along x at hip height
    bob = np.concatenate([0 * t, 0.9 + 0.1 * np.sin(20 * t), 0 * t], -1)  # up and down only
    assert root_speed(walk) == pytest.approx(1.5)
    assert root_speed(bob) == 0.0
    assert root_speed(np.concatenate([walk, bob])) == pytest.approx(0.75)
    with pytest.raises(ModiError):
        root_speed(walk[0])


def test_joint_accel_is_root_relative_and_sees_jitter():
    """A body carried at constant acceleration has none relative to its root; a joint swinging as
    A sin(ωt) has mean |a| ≈ (2/π) A ω² (units: m/s² at 30 fps); per-frame noise raises it."""
    from modi.evaluation.metrics import joint_accel

    t = np.arange(301) / 30.0
    pos = np.zeros((2, 301, 2, 3))
    pos[:, :, :, 0] = (0.5 * 3.0 * t ** 2)[None, :, None]       # root and child: 3 m/s² together
    pos[1, :, 1, 1] = 0.2 * np.sin(2.0 * t)                       # child of clip 1 swings, ω = 2
    acc = joint_accel(pos)
    assert acc.shape == (2,) and acc[0] == pytest.approx(0.0, abs=1e-9)
    # two joints, the root's relative acceleration is 0: the mean over joints halves the child's
    assert acc[1] == pytest.approx(0.5 * (2 / np.pi) * 0.2 * 4.0, rel=0.02)
    noisy = pos.copy()
    noisy[:, :, 1] += np.random.default_rng(0).normal(0, 0.002, (2, 301, 3))
    assert (joint_accel(noisy) > acc + 0.5).all()
    with pytest.raises(ModiError, match="joint_accel"):
        joint_accel(np.zeros((2, 10, 3)))
