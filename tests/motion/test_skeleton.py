import numpy as np
import pytest
from synth import BANDAI_PARENTS, NAMES, PARENTS, walk_bvh

from modi.errors import SkeletonError
from modi.motion.hierarchy import build_hierarchy, pool_once
from modi.motion.skeleton import Skeleton, find_feet, folded_prefix

# The Bandai-Namco skeleton after folding joint_Root into Hips (21 joints).
BANDAI_NAMES = NAMES[1:]


def bandai_skeleton():
    return Skeleton.from_bvh(walk_bvh(n_frames=10))


def test_static_single_child_root_is_folded():
    sk = bandai_skeleton()
    assert sk.names == BANDAI_NAMES
    assert sk.parents.tolist() == BANDAI_PARENTS
    assert sk.names[sk.feet[0]] == "Foot_L" and sk.names[sk.feet[1]] == "Foot_R"
    assert sk.unit_to_metre == 0.01
    assert folded_prefix(np.array(PARENTS)) == 1
    assert folded_prefix(np.array([-1, 0, 0])) == 0


def test_feet_found_by_common_names():
    assert find_feet(["Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RightFoot"]) == (3, 5)
    assert find_feet(["pelvis", "l_ankle", "r_ankle"]) == (1, 2)
    with pytest.raises(SkeletonError, match="foot"):
        find_feet(["a", "b"])


def test_bandai_entities_per_level_pinned():
    levels = build_hierarchy(BANDAI_PARENTS, (15, 19))
    assert [lv.n_rot for lv in levels] == [2, 3, 7, 11, 21]
    assert [lv.n_entities for lv in levels] == [5, 6, 10, 14, 24]
    names = BANDAI_NAMES
    groups = [sorted(names[j] for j in m) for m in levels[3].members]
    assert ["Shoulder_L", "UpperArm_L"] in groups and ["Foot_L", "Toes_L"] in groups
    assert ["Chest", "Spine"] in groups and ["Head", "Neck"] in groups
    level2 = [sorted(names[j] for j in m) for m in levels[2].members]
    assert sorted(["UpperLeg_R", "LowerLeg_R", "Foot_R", "Toes_R"]) in level2
    assert levels[0].members[0] == [0]  # the root maps to itself at every level


def test_pooling_maps_cover_every_entity_and_contacts_are_reachable():
    levels = build_hierarchy(BANDAI_PARENTS, (15, 19))
    for coarse, fine in zip(levels[:-1], levels[1:]):
        covered = sorted(f for g in coarse.groups for f in g)
        assert covered == list(range(fine.n_entities)), "every fine entity has exactly one coarse source"
        # contacts and root displacement map to their counterparts
        assert coarse.groups[coarse.pos_entity] == [fine.pos_entity]
        assert [coarse.groups[c] for c in coarse.contact_entities] == [[c] for c in fine.contact_entities]


def test_no_rotation_replicated_into_several_entities():
    levels = build_hierarchy(BANDAI_PARENTS, (15, 19))
    finest = levels[-1]
    assert [m for m in finest.members] == [[j] for j in range(21)]


def test_neighbour_lists_distance_one():
    lv = build_hierarchy(BANDAI_PARENTS, (15, 19))[-1]
    n = lv.n_rot
    assert lv.neighbours[0] == [0, 1, 13, 17, n]          # root: children + root displacement
    assert lv.neighbours[15] == [15, 14, 16, n + 1]       # left foot: parent, toe, its contact
    assert lv.neighbours[n] == [n, 0, 1, 13, 17]          # root displacement
    assert lv.neighbours[n + 1] == [n + 1, 15]            # contact <-> foot
    for e, nb in enumerate(lv.neighbours):                # symmetric
        for o in nb:
            assert e in lv.neighbours[o]


def test_chain_and_leaf_pooling_rules():
    # a single chain of 5 below the root: pairs, the odd tail takes three
    parents, groups = pool_once([-1, 0, 1, 2, 3, 4])
    assert groups == [[0], [1, 2], [3, 4, 5]] and parents == [-1, 0, 1]
    # a star: no chains left, so all children of each joint merge
    parents, groups = pool_once([-1, 0, 0, 0])
    assert groups == [[0], [1, 2, 3]]


def test_skeleton_dict_round_trip_and_validation():
    sk = bandai_skeleton()
    sk2 = Skeleton.from_dict(sk.to_dict())
    assert sk2.signature() == sk.signature()
    np.testing.assert_allclose(sk2.offsets, sk.offsets)
    with pytest.raises(SkeletonError):
        Skeleton(["a", "b"], [0, -1], np.zeros((2, 3)), (0, 1))


@pytest.mark.realdata
def test_real_bandai_hierarchy(bandai_dir):
    from modi.io.bvh import read_bvh

    sk = Skeleton.from_bvh(read_bvh(sorted(bandai_dir.glob("*.bvh"))[0]))
    assert sk.names == BANDAI_NAMES and sk.parents.tolist() == BANDAI_PARENTS
    levels = build_hierarchy(sk.parents, sk.feet)
    assert [lv.n_entities for lv in levels] == [5, 6, 10, 14, 24]
