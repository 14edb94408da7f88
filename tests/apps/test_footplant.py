"""Frame-by-frame foot planting (modi.apps.footplant) on the shipped generator's walks: a stream
cleaned window by window equals the whole cleaned at once, planted feet stop skating, the legs keep
their bone lengths and free frames stay as generated."""
import numpy as np
import pytest
import torch

from modi import load_model
from modi.apps.footplant import BLEND_IN, STATE_SIZE, new_state, plant_feet


@pytest.fixture(scope="module")
def walks():
    """Shipped-model motions (B, 64, J, 3) metres with their contacts, seeds chosen at random."""
    torch.set_num_threads(1)
    m = load_model()
    batch = m.synthesize(m.sample_w(list(range(40, 52)), truncation=0.8), fast=True)
    assert (batch.contacts > 0.5).any(axis=(1, 2)).sum() >= 8, "most samples touch the ground"
    return m.skeleton, np.asarray(batch.joints, np.float64), np.asarray(batch.contacts, np.float64)


@pytest.mark.parametrize("cut", [1, 17, 24, 40, 63])
def test_window_by_window_equals_all_at_once(walks, cut):
    sk, joints, contacts = walks
    whole, end = plant_feet(joints, contacts, sk)
    first, mid = plant_feet(joints[:, :cut], contacts[:, :cut], sk)
    rest, end2 = plant_feet(joints[:, cut:], contacts[:, cut:], sk, state=mid)
    np.testing.assert_array_equal(np.concatenate([first, rest], axis=1), whole)
    np.testing.assert_array_equal(end2, end)


def _skate(joints, on, foot, toe):
    """Mean speed, over the steps into contact frames whose pin has taken hold (the BLEND_IN + 1
    frames before are in the same run), of the slower of ankle and toe; and how many such steps."""
    va = np.linalg.norm(np.diff(joints[:, :, foot], axis=1), axis=-1)
    vt = np.linalg.norm(np.diff(joints[:, :, toe], axis=1), axis=-1)
    held = on.copy()
    for k in range(1, BLEND_IN + 2):
        held[:, k:] &= on[:, :-k]
        held[:, :k] = False
    held = held[:, 1:]  # step f-1 -> f belongs to frame f
    return float(np.minimum(va, vt)[held].mean()), int(held.sum())


def test_planted_feet_stop_skating_and_bones_keep_their_lengths(walks):
    sk, joints, contacts = walks
    planted, _ = plant_feet(joints, contacts, sk)
    par = sk.parents
    for side, (foot, toe) in enumerate(zip(sk.feet, sk.toes)):
        on = contacts[..., side] > 0.5
        before, n = _skate(joints, on, foot, toe)
        after, _ = _skate(planted, on, foot, toe)
        assert n > 50 and before > 1e-4, (n, before)  # metres per frame
        assert after < 0.2 * before, (side, before, after)
        knee, hip = par[foot], par[par[foot]]
        for a, b in ((hip, knee), (knee, foot), (foot, toe)):
            np.testing.assert_allclose(np.linalg.norm(planted[:, :, a] - planted[:, :, b], axis=-1),
                                       np.linalg.norm(joints[:, :, a] - joints[:, :, b], axis=-1), atol=1e-6)
    moved = {int(par[f]) for f in sk.feet} | {j for j in range(len(par)) for f in sk.feet if _above(par, j, f)}
    others = [j for j in range(len(par)) if j not in moved]
    np.testing.assert_array_equal(planted[:, :, others], joints[:, :, others])


def _above(parents, joint, ancestor) -> bool:
    while joint >= 0:
        if joint == ancestor:
            return True
        joint = parents[joint]
    return False


def test_free_frames_stay_as_generated(walks):
    sk, joints, contacts = walks
    none = np.zeros_like(contacts)
    planted, state = plant_feet(joints, none, sk)
    np.testing.assert_array_equal(planted, joints)
    np.testing.assert_array_equal(state, new_state(len(joints)))


def test_a_state_of_the_wrong_shape_is_refused(walks):
    sk, joints, contacts = walks
    with pytest.raises(ValueError, match="foot state"):
        plant_feet(joints, contacts, sk, state=np.zeros((3, 2, STATE_SIZE)))
