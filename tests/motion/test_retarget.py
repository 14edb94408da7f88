"""Retargeting foreign BVH skeletons onto the model's: a synthetic walk is written out on rigs the
tests build (CMU 31 joints at 120 fps, Mixamo, an A-pose MotionBuilder rig), read back through the
BVH parser and retargeted; joint positions must match the original's."""
from __future__ import annotations

import json

import numpy as np
import pytest
from synth import walk_bvh

from modi.cli import main
from modi.errors import SkeletonError
from modi.io.assets import resolve_checkpoint
from modi.io.bvh import BVHData, format_bvh, parse_bvh, read_bvh
from modi.io.checkpoint import load_checkpoint
from modi.motion.representation import bvh_to_clip, clip_fk
from modi.motion.retarget import (
    align_branches,
    bvh_globals,
    fit_rotation,
    guess_roles,
    map_joints,
    read_joint_map,
    rest_positions,
    retarget_bvh,
    shortest_arc,
    world_rotation,
)
from modi.motion.rotations import axis_rotation, matrix_to_euler
from modi.motion.skeleton import Skeleton

N_FRAMES = 72  # at 30 fps


def rot(axis: str, degrees: float) -> np.ndarray:
    import torch

    return axis_rotation(axis, torch.tensor(np.radians(degrees), dtype=torch.float64)).numpy()


# --- rigs ----------------------------------------------------------------------------------------
# A rig row: (name, parent, the model joint it follows or None, offset in the model's rest frame).
# A joint that follows a model joint takes its world orientation times the rig's rest rotation
# (``rest``: the rig's bone directions = rest @ the model's); the others are rigid with their parent.
def cmu_rows(o):
    """CMU's 31 joints; unlike the model, the hip joints sit 3 cm forward and 2 cm lower, the
    shoulders 2.5 cm forward."""
    rows = [("Hips", None, "Hips", np.zeros(3))]
    for side, s in (("Left", "L"), ("Right", "R")):
        pelvis = o(f"UpperLeg_{s}") + [0, -2.0, 3.0]
        rows += [(f"{s}HipJoint", "Hips", None, 0.4 * pelvis),
                 (f"{side}UpLeg", f"{s}HipJoint", f"UpperLeg_{s}", 0.6 * pelvis),
                 (f"{side}Leg", f"{side}UpLeg", f"LowerLeg_{s}", o(f"LowerLeg_{s}")),
                 (f"{side}Foot", f"{side}Leg", f"Foot_{s}", o(f"Foot_{s}")),
                 (f"{side}ToeBase", f"{side}Foot", f"Toes_{s}", 1.2 * o(f"Toes_{s}"))]
    rows += [("LowerBack", "Hips", None, np.zeros(3)), ("Spine", "LowerBack", "Spine", 1.3 * o("Spine")),
             ("Spine1", "Spine", "Chest", 0.8 * o("Chest")), ("Neck", "Spine1", "Neck", 0.9 * o("Neck")),
             ("Neck1", "Neck", None, 0.5 * o("Head")), ("Head", "Neck1", "Head", 0.5 * o("Head"))]
    for side, s, x in (("Left", "L", 1), ("Right", "R", -1)):
        rows += [(f"{side}Shoulder", "Spine1", f"Shoulder_{s}", 1.1 * o(f"Shoulder_{s}") + [0, 0, 2.5]),
                 (f"{side}Arm", f"{side}Shoulder", f"UpperArm_{s}", 0.9 * o(f"UpperArm_{s}")),
                 (f"{side}ForeArm", f"{side}Arm", f"LowerArm_{s}", 1.1 * o(f"LowerArm_{s}")),
                 (f"{side}Hand", f"{side}ForeArm", f"Hand_{s}", o(f"Hand_{s}")),
                 (f"{side}FingerBase", f"{side}Hand", None, np.array([4.0 * x, 0, 0])),
                 (f"{side}HandIndex1", f"{side}FingerBase", None, np.array([3.0 * x, 0, 0])),
                 (f"{s}Thumb", f"{side}Hand", None, np.array([2.0 * x, 0, 2]))]
    return rows


