import numpy as np
from synth import walk_bvh

from modi.apps.footik import clean_feet, contact_targets, rotation_between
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
