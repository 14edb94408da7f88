"""Left/right mirroring: the joint map from names and offsets, an exact involution, and FK of the
mirrored motion equal to the mirrored FK."""
import numpy as np
import pytest
import torch
from synth import walk_bvh

from modi.errors import SkeletonError
from modi.motion.mirror import S, counterpart_names, mirror_map, mirror_representation
from modi.motion.representation import bvh_to_clip, clip_to_representation, representation_to_joints, windows
from modi.motion.skeleton import Skeleton


def walk_rep(seed=0, turn=0.4):
    data = walk_bvh(n_frames=130, seed=seed, turn=turn)
    sk = Skeleton.from_bvh(data)
    return clip_to_representation(bvh_to_clip(data, sk)).astype(np.float64), sk


@pytest.mark.parametrize("name,other", [("Shoulder_L", "Shoulder_R"), ("LeftUpLeg", "RightUpLeg"),
                                        ("mixamorig:LeftArm", "mixamorig:RightArm"), ("lThigh", "rThigh"),
                                        ("LHipJoint", "RHipJoint"), ("hand.R", "hand.L"), ("RightHand", "LeftHand")])
def test_counterpart_names_of_the_common_conventions(name, other):
    assert other in counterpart_names(name)
    assert name in counterpart_names(other)


def test_central_joints_have_no_counterpart():
    for name in ("Hips", "Spine1", "Neck", "Head", "joint_Root", "Chest"):
        assert counterpart_names(name) == []


def test_the_map_pairs_the_sides_and_keeps_the_hierarchy():
    _, sk = walk_rep()
    mm = mirror_map(sk)
    names = {sk.names[a]: sk.names[b] for a, b in mm.pairs}
    assert names["Shoulder_L"] == "Shoulder_R" and names["Foot_L"] == "Foot_R" and len(names) == 8
    assert np.array_equal(mm.perm[mm.perm], np.arange(sk.num_joints))
    assert mm.perm[sk.names.index("Spine")] == sk.names.index("Spine")
    assert mm.asymmetry < 1e-9  # the synthetic humanoid is exactly symmetric


def test_mirroring_twice_is_the_identity():
    rep, sk = walk_rep()
    wins = windows(rep, 64, 32)  # later windows start mid-clip, with either quaternion sign
    back = mirror_representation(mirror_representation(wins, sk), sk)
    np.testing.assert_allclose(back, wins, atol=1e-12)
    assert np.abs(mirror_representation(wins, sk) - wins).max() > 0.1  # it did change the motion


def test_fk_of_the_mirrored_motion_is_the_mirrored_fk():
    rep, sk = walk_rep(turn=0.8)
    mm = mirror_map(sk)
    joints = representation_to_joints(torch.as_tensor(rep), sk).numpy()
    mirrored = representation_to_joints(torch.as_tensor(mirror_representation(rep, sk, mm)), sk).numpy()
    np.testing.assert_allclose(mirrored[:, mm.perm], joints @ S.T, atol=1e-9)


def test_contacts_swap_and_the_root_turns_the_other_way():
    rep, sk = walk_rep(turn=0.8)
    j = sk.num_joints
    out = mirror_representation(rep, sk)
    np.testing.assert_array_equal(out[j + 1], rep[j + 2])
    np.testing.assert_array_equal(out[j, 0], -rep[j, 0])
    np.testing.assert_array_equal(out[j, 1:], rep[j, 1:])


def test_a_skeleton_with_local_joint_frames_mirrors_exactly():
    """Bandai-style offsets: each joint's frame has its own axes, so left and right bones point along
    +x and -x of their parents; the per-joint axis flips absorb that."""
    rep, sk = walk_rep()
    rng = np.random.default_rng(0)
    # re-express every joint's frame by a random axis flip pair, as BVH exporters do
    flips = [np.diag(rng.choice([-1.0, 1.0], 3)) for _ in range(sk.num_joints)]
    for j in range(sk.num_joints):
        flips[j] *= np.sign(np.linalg.det(flips[j]))  # proper rotations (180° turns about an axis)
    offsets = sk.offsets.copy()
    for j in range(1, sk.num_joints):
        offsets[j] = flips[sk.parents[j]].T @ sk.offsets[j]
    side_flip = Skeleton(sk.names, sk.parents, offsets, sk.feet, sk.rotation_order, sk.unit_to_metre)
    from modi.motion.rotations import matrix_to_quat, quat_to_matrix

    j = sk.num_joints
    rot = quat_to_matrix(np.moveaxis(rep[:j], -1, 0))  # (T, J, 3, 3)
    f = np.stack(flips)
    parent_f = np.concatenate([np.eye(3)[None], f[np.asarray(sk.parents)[1:]]])
    rep2 = rep.copy()
    rep2[:j] = np.moveaxis(matrix_to_quat(parent_f.transpose(0, 2, 1) @ rot @ f), 0, -1)
    before = representation_to_joints(torch.as_tensor(rep), sk).numpy()
    assert np.allclose(representation_to_joints(torch.as_tensor(rep2), side_flip).numpy(), before, atol=1e-9)
    mm = mirror_map(side_flip)
    mirrored = representation_to_joints(torch.as_tensor(mirror_representation(rep2, side_flip, mm)), side_flip).numpy()
    np.testing.assert_allclose(mirrored[:, mm.perm], before @ S.T, atol=1e-9)


def test_asymmetric_offsets_and_unpaired_names_are_refused():
    _, sk = walk_rep()
    offsets = sk.offsets.copy()
    offsets[sk.names.index("LowerArm_R")] *= 1.5
    with pytest.raises(SkeletonError, match="UpperArm"):
        mirror_map(Skeleton(sk.names, sk.parents, offsets, sk.feet, sk.rotation_order, sk.unit_to_metre))
    names = list(sk.names)
    names[names.index("Hand_R")] = "Paw_R"
    with pytest.raises(SkeletonError, match="pair"):
        mirror_map(Skeleton(names, sk.parents, sk.offsets, sk.feet, sk.rotation_order, sk.unit_to_metre))


def test_the_bandai_skeleton_mirrors_within_its_own_asymmetry(bandai_dir):
    from modi.io.bvh import read_bvh

    data = read_bvh(sorted(bandai_dir.glob("*.bvh"))[0])
    sk = Skeleton.from_bvh(data)
    mm = mirror_map(sk)
    assert len(mm.pairs) == 8 and mm.asymmetry < 0.01
    rep = clip_to_representation(bvh_to_clip(data, sk)).astype(np.float64)
    joints = representation_to_joints(torch.as_tensor(rep), sk).numpy()
    mirrored = representation_to_joints(torch.as_tensor(mirror_representation(rep, sk, mm)), sk).numpy()
    assert np.abs(mirrored[:, mm.perm] - joints @ S.T).max() * sk.unit_to_metre < 0.002  # 2 mm
