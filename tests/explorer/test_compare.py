"""The compare view and the plot over time: state, pinning, the synthesised characters, the curves.
Controller + worker with the tiny real checkpoint, no window."""
from __future__ import annotations

import json

import numpy as np
import pytest
from ctl_helpers import loaded_controller, settle

from explorer import curves_over_time as C
from explorer.latents import GHOST_ROLES, broadcast, latent_w, truncate, w_avg
from explorer.scene_build import build_scene, character_colors
from explorer.state import ExplorerState, Latent, StateError, encode_w, load_state, save_state
from modi.data.synthetic import NAMES
from modi import foot_height_curve, joint_speed_curve


@pytest.fixture()
def ctl(tiny_ckpt, cache_dir):
    state = ExplorerState()
    state.map.n, state.map.method, state.map.k = 64, "pca", 4
    state.playback.continuous = False  # the 64-frame window: no continuation requests
    c = loaded_controller(tiny_ckpt, state)
    assert c.model_info is not None and c.motion is not None, c.messages
    yield c
    c.worker.close()


def test_state_keeps_the_compare_list_and_the_plot(tmp_path):
    s = ExplorerState()
    s.view = "compare"
    s.compare.pinned = [Latent(seed=4, label="seed 4"), Latent(seed=None, w=encode_w(np.ones(32)), label="W")]
    s.plot.open, s.plot.quantities, s.plot.joint = True, ["root_speed", "attr:jump_height"], "Hand_L"
    path = save_state(s, tmp_path / "s.json")
    back = load_state(path)
    assert back == s and isinstance(back.compare.pinned[1], Latent)
    old = json.loads(path.read_text())
    for key in ("compare", "plot"):
        del old[key]
    old["view"] = "single"
    (tmp_path / "old.json").write_text(json.dumps(old))
    assert load_state(tmp_path / "old.json").compare.pinned == [], "a file from before compare loads"
    for part, value, msg in (("compare", {"pinned": [{"seed": None}]}, r"compare.pinned\[0\]: needs a seed"),
                             ("compare", {"pinned": [{"seed": i} for i in range(9)]}, "at most 8"),
                             ("compare", {"pinned": "seed 3"}, "compare.pinned"),
                             ("plot", {"quantities": ["speed"]}, r"plot.quantities\[0\]"),
                             ("plot", {"quantities": ["root_speed", "root_speed"]}, "different"),
                             ("plot", {"open": 1}, "plot.open"), ("plot", {"bogus": 1}, "unknown field")):
        (tmp_path / "bad.json").write_text(json.dumps(dict(old, **{part: value})))
        with pytest.raises(StateError, match=msg):
            load_state(tmp_path / "bad.json")


def test_pin_unpin_and_pin_a_and_b(ctl):
    cmp = ctl.compare
    ctl.set_seed(3)
    assert cmp.pin_current() and not cmp.pin_current(), "the same latent is pinned once"
    ctl.set_seed(5)
    cmp.pin_current()
    assert [p.seed for p in ctl.state.compare.pinned] == [3, 5]
    ctl.state.compare.pinned[0].label = "renamed"
    assert ctl.state.latent.label == "seed 5", "a pin is a copy"
    cmp.unpin(0)
    assert [p.seed for p in ctl.state.compare.pinned] == [5]
    ctl.set_endpoint("A", seed=11)
    ctl.set_endpoint("B", seed=5)
    assert cmp.pin_endpoints() == 1, "B is seed 5, pinned already"
    assert [p.seed for p in ctl.state.compare.pinned] == [5, 11]
    cmp.unpin(7)
    assert ctl.errors and "no pinned motion 7" in ctl.errors[-1]
    for s in range(20, 40):
        ctl.set_seed(s)
        cmp.pin_current()
    assert len(ctl.state.compare.pinned) == 8 and "at most 8" in ctl.errors[-1]
    cmp.clear()
    assert ctl.state.compare.pinned == []


def test_compare_view_shows_the_current_and_the_pinned_motions(ctl):
    for s in (5, 7):
        ctl.set_seed(s)
        ctl.compare.pin_current()
    ctl.set_seed(3)
    ctl.compare.show()
    settle(ctl)
    m = ctl.motion
    assert m.roles == ["main", "pin 1", "pin 2"] and ctl.errors == []
    model, psi = ctl.session.model, ctl.state.psi
    for k, seed in enumerate((3, 5, 7)):
        want = truncate(broadcast(model, latent_w(model, {"seed": seed})), w_avg(model), psi)
        np.testing.assert_array_equal(m.w_plus[k], want)
    assert len({round(float(x), 3) for x in m.positions[:, 0]}) == 3, "side by side"
    assert np.all(m.offsets == 0), "one timeline"
    _, _, labels = build_scene(ctl.state, m, ctl.skeleton)
    texts = [t for _, t in labels]
    assert "current · seed 3" in texts and "1 · seed 5" in texts and "2 · seed 7" in texts
    compare_joints = m.joints.copy()
    ctl.set_view("single")
    for k, seed in enumerate((3, 5, 7)):
        ctl.set_seed(seed)
        settle(ctl)
        np.testing.assert_allclose(ctl.motion.joints[0], compare_joints[k], atol=1e-4)  # batch rounding
    ctl.compare.pin_current()  # seed 7 is pinned already: it is not shown twice
    ctl.set_seed(5)
    ctl.set_view("compare")
    settle(ctl)
    assert ctl.motion.roles == ["main", "pin 2"]