def mixamo_rows(o, prefix="mixamorig:"):
    rows = [("Hips", None, "Hips", np.zeros(3)), ("Spine", "Hips", None, 0.45 * o("Spine")),
            ("Spine1", "Spine", "Spine", 0.55 * o("Spine")), ("Spine2", "Spine1", "Chest", o("Chest")),
            ("Neck", "Spine2", "Neck", o("Neck")), ("Head", "Neck", "Head", o("Head")),
            ("HeadTop_End", "Head", None, np.array([0, 9.0, 0]))]
    for side, s, x in (("Left", "L", 1), ("Right", "R", -1)):
        rows += [(f"{side}Shoulder", "Spine2", f"Shoulder_{s}", o(f"Shoulder_{s}")),
                 (f"{side}Arm", f"{side}Shoulder", f"UpperArm_{s}", o(f"UpperArm_{s}")),
                 (f"{side}ForeArm", f"{side}Arm", f"LowerArm_{s}", o(f"LowerArm_{s}")),
                 (f"{side}Hand", f"{side}ForeArm", f"Hand_{s}", o(f"Hand_{s}")),
                 (f"{side}HandIndex1", f"{side}Hand", None, np.array([3.0 * x, 0, 0])),
                 (f"{side}HandIndex2", f"{side}HandIndex1", None, np.array([2.0 * x, 0, 0]))]
    for side, s in (("Left", "L"), ("Right", "R")):
        rows += [(f"{side}UpLeg", "Hips", f"UpperLeg_{s}", o(f"UpperLeg_{s}")),
                 (f"{side}Leg", f"{side}UpLeg", f"LowerLeg_{s}", o(f"LowerLeg_{s}")),
                 (f"{side}Foot", f"{side}Leg", f"Foot_{s}", o(f"Foot_{s}")),
                 (f"{side}ToeBase", f"{side}Foot", f"Toes_{s}", o(f"Toes_{s}")),
                 (f"{side}Toe_End", f"{side}ToeBase", None, np.array([0, 0, 4.0]))]
    return [(prefix + n, p and prefix + p, t, v) for n, p, t, v in rows]


def mb_rows(o):
    rows = [("hip", None, "Hips", np.zeros(3)), ("abdomen", "hip", "Spine", o("Spine")),
            ("chest", "abdomen", "Chest", o("Chest")), ("neck", "chest", "Neck", o("Neck")),
            ("head", "neck", "Head", o("Head"))]
    for s in ("L", "R"):
        c = s.lower()
        rows += [(f"{c}Collar", "chest", f"Shoulder_{s}", o(f"Shoulder_{s}")),
                 (f"{c}Shldr", f"{c}Collar", f"UpperArm_{s}", o(f"UpperArm_{s}")),
                 (f"{c}ForeArm", f"{c}Shldr", f"LowerArm_{s}", o(f"LowerArm_{s}")),
                 (f"{c}Hand", f"{c}ForeArm", f"Hand_{s}", o(f"Hand_{s}"))]
    for s in ("L", "R"):
        c = s.lower()
        rows += [(f"{c}Buttock", "hip", None, 0.5 * o(f"UpperLeg_{s}")),
                 (f"{c}Thigh", f"{c}Buttock", f"UpperLeg_{s}", 0.5 * o(f"UpperLeg_{s}")),
                 (f"{c}Shin", f"{c}Thigh", f"LowerLeg_{s}", o(f"LowerLeg_{s}")),
                 (f"{c}Foot", f"{c}Shin", f"Foot_{s}", o(f"Foot_{s}"))]
    return rows


A_POSE = {"lCollar": rot("Z", -10), "lShldr": rot("Z", -45), "lForeArm": rot("Z", -45), "lHand": rot("Z", -45),
          "rCollar": rot("Z", 10), "rShldr": rot("Z", 45), "rForeArm": rot("Z", 45), "rHand": rot("Z", 45)}
MIXAMO_REST = {"mixamorig:Hips": rot("Y", 12), "mixamorig:LeftUpLeg": rot("Z", 6), "mixamorig:RightUpLeg": rot("Z", -6),
               "mixamorig:LeftArm": rot("Y", 20), "mixamorig:RightArm": rot("Y", -20)}


