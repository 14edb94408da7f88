"""Direct manipulation (modi.apps.pinning) on the shipped generator: pins are met, frames far from
a pin keep their pose, the refit moves the generator towards the edit, bad pins are refused."""
import numpy as np
import pytest
import torch

from modi import ModiError, load_model
from modi.apps.pinning import FALLOFF_FRAMES, JointPin, pin_joints, touch_up
from modi.motion.representation import clip_fk, split_representation


@pytest.fixture(scope="module")
def shipped():
    torch.set_num_threads(1)
    m = load_model()
    w = m.G.broadcast(m.G.mapping(torch.randn(1, m.latent_dim, generator=torch.Generator().manual_seed(3))))
    return m, w[0].detach().numpy()


def _motion(m, w_plus):
    raw = m.synthesize_raw(torch.as_tensor(w_plus[None]), fast=True).double()
    q, r, _ = split_representation(raw, m.skeleton.num_joints)
    return q[0].numpy(), r[0].numpy()


def _metres(m, q, r):
    return clip_fk(torch.as_tensor(q), torch.as_tensor(r), m.skeleton).numpy() * m.skeleton.unit_to_metre


def test_touch_up_meets_the_pin_and_leaves_far_frames_alone(shipped):
    m, w = shipped
    names = list(m.skeleton.names)
    q, r = _motion(m, w)
    before = _metres(m, q, r)
    hand = names.index("Hand_R")
    target = before[30, hand] + np.array([0.15, 0.10, -0.05])
    after = _metres(m, touch_up(q, r, m.skeleton, [JointPin(30, hand, tuple(target))]), r)
    assert np.linalg.norm(after[30, hand] - target) < 1e-3  # metres: under a millimetre
    far = np.abs(np.arange(len(q)) - 30) > 5 * FALLOFF_FRAMES
    np.testing.assert_allclose(after[far], before[far], atol=1e-6)
    for leg in ("Foot_L", "Foot_R"):  # a hand's pin leaves the legs alone
        np.testing.assert_allclose(after[:, names.index(leg)], before[:, names.index(leg)], atol=1e-9)
    assert np.linalg.norm(after[31, hand] - before[31, hand]) > 0.1  # the neighbours follow smoothly


def test_pin_joints_meets_each_pin_and_the_generator_moves_towards_it(shipped):
    m, w = shipped
    names = list(m.skeleton.names)
    q, r = _motion(m, w)
    start = _metres(m, q, r)
    pins = [JointPin(20, names.index("Hand_L"), tuple(start[20, names.index("Hand_L")] + [0.0, 0.1, 0.05])),
            JointPin(44, names.index("Foot_R"), tuple(start[44, names.index("Foot_R")] + [0.1, 0.12, 0.0]))]
    res = pin_joints(m, w, pins, steps=8)
    assert max(res.pin_errors_cm) < 3.0, res.pin_errors_cm
    offsets = [np.linalg.norm(np.subtract(p.target, start[p.frame, p.joint])) * 100 for p in pins]
    assert np.mean(res.generator_errors_cm) < np.mean(offsets), (res.generator_errors_cm, offsets)
    assert not np.allclose(res.w_plus, w)
    assert 0.0 < res.other_change_cm < 10.0
    # what the explorer does to show it again: the stored W+'s pose on the motion's root path + the pins
    q1, _ = _motion(m, res.w_plus)
    again = _metres(m, touch_up(q1, r, m.skeleton, pins), r)
    np.testing.assert_allclose(again, res.joints, atol=1e-4)


def test_an_unreachable_target_is_reported_not_hidden(shipped):
    m, w = shipped
    hand = list(m.skeleton.names).index("Hand_R")
    q, r = _motion(m, w)
    far = _metres(m, q, r)[10, hand] + np.array([3.0, 0.0, 0.0])  # 3 m: beyond any arm
    res = pin_joints(m, w, [JointPin(10, hand, tuple(far))], steps=1)
    assert np.isfinite(res.joints).all()
    assert res.pin_errors_cm[0] > 100.0


@pytest.mark.parametrize("pin, message", [
    (JointPin(64, 12, (0.0, 1.0, 0.0)), "frame 64 is outside the motion"),
    (JointPin(3, 1, (0.0, 1.0, 0.0)), "too close to the root"),
    (JointPin(3, 99, (0.0, 1.0, 0.0)), "no joint 99"),
    (JointPin(3, 12, (0.0, float("nan"), 0.0)), "three finite numbers"),
])
def test_bad_pins_are_refused_with_a_clear_message(shipped, pin, message):
    m, w = shipped
    with pytest.raises(ModiError, match=message):
        pin_joints(m, w, [pin], steps=1)


def test_pins_round_trip_through_json_dicts():
    p = JointPin(5, 12, (0.25, 1.5, -0.125))
    assert JointPin.from_dict(p.to_dict()) == p
