import numpy as np
from synth import walk_bvh

from modi.apps.footik import clean_feet, contact_targets, heel_off_frame, rotation_between
from modi.motion.representation import Clip, bvh_to_clip, clip_fk
from modi.motion.skeleton import Skeleton


def test_rotation_between_maps_vectors():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    b[0] = -a[0]
    r = rotation_between(a, b)
    out = np.einsum("tij,tj->ti", r, a / np.linalg.norm(a, axis=1, keepdims=True))
    np.testing.assert_allclose(out, b / np.linalg.norm(b, axis=1, keepdims=True), atol=1e-9)
    np.testing.assert_allclose(r @ np.swapaxes(r, 1, 2), np.broadcast_to(np.eye(3), r.shape), atol=1e-9)


def test_contact_targets_pin_and_blend():
    foot = np.stack([np.arange(20.0), np.zeros(20), np.zeros(20)], -1)
    contact = np.zeros(20, bool)
    contact[8:12] = True
    target, weight = contact_targets(foot, contact, blend=3)
    assert np.all(weight[8:12] == 1) and np.allclose(target[8:12, 0], 9.5)
    assert 0 < weight[6] < weight[7] < 1 and weight[0] == 0 and weight[19] == 0


def test_clean_feet_removes_skate_while_in_contact():
    data = walk_bvh(n_frames=64, seed=1)
    data.motion[:, [6, 8]] = 0.0  # walk on the spot: the pinned foot stays within reach
    sk = Skeleton.from_bvh(data)
    clip = bvh_to_clip(data, sk)
    contacts = np.zeros((64, 2))
    contacts[10:30, 0] = 1.0  # declare the left foot planted while it actually swings
    clip = Clip(clip.quats, clip.root_pos, contacts)
    before = clip_fk(clip.quats, clip.root_pos, sk).numpy()
    cleaned = clean_feet(clip, sk)
    after = clip_fk(cleaned.quats, cleaned.root_pos, sk).numpy()
    foot = sk.feet[0]
    skate_before = np.linalg.norm(np.diff(before[10:30, foot], axis=0), axis=-1).mean()
    skate_after = np.linalg.norm(np.diff(after[10:30, foot], axis=0), axis=-1).mean()
    assert skate_after < 0.05 * skate_before
    # joints above the hips and the other leg are untouched; the foot keeps its orientation
    upper = [sk.names.index(n) for n in ("Spine", "Head", "Hand_L", "Foot_R")]
    np.testing.assert_allclose(after[:, upper], before[:, upper], atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(cleaned.quats, axis=-1), 1.0, atol=1e-9)


def rolling_stance(n: int = 20, heel_off: int = 8, drift: float = 0.0):
    """Ankle and toe (n, 3) of a stance: both flat until ``heel_off``, then the foot rolls about the
    planted toe (the ankle rises on an arc); ``drift`` (units/frame) slides the whole foot."""
    toe = np.tile([10.0, 0.0, 0.0], (n, 1))
    angle = np.clip(np.arange(n) - heel_off + 1, 0, None) * 0.1
    ankle = toe - 10.0 * np.stack([np.cos(angle), -np.sin(angle), np.zeros(n)], -1)
    slide = np.arange(n)[:, None] * np.array([drift, 0.0, 0.0])
    return ankle + slide, toe + slide


def test_heel_off_frame_finds_where_the_toe_takes_over():
    from modi.apps.footik import heel_off_frame

    ankle, toe = rolling_stance(heel_off=8)
    assert heel_off_frame(ankle, toe) == 7  # the last flat frame: the toe pin puts the ankle right there
    flat_ankle, flat_toe = rolling_stance(heel_off=99)
    assert heel_off_frame(flat_ankle, flat_toe) == 20  # never lifts: the ankle holds throughout


def test_pinned_goal_keeps_heel_off_and_removes_the_slide():
    from modi.apps.footik import pinned_ankle_goal

    ankle, toe = rolling_stance(heel_off=8)
    contact = np.ones(20, bool)
    np.testing.assert_allclose(pinned_ankle_goal(ankle, toe, contact), ankle, atol=1e-9)  # already planted
    slid_ankle, slid_toe = rolling_stance(heel_off=8, drift=0.5)
    goal = pinned_ankle_goal(slid_ankle, slid_toe, contact)
    goal_toe = goal + (slid_toe - slid_ankle)
    assert np.ptp(goal[:8], axis=0).max() < 1e-9       # heel part: the ankle is pinned
    assert np.ptp(goal_toe[8:], axis=0).max() < 1e-9   # toe part: the toe is pinned ...
    assert goal[-1, 1] - goal[8, 1] > 5.0               # ... and the heel still lifts


def _heel_off_by_search(ankle, toe):
    """heel_off_frame's definition, split by split."""
    n = len(ankle)

    def spread(p, lo, hi):
        return float(((p[lo:hi] - p[lo:hi].mean(axis=0)) ** 2).sum()) if hi > lo else 0.0

    def handover(k):
        if k in (0, n):
            return 0.0
        return n * float((((toe[k:].mean(axis=0) - (toe[k] - ankle[k])) - ankle[:k].mean(axis=0)) ** 2).sum())
    costs = np.array([spread(ankle, 0, k) + spread(toe, k, n) + handover(k) for k in range(n + 1)])
    best = costs.min()
    return max(k for k in range(n + 1) if costs[k] <= best + 1e-12)


def test_heel_off_frame_is_the_best_split():
    rng = np.random.default_rng(0)
    cases = [(np.zeros((5, 3)), np.zeros((5, 3))), (np.ones((1, 3)), np.ones((1, 3)) * 2)]
    for n in (2, 3, 8, 20, 40):
        for _ in range(20):
            ankle = rng.normal(0, 0.01, (n, 3)) + [0.1, 0.08, 0.0]
            toe = ankle + [0.0, -0.05, 0.15] + np.cumsum(rng.normal(0, 0.005, (n, 3)), axis=0) * (rng.random() < 0.5)
            cases.append((ankle, toe))
    # a rolling stance: the ankle rises and moves after frame 12, the toe stays
    t = np.arange(24)[:, None]
    roll_toe = np.tile([0.2, 0.0, 0.3], (24, 1))
    roll_ankle = np.tile([0.2, 0.08, 0.15], (24, 1)) + np.clip(t - 12, 0, None) * [0.0, 0.01, 0.012]
    cases.append((roll_ankle, roll_toe))
    for ankle, toe in cases:
        assert heel_off_frame(ankle, toe) == _heel_off_by_search(ankle, toe)
    assert heel_off_frame(np.zeros((5, 3)), np.zeros((5, 3))) == 5  # no difference: the ankle stays pinned
    assert 10 <= heel_off_frame(roll_ankle, roll_toe) <= 14