def write_rig(rows, rest: dict, original: BVHData, scale: float, fps_order: tuple[float, str],
              all_positions: bool = False, z_up: bool = False) -> str:
    """The BVH text of ``original`` (a walk on the model's names) on the rig ``rows``: every bone's
    world direction as in the original, lengths x ``scale`` (legs exactly), root x ``scale``, raised or
    lowered so the lowest ankle is ``scale`` x the original's above the floor; ``z_up`` turns the
    whole file (rest pose and motion) Z-up."""
    fps, order = fps_order
    names = [r[0] for r in rows]
    parents = [names.index(r[1]) if r[1] else -1 for r in rows]
    g_rot, g_pos = bvh_globals(original)
    index = {n: i for i, n in enumerate(original.names)}
    q = []  # each joint's rest rotation (an extra joint: its parent's)
    for (name, _, follows, _), p in zip(rows, parents):
        q.append(rest.get(name, np.eye(3)) if follows else q[p])
    offsets = np.array([scale * (q[p] @ r[3]) if p >= 0 else np.zeros(3) for r, p in zip(rows, parents)])
    glob = np.empty((original.num_frames, len(rows), 3, 3))
    for j, ((_, _, follows, _), p) in enumerate(zip(rows, parents)):
        glob[:, j] = g_rot[:, index[follows]] @ q[j].T if follows else glob[:, p]
    up = rot("X", 90) if z_up else np.eye(3)
    glob = up @ glob @ up.T
    local = glob.copy()
    local[:, 1:] = np.swapaxes(glob[:, parents[1:]], -1, -2) @ glob[:, 1:]
    model = Skeleton.from_bvh(original)
    ends = {}
    for j in (j for j in range(len(rows)) if j not in parents):  # leaves: where the model's bone goes on, if it does
        t = model.names.index(rows[j][2]) if rows[j][2] else None
        kids = model.children(t) if t is not None else []
        site = model.end_sites.get(t, model.offsets[kids[0]] if kids else 3.0 * rows[j][3] / np.linalg.norm(rows[j][3]))
        ends[j] = scale * up @ q[j] @ site
    data = BVHData.from_arrays(names=names, parents=np.array(parents), offsets=offsets @ up.T,
                               rotations_deg=matrix_to_euler(local, order), rotation_orders=order,
                               root_positions=scale * g_pos[:, index["Hips"]] @ up.T, frame_time=1.0 / fps,
                               end_sites=ends, position_joints=range(len(rows)) if all_positions else (0,))
    ankles = [j for j, r in enumerate(rows) if r[2] in ("Foot_L", "Foot_R")]
    low = g_pos[:, [index["Foot_L"], index["Foot_R"]], 1].min()
    height = 2 if z_up else 1  # the root's vertical position channel
    data.motion[:, height] += scale * low - bvh_globals(data)[1][:, ankles, height].min()
    return format_bvh(data)


@pytest.fixture(scope="module")
def walk():
    """The model skeleton (synthetic Bandai-like humanoid) and the original walk at 120, 30 and 24 fps."""
    sk = Skeleton.from_bvh(walk_bvh(n_frames=8))
    walks = {fps: walk_bvh(n_frames=int(N_FRAMES * fps / 30), fps=fps, seed=3, turn=0.4) for fps in (120.0, 30.0, 24.0)}
    return sk, walks


def offset_of(sk):
    return lambda name: sk.offsets[sk.names.index(name)]


def height_of(sk) -> float:
    rest = rest_positions(sk.offsets, sk.parents)
    return float(np.ptp(rest[:, 1]))


def position_error(clip, reference, sk) -> float:
    """Mean joint distance (BVH units) between a retargeted clip and the original's conversion."""
    assert clip.num_frames == reference.num_frames
    a = clip_fk(clip.quats, clip.root_pos, sk).numpy()
    b = clip_fk(reference.quats, reference.root_pos, sk).numpy()
    return float(np.linalg.norm(a - b, axis=-1).mean())


CASES = {  # rig rows, rest rotations, scale, (fps, Euler order), position channels on every joint
    "cmu": (cmu_rows, {}, 0.45, (120.0, "ZYX"), False),
    "mixamo": (mixamo_rows, MIXAMO_REST, 1.07, (30.0, "XYZ"), True),
    "a-pose": (mb_rows, A_POSE, 0.9, (24.0, "YXZ"), False),
}
PRESET = {"cmu": "'cmu'", "mixamo": "'mixamo'", "a-pose": "'cmu-mb'"}


@pytest.mark.parametrize("case", list(CASES))
def test_retarget_round_trip_within_1cm(walk, case):
    sk, walks = walk
    rows, rest, scale, fps_order, all_pos = CASES[case]
    text = write_rig(rows(offset_of(sk)), rest, walks[fps_order[0]], scale, fps_order, all_pos)
    data = parse_bvh(text, f"{case}.bvh")
    jm = map_joints(data, sk)
    assert PRESET[case] in jm.how and not jm.exact
    clip = bvh_to_clip(data, sk)
    reference = bvh_to_clip(walks[fps_order[0]], sk)
    err = position_error(clip, reference, sk)
    assert err <= 1.0 and err <= 0.01 * height_of(sk), f"{case}: {err:.3f} cm of {height_of(sk):.0f} cm"
    assert np.abs(clip.contacts - reference.contacts).mean() < 0.05