def test_map_click_in_the_compare_view_keeps_it(ctl):
    ctl.set_seed(5)
    ctl.compare.pin_current()
    ctl.compare.show()
    ctl.select_map_point(3)
    assert ctl.state.view == "compare"
    settle(ctl)
    assert ctl.motion.roles == ["main", "pin 1"]


def test_plot_series_are_the_shown_characters_curves(ctl):
    ctl.set_seed(5)
    ctl.compare.pin_current()
    ctl.set_seed(3)
    ctl.compare.show()
    ctl.compare.set_quantities(["joint_speed", "foot_height", "attr:root_speed"])
    ctl.compare.set_joint("Hand_L")
    settle(ctl)
    m, sk = ctl.motion, ctl.skeleton
    s = ctl.compare.series("joint_speed")
    k = list(sk.names).index("Hand_L")
    assert s.y.shape == (2, 64, 1) and (s.lo, s.hi) == (0, 64) and s.note == ""
    np.testing.assert_allclose(s.y[..., 0], joint_speed_curve(m.joints)[..., k])
    np.testing.assert_allclose(s.colors, character_colors(ctl.state, m))
    assert s.names == ["current", "pin 1"] and "Hand_L" in s.title
    feet = ctl.compare.series("foot_height")
    np.testing.assert_allclose(feet.y, foot_height_curve(m.joints, sk.feet))
    attr = ctl.compare.series("attr:root_speed")
    assert attr.y.shape == (2, 64, 1) and np.isfinite(attr.y).all()
    ctl.compare.set_joint("NoSuchJoint")
    assert "NoSuchJoint" in ctl.errors[-1] and ctl.state.plot.joint == "Hand_L"
    ctl.compare.set_quantities(["speed"])
    assert ctl.state.plot.quantities == ["joint_speed", "foot_height", "attr:root_speed"]


def walk(speeds_m_s) -> np.ndarray:
    """(1, T, J, 3) joints of the synthetic skeleton: a rigid pose whose hips move along X at
    speeds_m_s[t] between frames t and t + 1 (T = len + 1)."""
    pose = np.random.default_rng(0).normal(0, 0.3, (len(NAMES), 3))
    x = np.concatenate([[0.0], np.cumsum(np.asarray(speeds_m_s) / 30.0)])
    j = np.repeat(pose[None], len(x), 0)
    j[..., 0] += x[:, None]
    return j[None]


def test_quantities_against_hand_computed_values():
    j = walk([1.0] * 32 + [2.0] * 32)  # 65 frames: 1 m/s up to frame 32, then 2 m/s
    c = np.zeros(j.shape[:2] + (2,))
    hand = list(NAMES).index("Hand_R")
    speed = C.curves("joint_speed", j, c, NAMES, (16, 20))  # '' = the right hand
    np.testing.assert_allclose(speed[0, :32, 0], 1.0)
    np.testing.assert_allclose(speed[0, 32, 0], 1.5)  # central difference across the change
    np.testing.assert_allclose(speed[0, 33:, 0], 2.0)
    np.testing.assert_allclose(C.curves("root_speed", j, c, NAMES, (16, 20))[0, :, 0], speed[0, :, 0])
    np.testing.assert_allclose(C.curves("foot_height", j, c, NAMES, (16, 20))[0], j[0][:, [16, 20], 1])
    assert C.resolve_joint(NAMES, "") == hand
    # the attribute scores the 16 frames around t (15 steps): 1 m/s while the window ends by frame
    # 32 (t <= 25), 2 m/s once it starts there (t >= 40); at t = 32 the window is frames 24..39:
    # 8 steps at 1 m/s, 7 at 2 m/s
    score = C.curves("attr:root_speed", j, c, NAMES, (16, 20))[0, :, 0]
    np.testing.assert_allclose(score[:26], 1.0)
    np.testing.assert_allclose(score[40:], 2.0)
    np.testing.assert_allclose(score[32], 22 / 15)
    assert np.all(np.diff(score) >= -1e-12), "rises through the change"


def test_span_of_a_long_motion_follows_the_playhead():
    assert C.span(64, 10) == (0, 64)
    assert C.span(3000, 0) == (0, C.PLOT_SPAN)
    assert C.span(3000, 1000) == (660, 660 + C.PLOT_SPAN)  # 1000 − 300 = 700, down to a multiple of 60
    assert C.span(3000, 2990) == (3000 - C.PLOT_SPAN, 3000)
    assert C.GHOSTS == GHOST_ROLES
    assert C.plotted(["main", "ghost A", "ghost B"]) == [0]
    assert C.plotted(["main"] + ["agent"] * 20) == list(range(C.MAX_CURVES))
