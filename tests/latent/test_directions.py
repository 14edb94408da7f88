import numpy as np
import pytest

from modi.errors import ModiError
from modi.latent.directions import (
    Direction,
    cosine_matrix,
    fit_direction,
    load_directions,
    orthogonalize,
    save_directions,
    score_normal,
)


def _planted(n=4000, d=64, noise=0.1, seed=0, mean=0.0):
    rng = np.random.default_rng(seed)
    w = rng.standard_normal((n, d)) + mean
    n_true = rng.standard_normal(d)
    n_true /= np.linalg.norm(n_true)
    return w, w @ n_true + noise * rng.standard_normal(n), n_true


@pytest.mark.parametrize("method", ["linear_svc", "svc"])
def test_recovers_planted_direction(method):
    w, s, n_true = _planted(mean=3.0)  # non-zero latent mean: offset must absorb it
    d = fit_direction(w, s, attr="x", method=method)
    assert d.normal.dtype == np.float32 and d.normal.shape == (64,)
    assert np.linalg.norm(d.normal) == pytest.approx(1.0, abs=1e-6)
    assert float(d.normal @ n_true) > 0.95
    assert d.val_accuracy > 0.9 and d.remaining_accuracy > 0.8
    assert d.n_train == 2 * 560 and d.attr == "x"
    # the boundary sits near the score midpoint, in latent coordinates
    mid = d.metadata["score_midpoint"]
    assert abs(d.offset + mid) < 0.1 * (s.max() - s.min())
    assert np.mean((d.distance(w) > 0) == (s >= mid)) > 0.9


def test_given_normal_is_measured_like_the_svm():
    """score_normal: the true normal gets the best threshold on the training extremes as its offset
    and SVM-grade accuracies on the same split; a random normal scores near chance."""
    w, s, n_true = _planted(mean=3.0)
    svm = fit_direction(w, s, attr="x")
    given = score_normal(w, s, 2.0 * n_true, attr="x")
    np.testing.assert_allclose(given.normal, n_true, atol=1e-6)
    assert given.val_accuracy >= svm.val_accuracy - 0.01 and given.n_train == svm.n_train
    assert abs(given.offset + svm.metadata["score_midpoint"]) < 0.1 * (s.max() - s.min())
    proj = w[np.argsort(s)] @ n_true
    k = len(s) // 5
    assert np.mean(proj[-k:] + given.offset > 0) > 0.95 and np.mean(proj[:k] + given.offset < 0) > 0.95
    other = np.random.default_rng(5).standard_normal(64)
    other -= (other @ n_true) * n_true
    assert score_normal(w, s, other).val_accuracy < 0.6
    with pytest.raises(ModiError, match="does not fit"):
        score_normal(w, s, np.ones(3))


def test_direction_sign_follows_scores():
    w, s, n_true = _planted(n=1000, d=16)
    assert float(fit_direction(w, -s).normal @ n_true) < -0.9


def test_fit_errors():
    with pytest.raises(ModiError):
        fit_direction(np.zeros((10, 4)), np.ones(10))
    with pytest.raises(ModiError):
        fit_direction(np.zeros((10, 4)), np.arange(9.0))


def test_orthogonalize_and_cosines():
    rng = np.random.default_rng(1)
    mk = lambda v: Direction(v.astype(np.float32) / np.linalg.norm(v), 0.0, 1.0, 1.0, 10, "a")
    a, b, c = (mk(rng.standard_normal(32)) for _ in range(3))
    b2 = mk(b.normal + 0.5 * a.normal)  # overlapping others
    o = orthogonalize(c, [a, b2])
    assert abs(float(o.normal @ a.normal)) < 1e-6 and abs(float(o.normal @ b2.normal)) < 1e-6
    assert np.linalg.norm(o.normal) == pytest.approx(1.0, abs=1e-6)
    assert o.metadata["orthogonal_to"] == ["a", "a"]
    with pytest.raises(ModiError):
        orthogonalize(a, [a])
    m = cosine_matrix([a, b, o])
    assert m.shape == (3, 3) and np.allclose(np.diag(m), 1.0)
    assert np.allclose(m, m.T) and abs(m[0, 2]) < 1e-6


def test_save_load_round_trip(tmp_path):
    w, s, _ = _planted(n=600, d=16)
    dirs = {"speed": fit_direction(w, s, attr="root_speed"),
            "lift": fit_direction(w, -s, ratio=100, attr="grad")}
    dirs["lift"].metadata["note"] = {"nested": [1, 2]}
    path = tmp_path / "sub" / "dirs.safetensors"
    save_directions(path, dirs)
    save_directions(path, dirs)  # overwrite in place
    assert [p.name for p in path.parent.iterdir()] == ["dirs.safetensors"]  # no temp left
    back = load_directions(path)
    assert set(back) == set(dirs)
    for k, d in dirs.items():
        e = back[k]
        assert np.array_equal(e.normal, d.normal) and e.offset == d.offset
        assert (e.val_accuracy, e.n_train, e.attr) == (d.val_accuracy, d.n_train, d.attr)
        assert e.metadata == d.metadata
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"\x10\x00garbage")
    with pytest.raises(ModiError, match="bad.safetensors"):
        load_directions(bad)


def test_w_plus_normals_measure_cosine_and_round_trip(tmp_path):
    """A W+ direction (L, D) is measured on W codes through its unit slot sum, compares with W
    directions as the same vector in every slot, and keeps its shape through the file."""
    rng = np.random.default_rng(3)
    L, D = 4, 16
    plus = rng.standard_normal((L, D)).astype(np.float32)
    plus *= np.sqrt(L) / np.linalg.norm(plus)
    d = Direction(plus, 0.5, 0.9, 0.8, 10, attr="x")
    s = plus.sum(0).astype(np.float64)
    np.testing.assert_allclose(d.w_normal, s / np.linalg.norm(s), rtol=1e-6)
    w = rng.standard_normal((5, D))
    np.testing.assert_allclose(d.distance(w), w @ (s / np.linalg.norm(s)) + 0.5, rtol=1e-6)
    flat = Direction(plus[0] / np.linalg.norm(plus[0]), 0.0, 0.9, 0.8, 10, attr="y")
    same = Direction(np.broadcast_to(flat.normal, (L, D)).copy(), 0.0, 0.9, 0.8, 10, attr="z")
    m = cosine_matrix([d, flat, same])
    assert m[1, 2] == pytest.approx(1.0) and np.allclose(np.diag(m), 1.0)
    expect = float(plus.ravel() @ np.tile(flat.normal, L)) / (np.linalg.norm(plus) * np.sqrt(L))
    assert m[0, 1] == pytest.approx(expect, abs=1e-6)
    with pytest.raises(ModiError, match="slot counts"):
        cosine_matrix([d, Direction(np.ones((3, D), np.float32), 0.0, 1, 1, 1)])
    save_directions(tmp_path / "p.safetensors", {"x.path": d, "y": flat})
    back = load_directions(tmp_path / "p.safetensors")
    assert back["x.path"].normal.shape == (L, D) and np.array_equal(back["x.path"].normal, plus)