def test_the_rigs_rest_pose_lands_on_the_models_as_that_pose(walk):
    """A frame of the A-pose rig at its rest (all rotations zero) puts the model's arms 45° down:
    rest offsets are aligned, not copied (copying would leave them horizontal)."""
    sk, walks = walk
    rows, rest, scale, fps_order, _ = CASES["a-pose"]
    data = parse_bvh(write_rig(rows(offset_of(sk)), rest, walks[24.0], scale, fps_order), "a.bvh")
    data.motion[:, 3:] = 0.0  # root position channels kept, every rotation zero
    quats, root, _ = retarget_bvh(data, sk)
    pos = clip_fk(quats, root, sk).numpy()[0]
    for side, x in (("L", 1), ("R", -1)):
        arm = pos[sk.names.index(f"Hand_{side}")] - pos[sk.names.index(f"UpperArm_{side}")]
        assert np.allclose(arm / np.linalg.norm(arm), [x * np.sqrt(0.5), -np.sqrt(0.5), 0], atol=1e-6)
    spine = pos[sk.names.index("Head")] - pos[0]
    assert np.allclose(spine / np.linalg.norm(spine), [0, 1, 0], atol=1e-6)


def test_a_z_up_file_is_turned_y_up(walk):
    sk, walks = walk
    text = write_rig(cmu_rows(offset_of(sk)), {}, walks[30.0], 0.45, (30.0, "ZYX"), z_up=True)
    err = position_error(bvh_to_clip(parse_bvh(text, "z.bvh"), sk), bvh_to_clip(walks[30.0], sk), sk)
    assert err <= 1.0


def test_unknown_names_fall_back_to_hierarchy_and_rest_pose(walk):
    sk, walks = walk
    rows = cmu_rows(offset_of(sk))
    text = write_rig(rows, {}, walks[120.0], 0.45, (120.0, "ZYX"))
    for i, (name, *_) in sorted(enumerate(rows), key=lambda r: -len(r[1][0])):
        text = text.replace(f" {name}\n", f" bone{i:02d}\n")
    data = parse_bvh(text, "anon.bvh")
    assert not set(data.names) & {"Hips", "LeftArm"}
    jm = map_joints(data, sk)
    assert jm.how == "hierarchy and rest pose"
    want = {"Hips": "Hips", "Spine": "Spine", "Chest": "Spine1", "Neck": "Neck", "Head": "Head",
            "Shoulder_L": "LeftShoulder", "LowerArm_R": "RightForeArm", "UpperLeg_L": "LeftUpLeg",
            "Foot_R": "RightFoot", "Toes_L": "LeftToeBase"}
    names = [r[0] for r in rows]
    for model_joint, cmu in want.items():
        assert jm.source[sk.names.index(model_joint)] == names.index(cmu), model_joint
    err = position_error(bvh_to_clip(data, sk), bvh_to_clip(walks[120.0], sk), sk)
    assert err <= 1.0


def test_guess_roles_finds_the_model_skeleton_itself(walk):
    sk, _ = walk
    roles = guess_roles([f"j{i}" for i in range(sk.num_joints)], sk.parents, rest_positions(sk.offsets, sk.parents))
    named = {role: sk.names[j] for role, j in roles.items()}
    assert named == {"hips": "Hips", "spine": "Spine", "chest": "Chest", "neck": "Neck", "head": "Head",
                     "collar_l": "Shoulder_L", "upperarm_l": "UpperArm_L", "forearm_l": "LowerArm_L",
                     "hand_l": "Hand_L", "collar_r": "Shoulder_R", "upperarm_r": "UpperArm_R",
                     "forearm_r": "LowerArm_R", "hand_r": "Hand_R", "thigh_l": "UpperLeg_L", "shin_l": "LowerLeg_L",
                     "foot_l": "Foot_L", "toe_l": "Toes_L", "thigh_r": "UpperLeg_R", "shin_r": "LowerLeg_R",
                     "foot_r": "Foot_R", "toe_r": "Toes_R"}


