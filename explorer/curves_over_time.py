"""The plot over time's quantities: names, units and per-frame curves of the shown characters.

Quantities: ``joint_speed`` (one chosen joint, m/s), ``root_speed`` (horizontal speed of joint 0,
m/s), ``foot_height`` (height of the left and right foot joints, m) and ``attr:<name>`` for every
attribute of ``modi.ATTRIBUTES``.  The attributes score whole windows only, so their curve is a
sliding-window score: the value at frame t scores the ``SCORE_WINDOW`` frames around t
(``modi.sliding_score``).  Frames are at 30 fps.  A long (endless) motion is plotted
over at most ``PLOT_SPAN`` frames around the playhead (``span``).  Pure numpy, no GL; imports nothing
of the explorer (``state`` validates the plot's choices with it).

    y = curves("joint_speed", joints, contacts, names, feet, joint="Hand_R")   # (B, T, 1) m/s
"""

from __future__ import annotations

import numpy as np

from modi import ModiError
from modi import foot_height_curve, joint_speed_curve, root_speed_curve, sliding_score

FPS = 30.0  # the explorer's frame rate (scene_build.FPS; not imported: the state validates with this module)
QUANTITIES = ("joint_speed", "root_speed", "foot_height")
ATTR = "attr:"  # prefix of an attribute score's quantity name
SCORE_WINDOW = 16  # frames each sliding attribute score sees
PLOT_SPAN = 600  # frames of a long motion plotted at once (20 s)
SPAN_STEP = 60  # the span's start moves in steps of this many frames (curves are cached per span)
MAX_CURVES = 9  # characters plotted (a crowd: its first 9)
GHOSTS = ("ghost A", "ghost B", "ghost original")  # roles that get no curve (latents.GHOST_ROLES)


def quantity_names() -> list[str]:
    """Every quantity the plot knows, in menu order."""
    from modi import ATTRIBUTES

    return list(QUANTITIES) + [ATTR + a for a in ATTRIBUTES]


def is_quantity(name) -> bool:
    return isinstance(name, str) and name in quantity_names()


def describe(q: str, joint_name: str = "") -> tuple[str, str]:
    """(title, unit) of quantity q, e.g. ('speed of Hand_R', 'm/s')."""
    if q == "joint_speed":
        return f"speed of {joint_name or 'a joint'}", "m/s"
    if q == "root_speed":
        return "root speed (horizontal)", "m/s"
    if q == "foot_height":
        return "foot height (left solid, right faint)", "m"
    return f"{q[len(ATTR):]} (sliding {SCORE_WINDOW} frames)", "score"


def resolve_joint(names, joint: str) -> int:
    """Index of joint ``joint`` in names; '' -> the right hand when the roles find one, else the last joint.
    ModiError when a named joint is not in the skeleton."""
    names = list(names)
    if joint:
        if joint not in names:
            raise ModiError(f"no joint {joint!r} in this skeleton")
        return names.index(joint)
    roles = _roles(names)
    return roles["r_hand"] if roles is not None else len(names) - 1


def _roles(names):
    """modi.JointRoles of the skeleton, or None when the attribute scores cannot name its joints."""
    from modi import JointRoles

    try:
        return JointRoles.from_names(list(names))
    except ModiError:
        return None


def plotted(roles, limit: int = MAX_CURVES) -> list[int]:
    """Indices of the characters that get a curve: not the A/B ghosts, at most ``limit``."""
    return [i for i, r in enumerate(roles) if r not in GHOSTS][:limit]


def span(n_frames: int, frame: float, width: int = PLOT_SPAN, step: int = SPAN_STEP) -> tuple[int, int]:
    """[lo, hi) frames plotted: the whole motion when it has at most ``width`` frames, else ``width``
    frames around ``frame`` whose start is a multiple of ``step``."""
    n = int(n_frames)
    if n <= width:
        return 0, n
    lo = int(np.floor(max(float(frame) - width / 2, 0) / step) * step)
    lo = min(lo, n - width)
    return lo, lo + width


def _attribute(name: str, joints: np.ndarray, contacts, names) -> np.ndarray:
    """(B, T) sliding-window score of attribute ``name``."""
    from modi import score_attributes

    roles = _roles(names)
    if roles is None:
        raise ModiError("the attribute scores cannot find the body parts of this skeleton")
    return sliding_score(lambda j, c: score_attributes(name, j, roles, contacts=c), joints, SCORE_WINDOW, contacts)


def curves(q: str, joints, contacts, names, feet, joint: str = "") -> np.ndarray:
    """(B, T, K) float64 curve(s) of quantity q for joints (B, T, J, 3) metres and contacts (B, T, 2):
    K = 2 for foot_height (left, right), else 1."""
    j = np.asarray(joints, np.float64)
    if q == "joint_speed":
        k = resolve_joint(names, joint)
        return joint_speed_curve(j[:, :, k:k + 1], FPS)
    if q == "root_speed":
        return root_speed_curve(j, FPS)[..., None]
    if q == "foot_height":
        return foot_height_curve(j, feet)
    if q.startswith(ATTR) and is_quantity(q):
        return _attribute(q[len(ATTR):], j, contacts, names)[..., None]
    raise ModiError(f"{q!r} is not a plot quantity; known: {', '.join(quantity_names())}")
