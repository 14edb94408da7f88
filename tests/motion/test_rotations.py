import itertools

import numpy as np
import pytest
import torch

from modi.motion.kinematics import fk_numpy, forward_kinematics
from modi.motion.rotations import (
    euler_to_matrix,
    matrix_to_euler,
    matrix_to_quat,
    quat_continuity,
    quat_mul,
    quat_slerp,
    quat_to_matrix,
)

ORDERS = ["".join(p) for p in itertools.permutations("XYZ")]


def test_axis_rotations_by_hand():
    # 90 degrees about Z maps x to y.
    m = euler_to_matrix(np.array([90.0, 0, 0]), "ZXY")
    np.testing.assert_allclose(m @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    # 90 about X maps y to z; 90 about Y maps z to x.
    np.testing.assert_allclose(euler_to_matrix(np.array([90.0, 0, 0]), "XYZ") @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(euler_to_matrix(np.array([90.0, 0, 0]), "YZX") @ [0, 0, 1], [1, 0, 0], atol=1e-12)


def test_euler_order_is_intrinsic_listed_order():
    a = np.array([30.0, 40.0, 50.0])
    m = euler_to_matrix(a, "ZXY")
    expect = (euler_to_matrix(np.array([30.0, 0, 0]), "ZXY") @ euler_to_matrix(np.array([40.0, 0, 0]), "XYZ")
              @ euler_to_matrix(np.array([50.0, 0, 0]), "YXZ"))
    np.testing.assert_allclose(m, expect, atol=1e-12)


@pytest.mark.parametrize("order", ORDERS)
def test_euler_round_trip_all_orders(order):
    rng = np.random.default_rng(0)
    a = rng.uniform(-170, 170, (500, 3))
    a[:, 1] = rng.uniform(-89, 89, 500)
    m = euler_to_matrix(a, order)
    back = matrix_to_euler(m, order)
    np.testing.assert_allclose(euler_to_matrix(back, order), m, atol=1e-9)
    np.testing.assert_allclose(back, a, atol=1e-7)


def test_gimbal_lock_still_reconstructs():
    for order in ORDERS:
        m = euler_to_matrix(np.array([[20.0, 90.0, 0.0], [0.0, -90.0, 35.0]]), order)
        np.testing.assert_allclose(euler_to_matrix(matrix_to_euler(m, order), order), m, atol=1e-6)


def test_quaternion_matrix_round_trip_and_product():
    rng = np.random.default_rng(1)
    q = rng.normal(size=(1000, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    m = quat_to_matrix(q)
    q2 = matrix_to_quat(m)
    np.testing.assert_allclose(np.abs(np.sum(q * q2, axis=1)), 1.0, atol=1e-9)
    np.testing.assert_allclose(quat_to_matrix(quat_mul(q[:-1], q[1:])), m[:-1] @ m[1:], atol=1e-9)
    # 180-degree rotations (w = 0) are handled by the other pivots.
    np.testing.assert_allclose(quat_to_matrix(matrix_to_quat(np.diag([1.0, -1.0, -1.0]))), np.diag([1.0, -1, -1]),
                               atol=1e-12)


def test_continuity_removes_hemisphere_flips():
    t = np.linspace(0, 3 * np.pi, 200)
    q = np.stack([np.cos(t / 2), np.sin(t / 2), 0 * t, 0 * t], -1)
    flipped = q * np.where(np.arange(200) % 7 == 0, -1, 1)[:, None]
    flipped = np.where(flipped[:, :1] < 0, -flipped, flipped)  # as matrix_to_quat would give (w >= 0)
    fixed = quat_continuity(flipped)
    assert np.all(np.sum(fixed[1:] * fixed[:-1], -1) > 0)
    np.testing.assert_allclose(quat_to_matrix(fixed), quat_to_matrix(q), atol=1e-12)


def test_slerp_midpoint():
    a = np.array([1.0, 0, 0, 0])
    b = matrix_to_quat(euler_to_matrix(np.array([0, 90.0, 0]), "XYZ"))
    mid = quat_slerp(a, b, np.array(0.5))
    np.testing.assert_allclose(quat_to_matrix(mid), euler_to_matrix(np.array([0, 45.0, 0]), "XYZ"), atol=1e-12)


def test_fk_hand_computed_pose():
    # Chain root -> a (offset x 1) -> b (offset x 1). Root at (0, 1, 0) rotated 90 about Z, a bent 90 about Z.
    parents = [-1, 0, 1]
    offsets = np.array([[0, 0, 0], [1.0, 0, 0], [1.0, 0, 0]])
    rot = np.stack([euler_to_matrix(np.array([90.0, 0, 0]), "ZXY"), euler_to_matrix(np.array([90.0, 0, 0]), "ZXY"),
                    np.eye(3)])
    pos = fk_numpy(rot, offsets, np.array([0.0, 1.0, 0.0]), parents)
    np.testing.assert_allclose(pos, [[0, 1, 0], [0, 2, 0], [-1, 2, 0]], atol=1e-12)


def test_fk_is_differentiable_and_batched():
    parents = [-1, 0, 1, 1]
    offsets = torch.tensor([[0, 0, 0], [0, 1.0, 0], [1.0, 0, 0], [-1.0, 0, 0]], dtype=torch.float64)
    q = torch.randn(5, 7, 4, 4, dtype=torch.float64, requires_grad=True)
    root = torch.zeros(5, 7, 3, dtype=torch.float64)
    pos, glob = forward_kinematics(q, offsets, root, parents)
    assert pos.shape == (5, 7, 4, 3) and glob.shape == (5, 7, 4, 3, 3)
    pos.sum().backward()
    assert q.grad is not None and torch.isfinite(q.grad).all()
    assert torch.allclose(glob @ glob.transpose(-1, -2), torch.eye(3, dtype=torch.float64).expand_as(glob), atol=1e-9)
