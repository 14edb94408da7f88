"""Joint-name presets for retargeting (data only; the logic is in :mod:`modi.motion.retarget`).

Every skeleton is described through the same body *roles* (``hips``, ``upperarm_l`` ...). A
preset gives, per role, the joint name (or a tuple of alternative names) a convention uses.
Names compare case-insensitively after dropping a namespace prefix (``mixamorig:``,
``mixamorig1:``, ``Character1:`` ...). Presets are tried in order and the first that maps the
most required joints wins (Mixamo before CMU: a Mixamo file also has CMU's names).
"""
from __future__ import annotations

SIDES = ("l", "r")
CENTRE = ("hips", "spine", "chest", "neck", "head")
ARM = ("collar", "upperarm", "forearm", "hand")
LEG = ("thigh", "shin", "foot", "toe")
ROLES = CENTRE + tuple(f"{part}_{s}" for s in SIDES for part in ARM + LEG)

# a model joint with one of these roles must be mapped; the others are filled from the rest pose
REQUIRED = ("hips", "chest", "head") + tuple(f"{part}_{s}" for s in SIDES
                                             for part in ("upperarm", "forearm", "hand", "thigh", "shin", "foot"))

LIMBS = {"spine": CENTRE, "left arm": tuple(f"{p}_l" for p in ARM), "right arm": tuple(f"{p}_r" for p in ARM),
         "left leg": tuple(f"{p}_l" for p in LEG), "right leg": tuple(f"{p}_r" for p in LEG)}


def sided(centre: dict, left: dict, right: dict) -> dict:
    """One preset from its centre names and its per-side names ({part: name})."""
    out = dict(centre)
    out.update({f"{part}_l": name for part, name in left.items()})
    out.update({f"{part}_r": name for part, name in right.items()})
    return out


PRESETS: dict[str, dict[str, str | tuple[str, ...]]] = {
    # the training data (Bandai-Namco): the model's own names
    "modi": sided(
        {"hips": "Hips", "spine": "Spine", "chest": "Chest", "neck": "Neck", "head": "Head"},
        {"collar": "Shoulder_L", "upperarm": "UpperArm_L", "forearm": "LowerArm_L", "hand": "Hand_L",
         "thigh": "UpperLeg_L", "shin": "LowerLeg_L", "foot": "Foot_L", "toe": "Toes_L"},
        {"collar": "Shoulder_R", "upperarm": "UpperArm_R", "forearm": "LowerArm_R", "hand": "Hand_R",
         "thigh": "UpperLeg_R", "shin": "LowerLeg_R", "foot": "Foot_R", "toe": "Toes_R"}),
    # Mixamo, with or without the mixamorig: prefix (Spine and the fingers are absorbed)
    "mixamo": sided(
        {"hips": "Hips", "spine": "Spine1", "chest": "Spine2", "neck": "Neck", "head": "Head"},
        {"collar": "LeftShoulder", "upperarm": "LeftArm", "forearm": "LeftForeArm", "hand": "LeftHand",
         "thigh": "LeftUpLeg", "shin": "LeftLeg", "foot": "LeftFoot", "toe": "LeftToeBase"},
        {"collar": "RightShoulder", "upperarm": "RightArm", "forearm": "RightForeArm", "hand": "RightHand",
         "thigh": "RightUpLeg", "shin": "RightLeg", "foot": "RightFoot", "toe": "RightToeBase"}),
    # CMU / Xia 31 joints (LHipJoint, LowerBack, Neck1 and the fingers are absorbed)
    "cmu": sided(
        {"hips": "Hips", "spine": "Spine", "chest": "Spine1", "neck": "Neck", "head": "Head"},
        {"collar": "LeftShoulder", "upperarm": "LeftArm", "forearm": "LeftForeArm", "hand": "LeftHand",
         "thigh": "LeftUpLeg", "shin": "LeftLeg", "foot": "LeftFoot", "toe": ("LeftToeBase", "LeftToe")},
        {"collar": "RightShoulder", "upperarm": "RightArm", "forearm": "RightForeArm", "hand": "RightHand",
         "thigh": "RightUpLeg", "shin": "RightLeg", "foot": "RightFoot", "toe": ("RightToeBase", "RightToe")}),
    # the CMU MotionBuilder conversion (lButtock and the fingers are absorbed)
    "cmu-mb": sided(
        {"hips": ("hip", "hips"), "spine": "abdomen", "chest": "chest", "neck": "neck", "head": "head"},
        {"collar": "lCollar", "upperarm": "lShldr", "forearm": "lForeArm", "hand": "lHand",
         "thigh": "lThigh", "shin": "lShin", "foot": "lFoot", "toe": ("lToe", "lToes")},
        {"collar": "rCollar", "upperarm": "rShldr", "forearm": "rForeArm", "hand": "rHand",
         "thigh": "rThigh", "shin": "rShin", "foot": "rFoot", "toe": ("rToe", "rToes")}),
}