@pytest.mark.parametrize("prefix", ["mixamorig1:", "", "Character1:"])
def test_mixamo_names_with_any_prefix(walk, prefix):
    sk, walks = walk
    rows = mixamo_rows(offset_of(sk), prefix)
    data = parse_bvh(write_rig(rows, {}, walks[30.0], 1.0, (30.0, "ZXY")), "m.bvh")
    jm = map_joints(data, sk)
    assert "'mixamo'" in jm.how
    assert jm.source_names[jm.source[sk.names.index("Chest")]] == f"{prefix}Spine2"


def test_a_limb_that_cannot_be_mapped_is_one_clear_error(walk):
    sk, walks = walk
    text = write_rig(cmu_rows(offset_of(sk)), {}, walks[30.0], 0.45, (30.0, "ZYX")).replace("LeftForeArm", "Bone7")
    data = parse_bvh(text, "broken.bvh")
    with pytest.raises(SkeletonError) as err:
        bvh_to_clip(data, sk)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith("broken.bvh: cannot map the left arm")
    assert "LowerArm_L" in msg and "--map map.json" in msg and "JSON object" in msg


def test_a_mapping_file_maps_what_the_names_do_not(walk, tmp_path):
    sk, walks = walk
    text = write_rig(cmu_rows(offset_of(sk)), {}, walks[30.0], 0.45, (30.0, "ZYX"))
    data = parse_bvh(text.replace("LeftForeArm", "Bone7"), "renamed.bvh")
    path = tmp_path / "map.json"
    path.write_text(json.dumps({"LowerArm_L": "Bone7", "Toes_L": None}))
    jm = map_joints(data, sk, read_joint_map(path), where=str(path))
    assert "2 from" in jm.how and "rest pose for Toes_L" in jm.describe()[0]
    err = position_error(bvh_to_clip(data, sk, jm), bvh_to_clip(walks[30.0], sk), sk)
    assert err < 1.0
    for bad, why in (({"Elbow": "Bone7"}, "not a model joint"), ({"LowerArm_L": "Nope"}, "not a joint of")):
        with pytest.raises(SkeletonError, match=why):
            map_joints(data, sk, bad, where="map.json")
    path.write_text("[1, 2")
    with pytest.raises(SkeletonError, match="map.json: not a JSON mapping file"):
        read_joint_map(path)


def test_alignment_rotations():
    rng = np.random.default_rng(0)
    for _ in range(20):
        u, v = rng.normal(size=3), rng.normal(size=3)
        r = shortest_arc(u, v)
        assert np.allclose(r @ u / np.linalg.norm(u), v / np.linalg.norm(v)) and np.allclose(r @ r.T, np.eye(3))
    assert np.allclose(shortest_arc(np.array([1.0, 0, 0]), np.array([-2.0, 0, 0])) @ [1, 0, 0], [-1, 0, 0])
    q = rot("X", 30) @ rot("Y", -70)
    us = rng.normal(size=(4, 3))
    assert np.allclose(fit_rotation(us, us @ q.T), q)
    # hips: the spine exactly, the hip joints' left-right line; where the hip joints sit does not tilt it
    us = np.array([[0, 10.0, 0], [9, -6, 0], [-9, -6, 0]])
    vs = np.array([[0, 3.0, 0], [9, -8, 3], [-9, -8, 3]]) @ q.T
    assert np.allclose(align_branches(us, vs, np.array([12, 4, 4])), q)
    assert np.allclose(align_branches(us[:2], us[:2] @ q.T, np.array([12, 4])), q)
    z_up = world_rotation(np.array([0, 0.1, 1.0]), np.array([0.2, 0, 3.0]))
    assert np.allclose(z_up @ [0, 0, 1], [0, 1, 0])
    assert np.allclose(world_rotation(np.array([1.0, 0, 0]), np.array([0, 1.0, 0])), np.eye(3))


