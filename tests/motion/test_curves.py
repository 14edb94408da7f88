"""Per-frame motion curves (modi.motion.curves) against values worked out by hand."""
from __future__ import annotations

import numpy as np
import pytest

from modi import ModiError
from modi.motion.curves import foot_height_curve, joint_speed_curve, root_speed_curve, sliding_score, window_starts


def two_joints(t: int = 5) -> np.ndarray:
    """(T, 2, 3): joint 0 at x = 0.1 t (3 m/s at 30 fps), joint 1 at y = 0.01 t²."""
    f = np.arange(t, dtype=np.float64)
    j = np.zeros((t, 2, 3))
    j[:, 0, 0] = 0.1 * f
    j[:, 1, 1] = 0.01 * f ** 2
    return j


def test_joint_speed_central_inside_one_sided_at_the_ends():
    s = joint_speed_curve(two_joints())
    assert s.shape == (5, 2)
    np.testing.assert_allclose(s[:, 0], 3.0)
    # y = 0.01 t²: (y(t+1) − y(t−1)) / 2 = 0.02 t per frame inside, y(1) − y(0) = 0.01 and
    # y(4) − y(3) = 0.07 at the ends; × 30 fps
    np.testing.assert_allclose(s[:, 1], [0.3, 0.6, 1.2, 1.8, 2.1])
    np.testing.assert_allclose(joint_speed_curve(two_joints(), fps=60.0)[:, 0], 6.0)


def test_root_speed_is_horizontal_and_batched():
    j = np.zeros((2, 4, 3, 3))
    f = np.arange(4)
    j[0, :, 0, 0] = j[0, :, 0, 2] = 0.1 * f  # x and z: 0.1·√2 m a frame
    j[0, :, 0, 1] = 0.5 * f  # up and down does not count
    j[1, :, 0, 0] = 0.02 * f
    s = root_speed_curve(j)
    assert s.shape == (2, 4)
    np.testing.assert_allclose(s[0], 3.0 * np.sqrt(2))
    np.testing.assert_allclose(s[1], 0.6)


def test_foot_heights_are_the_feet_y():
    j = np.zeros((3, 4, 3))
    j[:, 2, 1] = [0.1, 0.2, 0.3]
    j[:, 3, 1] = [0.05, 0.0, 0.4]
    np.testing.assert_allclose(foot_height_curve(j, (2, 3)), [[0.1, 0.05], [0.2, 0.0], [0.3, 0.4]])


def test_window_starts_stay_inside_the_clip():
    np.testing.assert_array_equal(window_starts(10, 4), [0, 0, 0, 1, 2, 3, 4, 5, 6, 6])
    np.testing.assert_array_equal(window_starts(3, 8), [0, 0, 0])


def test_sliding_score_scores_the_window_around_each_frame():
    j = np.zeros((2, 10, 1, 3))
    j[0, :, 0, 0] = np.arange(10)
    j[1, :, 0, 0] = 2 * np.arange(10)
    contacts = np.ones((2, 10, 2))
    calls = []

    def mean_x(w, c):
        calls.append(w.shape)
        assert c.shape == (w.shape[0], 4, 2)
        return w[:, :, 0, 0].mean(1) + c.sum((1, 2)) * 0

    out = sliding_score(mean_x, j, 4, contacts)
    starts = window_starts(10, 4)
    np.testing.assert_allclose(out[0], starts + 1.5)  # mean of s, s+1, s+2, s+3
    np.testing.assert_allclose(out[1], 2 * (starts + 1.5))
    assert calls == [(2 * 7, 4, 1, 3)], "one call, each distinct window scored once"
    whole = sliding_score(lambda w, c: w[:, :, 0, 0].mean(1), j[0], 50)  # shorter than the window
    np.testing.assert_allclose(whole, 4.5)


def test_bad_shapes_raise_modi_errors():
    with pytest.raises(ModiError, match="joints must be"):
        joint_speed_curve(np.zeros((4, 3)))
    with pytest.raises(ModiError, match="at least 2 frames"):
        joint_speed_curve(np.zeros((1, 2, 3)))
