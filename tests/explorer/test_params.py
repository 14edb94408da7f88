"""The parameter table (explorer.params): state defaults come from it, validation takes exactly its
ranges, and the controller's and intents' clamps land on its bounds."""
from __future__ import annotations

import dataclasses
import math
import re

import pytest

from explorer import params as P
from explorer.controller import Controller
from explorer.state import ExplorerState, Imported, StateError, validate

OPTIONAL_PARTS = {"imported": lambda: Imported(path="/clips/walk.bvh")}  # parts that are None by default


def with_parts(state: ExplorerState) -> ExplorerState:
    for name, make in OPTIONAL_PARTS.items():
        if getattr(state, name) is None:
            setattr(state, name, make())
    return state


def get(state, path: str):
    obj = state
    for part in path.split("."):
        obj = getattr(obj, part)
    return obj


def put(state, path: str, value) -> None:
    *parents, last = path.split(".")
    obj = state
    for part in parents:
        obj = getattr(obj, part)
    setattr(obj, last, value)


def numeric_fields(obj, prefix: str = "") -> list[str]:
    """Dotted names of every int / float field in a state's dataclass tree."""
    out = []
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            out += numeric_fields(v, f"{prefix}{f.name}.")
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            out.append(prefix + f.name)
    return out


def outside(p: P.Param) -> tuple:
    """The values just below lo and just above hi."""
    if p.integer:
        return p.lo - 1, p.hi + 1
    return math.nextafter(p.lo, -math.inf), math.nextafter(p.hi, math.inf)


def test_every_numeric_state_field_is_in_the_table_and_defaults_to_its_default():
    fields = set(numeric_fields(with_parts(ExplorerState()))) - {"version"}
    assert fields == set(P.STATE_FIELDS), fields ^ set(P.STATE_FIELDS)
    st = with_parts(ExplorerState())
    for path, p in P.STATE_FIELDS.items():
        v = get(st, path)
        assert v == p.default and type(v) is type(p.default), path
    assert st.psi_strip == list(P.PSI_STRIP) and len(st.psi_strip) == P.PSI_STRIP_COUNT.default


def test_every_parameter_is_consistent():
    table = {k: v for k, v in vars(P).items() if isinstance(v, P.Param)}
    assert all(any(p is q for q in table.values()) for p in P.STATE_FIELDS.values())
    for name, p in table.items():
        assert p.lo <= p.default <= p.hi, name
        lo, hi = p.slider
        assert p.lo <= lo < hi <= p.hi, name
        if p.integer:
            assert all(isinstance(v, int) for v in (p.default, p.lo, p.hi)), name


@pytest.mark.parametrize("path", sorted(P.STATE_FIELDS))
def test_validation_takes_exactly_the_tables_range(path):
    p = P.STATE_FIELDS[path]
    for ok in (p.lo, p.hi, p.default):
        st = with_parts(ExplorerState())
        put(st, path, ok)
        validate(st)
    for bad in outside(p):
        st = with_parts(ExplorerState())
        put(st, path, bad)
        with pytest.raises(StateError, match=rf"{path}: .* is outside \[{p.lo}, {p.hi}\]"):
            validate(st)


@pytest.mark.parametrize("where, setter, p", [
    ("psi_strip[1]", lambda st, v: st.psi_strip.__setitem__(1, v), P.PSI),
    ("edit.steps.root_speed", lambda st, v: st.edit.steps.__setitem__("root_speed", v), P.EDIT_STEP),
    ("edit.slots[1]", lambda st, v: setattr(st.edit, "slots", [0, v]), P.EDIT_SLOT),
    ("latent.cluster", lambda st, v: setattr(st.latent, "cluster", v), P.CLUSTER),
])
def test_validation_of_list_and_optional_values(where, setter, p):
    for ok in (p.lo, p.hi):
        st = ExplorerState()
        setter(st, ok)
        validate(st)
    for bad in outside(p):
        st = ExplorerState()
        setter(st, bad)
        with pytest.raises(StateError, match=rf"{re.escape(where)}: .* is outside"):
            validate(st)
    st = ExplorerState()
    st.psi_strip = [0.5] * (P.PSI_STRIP_COUNT.hi + 1)
    count = P.PSI_STRIP_COUNT
    with pytest.raises(StateError, match=f"psi_strip: expected a list of {count.lo}-{count.hi} values"):
        validate(st)


def test_param_clamp():
    assert P.PSI.clamp(-3) == 0.0 and P.PSI.clamp(9) == 1.5 and isinstance(P.PSI.clamp(1), float)
    assert P.CROWD_N.clamp(0) == 1 and P.CROWD_N.clamp(1e9) == 256 and P.CROWD_N.clamp(3.7) == 3
    assert isinstance(P.CROWD_N.clamp(3.7), int)
    assert P.CROSSOVER.clamp(99, hi=14) == 14 and P.CROSSOVER.clamp(99, hi=999) == P.CROSSOVER.hi
    assert P.EDIT_SLOT.clamp(1, lo=4) == 4 and P.EDIT_SLOT.clamp(-9, lo=-99) == 0
    assert P.SPEED.slider == (0.1, 3.0) and P.JITTER.slider == (P.JITTER.lo, P.JITTER.hi)


@pytest.mark.parametrize("side", ["lo", "hi"])
def test_controller_and_intent_clamps_land_on_the_bounds(side):
    ctl = Controller(worker=None)
    big = -1e12 if side == "lo" else 1e12
    ctl.set_psi(big)
    ctl.set_t(big)
    ctl.set_speed(big)
    ctl.set_pingpong_period(big)
    ctl.set_crowd(n=int(big), jitter=big, spacing=big, seed=int(big))
    ctl.set_psi_strip([big] * 20)
    ctl.set_crossover(int(big))
    ctl.set_frame(big)
    ctl.imports.set_options(steps=int(big))
    ctl.edits.set_step("root_speed", big)
    st = ctl.state
    assert st.psi == getattr(P.PSI, side) and st.interp.t == getattr(P.INTERP_T, side)
    assert st.playback.speed == getattr(P.SPEED, side) and st.interp.period_s == getattr(P.PERIOD_S, side)
    c = st.crowd
    assert [c.n, c.jitter, c.spacing, c.seed] == [getattr(p, side) for p in (P.CROWD_N, P.JITTER, P.SPACING,
                                                                             P.CROWD_SEED)]
    assert st.psi_strip == [getattr(P.PSI, side)] * P.PSI_STRIP_COUNT.hi
    assert st.interp.crossover == (0 if side == "lo" else ctl.n_latent)  # the model's W+ slots
    assert st.playback.frame == (0.0 if side == "lo" else ctl.n_frames - 1)  # the clip's frames
    assert ctl.imports.opt_steps == getattr(P.OPT_STEPS, side)
    assert st.edit.steps == {"root_speed": getattr(P.EDIT_STEP, side)}
    validate(st)


def test_slot_range_and_seed_clamps():
    ctl = Controller(worker=None)
    ctl.edits.set_slots(-5, 99)
    assert ctl.state.edit.slots is None  # all slots
    ctl.edits.set_slots(5, 2)
    assert ctl.state.edit.slots == [5, 5]
    ctl.edits.set_slots(-1, 3)
    assert ctl.state.edit.slots == [0, 3]
    ctl.set_seed(P.SEED.hi + 6)
    assert ctl.state.latent.seed == 5 and ctl.state.latent.label == "seed 5"
    validate(ctl.state)