def test_onto_the_shipped_model_bone_directions_are_kept(walk):
    """The shipped skeleton's rest pose has every bone along its local x (nothing like a T-pose):
    the retargeted walk must still point every limb where the Mixamo file does, feet on the floor."""
    sk, walks = walk
    _, meta = load_checkpoint(resolve_checkpoint())
    model = Skeleton.from_dict(meta["skeleton"])
    rows = mixamo_rows(offset_of(sk))
    data = parse_bvh(write_rig(rows, {}, walks[30.0], 1.0, (30.0, "ZXY")), "m.bvh")
    quats, root, _ = retarget_bvh(data, model)
    pos = clip_fk(quats, root, model).numpy()
    _, src_pos = bvh_globals(data)
    idx = {n: i for i, n in enumerate(data.names)}
    for a, b, sa, sb in (("UpperLeg_L", "LowerLeg_L", "LeftUpLeg", "LeftLeg"), ("LowerLeg_R", "Foot_R", "RightLeg", "RightFoot"),
                         ("UpperArm_L", "LowerArm_L", "LeftArm", "LeftForeArm"), ("LowerArm_R", "Hand_R", "RightForeArm", "RightHand"),
                         ("Neck", "Head", "Neck", "Head"), ("Spine", "Chest", "Spine1", "Spine2")):
        d = pos[:, model.names.index(b)] - pos[:, model.names.index(a)]
        e = src_pos[:, idx["mixamorig:" + sb]] - src_pos[:, idx["mixamorig:" + sa]]
        cos = np.sum(d * e, -1) / np.linalg.norm(d, axis=-1) / np.linalg.norm(e, axis=-1)
        assert cos.min() > 0.999, (a, b)
    head, feet = pos[:, model.names.index("Head"), 1], pos[:, list(model.feet), 1]
    assert np.all(head > pos[:, 0, 1]) and np.all(pos[:, 0, 1] > feet.max(axis=1))
    assert 0.0 < feet.min() < 10.0  # the walk's lowest ankle is ~4.5 cm above the floor


def test_cli_retarget_writes_a_bvh_on_the_model_skeleton(walk, tmp_path, capsys):
    sk, walks = walk
    src = tmp_path / "cmu.bvh"
    src.write_text(write_rig(cmu_rows(offset_of(sk)), {}, walks[120.0], 0.45, (120.0, "ZYX")))
    out = tmp_path / "out" / "retargeted.bvh"
    assert main(["retarget", str(src), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "joint map: name preset 'cmu'" in printed and "Chest=Spine1" in printed
    back = read_bvh(out)
    _, meta = load_checkpoint(resolve_checkpoint())
    assert back.names == meta["skeleton"]["names"] and abs(back.fps - 30.0) < 1e-6 and back.num_frames == N_FRAMES
    assert [p.name for p in out.parent.iterdir()] == ["retargeted.bvh"]  # no temporary file left

    broken = tmp_path / "broken.bvh"
    broken.write_text(src.read_text().replace("LeftForeArm", "Bone7"))
    assert main(["retarget", str(broken), "--out", str(tmp_path / "x.bvh")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(broken) in err and "--map" in err
    mapping = tmp_path / "map.json"
    mapping.write_text(json.dumps({"LowerArm_L": "Bone7"}))
    assert main(["retarget", str(broken), "--out", str(tmp_path / "x.bvh"), "--map", str(mapping)]) == 0
    assert "1 from" in capsys.readouterr().out
    mapping.write_text("{")
    assert main(["retarget", str(broken), "--out", str(tmp_path / "y.bvh"), "--map", str(mapping)]) == 2
    assert str(mapping) in capsys.readouterr().err
    assert not (tmp_path / "y.bvh").exists()


@pytest.mark.realdata
def test_real_clips_through_cmu_and_mixamo_rigs_onto_the_shipped_skeleton(bandai_dir):
    """Real Bandai-Namco motion on the shipped skeleton (whose rest pose is no T-pose), written on the
    CMU and Mixamo rigs with that rest and retargeted back."""
    _, meta = load_checkpoint(resolve_checkpoint())
    model = Skeleton.from_dict(meta["skeleton"])
    original = read_bvh(min(bandai_dir.glob("*.bvh")))
    reference = bvh_to_clip(original, model)
    for rows, order, all_pos in ((cmu_rows, "ZYX", False), (mixamo_rows, "XYZ", True)):
        text = write_rig(rows(offset_of(model)), {}, original, 0.5, (original.fps, order), all_pos)
        assert position_error(bvh_to_clip(parse_bvh(text, "rig.bvh"), model), reference, model) < 0.1


def test_the_mapping_prints_in_a_few_lines(walk):
    sk, walks = walk
    data = parse_bvh(write_rig(mixamo_rows(offset_of(sk)), {}, walks[30.0], 1.0, (30.0, "ZXY")), "m.bvh")
    lines = map_joints(data, sk).describe()
    assert len(lines) <= 5 and all(len(line) <= 120 for line in lines)
    assert "under 'mixamorig:'" in lines[0] and "Chest=Spine2" in " ".join(lines)
    assert map_joints(walks[30.0], sk).describe() == [
        "joint map: the model's own joints (21 of 22 file joints; nothing to retarget)"]
