"""Planted feet for motion that arrives window by window (the explorer's endless playback).

:func:`modi.apps.footik.clean_feet` pins each contact run at its mean position, which needs the
whole run: cleaning a stream window by window with it would move a foot at every hand-over whose
run crosses it. :func:`plant_feet` decides frame by frame from what came before only. A contact
run pins the ankle where it lands; once the ankle has moved clearly more than the toe since the
landing (the heel is rising) the toe is pinned instead, where it is at that frame; after the run
the pin fades out over ``blend_out`` frames from the weight it had (a new pin takes hold over
``blend_in`` frames, so a contact of a frame or two barely moves the foot). A foot that comes down
again while its last pin fades is planted where it is shown, at once. Everything one frame needs of the past is in a small
state array, so cleaning frames [0, t) and then [t, T) with the state carried over gives exactly
the frames that cleaning [0, T) at once gives.

It works on joint positions (B, T, J, 3) in any unit: the knee and the foot (with its children)
move, the leg's bones keep their lengths, the knee bends in the plane it bent in, nothing else
changes.
"""
from __future__ import annotations

import numpy as np

from modi.apps.footik import two_bone_positions
from modi.motion.retarget import children_of, subtree
from modi.motion.skeleton import Skeleton

# state (B, 2 feet, STATE_SIZE): what the next frame needs of the past
PHASE, AGE, OUT, LAST, HELD = 0, 1, 2, 3, 4  # phase: 0 free, 1 ankle pinned, 2 toe pinned; frames
#   in the run; frames since it ended; its anchor (1, 2); the pin's weight when it ended
PIN_A, PIN_T, ANKLE0, TOE0 = slice(5, 8), slice(8, 11), slice(11, 14), slice(14, 17)  # pins; where
STATE_SIZE = 17    # the generated ankle and toe were at the landing
BLEND_OUT = 4      # frames over which a pin fades after its contact run
BLEND_IN = 2       # frames over which a new pin takes hold after landing
ROLL = 2.0         # the toe takes over once the ankle has moved this many times farther than it


def new_state(batch: int) -> np.ndarray:
    """(B, 2, STATE_SIZE) float64: both feet free, nothing fading."""
    st = np.zeros((batch, 2, STATE_SIZE))
    st[..., OUT] = -1.0
    return st


def _smooth(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _shift(st: np.ndarray, anchor: np.ndarray, ankle: np.ndarray, toe: np.ndarray) -> np.ndarray:
    """(B, 2, 3) how far the pins would move the ankle: to the ankle pin, or by the toe's to its pin."""
    return np.where((anchor == 2)[..., None], st[..., PIN_T] - toe, st[..., PIN_A] - ankle)


def _fading(st: np.ndarray, blend_out: int) -> np.ndarray:
    """(B, 2) the weight of a pin that is fading out (0 where none is): from the weight it had
    reached, so a contact of a frame or two barely touches the foot."""
    out = st[..., OUT]
    return np.where(out >= 0, st[..., HELD] * _smooth(1.0 - (out + 1.0) / (blend_out + 1.0)), 0.0)


def plant_step(st: np.ndarray, ankle: np.ndarray, toe: np.ndarray, on: np.ndarray,
               blend_out: int = BLEND_OUT, blend_in: int = BLEND_IN) -> tuple[np.ndarray, np.ndarray]:
    """One frame: st (B, 2, STATE_SIZE) updated in place; ankle, toe (B, 2, 3); on (B, 2) bool.
    Returns the ankle goal (B, 2, 3) and its weight (B, 2) in [0, 1] (0: the foot as generated)."""
    landing = on & (st[..., PHASE] == 0)
    again = landing & (st[..., OUT] >= 0)  # down again while the last pin fades: planted where it is shown
    shown = ankle + _fading(st, blend_out)[..., None] * _shift(st, st[..., LAST], ankle, toe)
    st[landing, PIN_A] = ankle[landing]
    st[again, PIN_A] = shown[again]
    st[landing, ANKLE0] = ankle[landing]
    st[landing, TOE0] = toe[landing]
    st[landing, AGE] = -1.0
    st[again, AGE] = blend_in - 1.0  # held at once: no jump from the fading pin
    st[landing, PHASE] = 1.0
    st[on, AGE] += 1.0
    st[on, OUT] = -1.0
    moved_ankle = np.linalg.norm(ankle - st[..., ANKLE0], axis=-1)
    moved_toe = np.linalg.norm(toe - st[..., TOE0], axis=-1)
    roll = on & (st[..., PHASE] == 1) & (moved_ankle > ROLL * moved_toe + 1e-9)
    st[roll, PIN_T] = st[roll, PIN_A] + toe[roll] - ankle[roll]  # no jump: the ankle goal stays put
    st[roll, PHASE] = 2.0
    ended = ~on & (st[..., PHASE] > 0)
    st[ended, LAST] = st[ended, PHASE]
    st[ended, PHASE] = 0.0
    st[ended, OUT] = 0.0
    shift = _shift(st, np.where(on, st[..., PHASE], st[..., LAST]), ankle, toe)
    fading = ~on & (st[..., OUT] >= 0)
    weight = _fading(st, blend_out)
    weight[on] = _smooth((st[on, AGE] + 1.0) / (blend_in + 1.0)) if blend_in > 0 else 1.0
    st[on, HELD] = weight[on]
    st[fading, OUT] += 1.0
    st[fading & (st[..., OUT] >= blend_out), OUT] = -1.0
    return ankle + weight[..., None] * shift, weight


def plant_feet(joints: np.ndarray, contacts: np.ndarray, skeleton: Skeleton, state: np.ndarray | None = None,
               threshold: float = 0.5, blend_out: int = BLEND_OUT,
               blend_in: int = BLEND_IN) -> tuple[np.ndarray, np.ndarray]:
    """Feet planted while their contact (B, T, 2) is over ``threshold``: joints (B, T, J, 3) ->
    (joints (B, T, J, 3) of the same dtype, the state after the last frame (B, 2, STATE_SIZE)).
    ``state``: where the previous call left off (None: both feet free before frame 0)."""
    joints = np.asarray(joints)
    out = joints.astype(np.float64, copy=True)
    b, t = out.shape[:2]
    st = new_state(b) if state is None else np.array(state, np.float64, copy=True)
    if st.shape != (b, 2, STATE_SIZE):
        raise ValueError(f"foot state of shape {st.shape} for {b} motions (expected {(b, 2, STATE_SIZE)})")
    feet, toes = list(skeleton.feet), list(skeleton.toes)
    on = np.asarray(contacts)[..., :2] > threshold
    goal, weight = np.empty((b, t, 2, 3)), np.zeros((b, t, 2))
    for f in range(t):
        goal[:, f], weight[:, f] = plant_step(st, out[:, f, feet], out[:, f, toes], on[:, f], blend_out, blend_in)
    par, kids = skeleton.parents, children_of(skeleton.parents)
    for side, ankle in enumerate(feet):
        knee = int(par[ankle])
        hip = int(par[knee]) if knee >= 0 else -1
        moved = weight[..., side] > 0
        if hip < 0 or not moved.any():
            continue
        rows = out[moved]  # (n, J, 3) the frames this foot's pin moves
        new_knee, new_ankle = two_bone_positions(rows[:, hip], rows[:, knee], rows[:, ankle], goal[..., side, :][moved])
        shift = new_ankle - rows[:, ankle]
        rows[:, knee] = new_knee
        rows[:, subtree(kids, ankle)] += shift[:, None]
        out[moved] = rows
    return out.astype(joints.dtype), st
