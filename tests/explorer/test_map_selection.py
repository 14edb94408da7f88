"""The map that explains itself, interactively: box / lasso selection and filters (pure maths and
through the controller), hover previews from the worker (LRU), crowd from selection (exactly the
selected W, reproduced from the state file headless), and a scripted window run under Xvfb."""
from __future__ import annotations

import json

import numpy as np
import pytest
from ctl_helpers import loaded_controller, settle

from explorer import mapgeo
from explorer.latents import crowd_layout, frame_offsets
from explorer.map_colours import MapMotion
from explorer.map_select import dimmed, filter_mask, select_indices
from explorer.state import ExplorerState, StateError, decode_w, load_state, save_state, validate
from explorer.stickfig import bones, figure_frames, fit_unit_box, frame_at, view_3q

GRID = np.array([[x, y] for y in (0.1, 0.3, 0.5, 0.7, 0.9) for x in (0.1, 0.3, 0.5, 0.7, 0.9)])  # (25, 2)


# ----------------------------------------------------------------------------------- geometry
def test_box_keeps_its_edges_and_either_corner_order():
    inside = mapgeo.in_box(GRID, [0.7, 0.3], [0.3, 0.5])  # corners given top-right, bottom-left
    assert sorted(np.flatnonzero(inside)) == [6, 7, 8, 11, 12, 13]
    assert not mapgeo.in_box(GRID, [0.31, 0.31], [0.49, 0.49]).any()


def test_lasso_square_concave_and_self_crossing():
    sq = [[0.2, 0.2], [0.6, 0.2], [0.6, 0.6], [0.2, 0.6]]
    assert sorted(np.flatnonzero(mapgeo.in_polygon(GRID, sq))) == [6, 7, 11, 12]
    ell = [[0.0, 0.0], [1.0, 0.0], [1.0, 0.4], [0.4, 0.4], [0.4, 1.0], [0.0, 1.0]]  # an L: the notch is out
    got = set(np.flatnonzero(mapgeo.in_polygon(GRID, ell)))
    want = {i for i, (x, y) in enumerate(GRID) if y < 0.4 or x < 0.4}
    assert got == want and 24 not in got and 0 in got
    bow = [[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]  # a bow tie: its two triangles, not the gaps
    pts = np.array([[0.5, 0.2], [0.5, 0.8], [0.2, 0.5], [0.8, 0.5]])
    assert mapgeo.in_polygon(pts, bow).tolist() == [False, False, True, True]
    assert not mapgeo.in_polygon(GRID, sq[:2]).any()


def test_nearest_allowed_skips_what_the_filter_drops():
    keep = np.ones(len(GRID), bool)
    keep[12] = False
    assert mapgeo.nearest_allowed(GRID, [0.5, 0.5])[0] == 12
    i, d = mapgeo.nearest_allowed(GRID, [0.5, 0.5], keep)
    assert i in (7, 11, 13, 17) and d == pytest.approx(0.2)
    assert mapgeo.nearest_allowed(GRID, [0.5, 0.5], np.zeros(len(GRID), bool)) == (None, float("inf"))


# ----------------------------------------------------------------------------------- filters
def motion_of(n: int) -> MapMotion:
    pred = (np.arange(n) % 3).astype(np.int32)  # walk, run, jump, walk, ...
    speed = np.linspace(0.0, 2.4, n).astype(np.float32)
    speed[4] = np.nan
    return MapMotion("h", n, ["walk", "run", "jump"], pred, None, {"root_speed": speed})


def test_filter_mask_by_action_and_range():
    mm = motion_of(25)
    assert filter_mask(25, mm) is None and filter_mask(24, mm, ["walk"]) is None, "no filter, or another map"
    walk = filter_mask(25, mm, ["walk"])
    assert np.flatnonzero(walk).tolist() == list(range(0, 25, 3))
    fast = filter_mask(25, mm, None, "root_speed", [1.0, 2.0])
    s = mm.scores["root_speed"]
    assert fast.tolist() == [bool(1.0 <= v <= 2.0) for v in s] and not fast[4]
    both = filter_mask(25, mm, ["walk", "jump"], "root_speed", [1.0, 2.0])
    assert both.tolist() == [bool(f and p != 1) for f, p in zip(fast, mm.pred)]
    no_clf = MapMotion("h", 25, [], None, None, mm.scores)
    assert filter_mask(25, no_clf, ["walk"]) is None, "an action filter needs predicted actions"
    keep = filter_mask(25, mm, ["run"])
    assert select_indices(GRID, ("box", [0, 0], [1, 0.35]), keep) == [1, 4, 7]
    assert select_indices(GRID, ("lasso", [[0, 0], [1, 0], [1, 0.35], [0, 0.35]])) == list(range(10))
    col = dimmed(None, keep)
    assert col[1].tolist() == pytest.approx([0.7] * 3) and col[0].max() < 0.2


# ----------------------------------------------------------------------------------- stick figures
def test_stick_figure_is_root_centred_upright_and_fits_its_box():
    t = np.arange(64)
    joints = np.zeros((64, 3, 3))
    joints[:, :, 0] = 0.05 * t[:, None]  # walking along +x
    joints[:, 1, 1], joints[:, 2, 1] = 1.0, 1.7  # a spine above the root
    view = view_3q(joints)
    assert np.allclose(view[:, 0, 0], 0.0), "the root stays over the origin however far it walks"
    fig = figure_frames(joints)
    assert fig.shape == (64, 3, 2) and fig.min() >= 0.079 and fig.max() <= 0.921
    assert (fig[:, 2, 1] < fig[:, 1, 1]).all() and (fig[:, 1, 1] < fig[:, 0, 1]).all(), "head up = smaller y"
    assert np.allclose(fig[0], fig[63]), "one scale for the clip: a steady figure looks the same"
    assert fit_unit_box(np.zeros((2, 3, 2))).tolist() == [[[0.5, 0.5]] * 3] * 2
    assert bones([-1, 0, 1, 1]).tolist() == [[1, 0], [2, 1], [3, 1]]
    assert [frame_at(s, 64) for s in (0.0, 1.0, 64 / 30 + 0.01)] == [0, 30, 0]


# ----------------------------------------------------------------------------------- state
def test_state_round_trip_validation_and_old_files(tmp_path):
    s = ExplorerState()
    s.map.selection, s.map.gallery = [3, 5, 9], True
    s.map.filter_actions, s.map.filter_attribute, s.map.filter_range = ["walk"], "root_speed", [0.5, 1.5]
    from explorer.state import encode_w

    s.crowd.members, s.crowd.members_w, s.crowd.n = [3, 5], encode_w(np.ones((2, 8))), 2
    path = save_state(s, tmp_path / "s.json")
    assert load_state(path) == s
    old = json.loads(path.read_text())
    for k in ("selection", "gallery", "filter_actions", "filter_attribute", "filter_range"):
        old["map"].pop(k)
    for k in ("members", "members_w"):
        old["crowd"].pop(k)
    old["crowd"]["n"] = 1
    (tmp_path / "old.json").write_text(json.dumps(old))
    o = load_state(tmp_path / "old.json")
    assert o.map.selection is None and o.map.gallery is False and o.crowd.members is None
    bad = [("map.selection", lambda t: setattr(t.map, "selection", [1, 1]), "repeat"),
           ("map.selection", lambda t: setattr(t.map, "selection", [-1]), r"selection\[0\]"),
           ("map.filter_range", lambda t: setattr(t.map, "filter_range", [2.0, 1.0]), "above"),
           ("map.filter_range", lambda t: setattr(t.map, "filter_attribute", None), "needs map.filter_attribute"),
           ("map.filter_attribute", lambda t: setattr(t.map, "filter_attribute", "nope"), "not an attribute"),
           ("map.gallery", lambda t: setattr(t.map, "gallery", 1), "true/false"),
           ("crowd.members", lambda t: setattr(t.crowd, "members_w", None), "both or neither"),
           ("crowd.members", lambda t: setattr(t.crowd, "n", 3), "2 members for a crowd of 3"),
           ("crowd.members_w", lambda t: setattr(t.crowd, "members_w", encode_w(np.ones(7))), "one W per")]
    for where, spoil, msg in bad:
        t = s.copy()
        spoil(t)
        with pytest.raises(StateError, match=msg):
            validate(t)


# ----------------------------------------------------------------------------------- controller
@pytest.fixture()
def ctl(tiny_ckpt, cache_dir):
    state = ExplorerState()
    state.map.n, state.map.method, state.map.k = 96, "pca", 4
    state.psi = 1.0
    c = loaded_controller(tiny_ckpt, state)
    assert c.model_info is not None and c.map_stage == "final" and c.motion is not None, c.messages
    yield c
    c.worker.close()


def test_box_and_lasso_select_the_points_inside_and_kept(ctl):
    xy = ctl.map.coords
    ctl.selection.box([0.2, 0.2], [0.7, 0.8])
    want = [i for i, (x, y) in enumerate(xy) if 0.2 <= x <= 0.7 and 0.2 <= y <= 0.8]
    assert want and ctl.state.map.selection == want
    tri = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]
    ctl.selection.lasso(tri)
    assert ctl.state.map.selection == [i for i, (x, y) in enumerate(xy) if x + y < 1.0]
    n = len(ctl.map.w)
    ctl.map_motion = motion_of(n)  # measured actions and scores of these samples (as the map job makes them)
    ctl.selection.set_filter(actions=["walk"])
    walk = set(range(0, n, 3))
    assert set(ctl.state.map.selection) <= walk, "the selection loses what the filter drops"
    ctl.selection.box([0, 0], [1, 1])
    assert ctl.state.map.selection == sorted(walk)
    run = 1  # a filtered-out point: not pickable
    assert ctl.selection.pick(xy[run], 1e-6) is None and ctl.selection.pick(xy[0], 1e-6) == 0
    ctl.click_map(xy[run], pick_radius=1e-6)
    assert ctl.state.map.selected != run
    ctl.selection.toggle_action("run")
    assert ctl.state.map.filter_actions == ["walk", "run"]
    ctl.selection.toggle_action("jump")
    assert ctl.state.map.filter_actions is None, "every action kept = no filter"
    ctl.selection.set_filter(attribute="root_speed", rng=[0.0, 0.5])
    ctl.selection.box([0, 0], [1, 1])
    assert ctl.state.map.selection == [i for i in range(n) if motion_of(n).scores["root_speed"][i] <= 0.5]
    ctl.selection.set_filter(rng=[2.0, 1.0])
    assert "filter_range" in ctl.errors[-1] and ctl.state.map.filter_range == [0.0, 0.5]
    ctl.selection.clear()
    assert ctl.state.map.selection is None


def test_crowd_from_selection_shows_exactly_those_w_and_headless_reproduces_it(ctl, tiny_ckpt, tmp_path):
    from explorer.headless import HeadlessSession

    ctl.selection.box([0.0, 0.0], [0.6, 0.6])
    sel = ctl.state.map.selection
    assert sel and len(sel) > 2
    ctl.set_crowd(layout="circle", time_offsets=True, seed=3)
    ctl.selection.crowd()
    settle(ctl)
    mo, L = ctl.motion, ctl.model_info.n_latent
    assert mo.roles == ["main"] + ["agent"] * (len(sel) - 1)
    want = np.repeat(ctl.map.w[sel][:, None, :], L, 1)  # ψ = 1: the samples' own W, no jitter
    assert np.array_equal(mo.w_plus, want)
    np.testing.assert_array_equal(mo.positions, crowd_layout(len(sel), "circle", ctl.state.crowd.spacing, 3))
    np.testing.assert_array_equal(mo.offsets, frame_offsets(len(sel), 3, True))
    assert ctl.state.crowd.members == sel and np.array_equal(decode_w(ctl.state.crowd.members_w),
                                                             ctl.map.w[sel].reshape(-1))
    ctl.set_psi(0.5)
    settle(ctl)
    avg = ctl.session.model.w_avg.numpy().reshape(-1)
    np.testing.assert_allclose(ctl.motion.w_plus[:, 0], avg + np.float32(0.5) * (ctl.map.w[sel] - avg), atol=1e-6)
    ctl.state.playback.playing = False
    save_state(ctl.state, tmp_path / "crowd.json")
    hs = HeadlessSession(str(tiny_ckpt), load_state(tmp_path / "crowd.json"))  # no map in headless
    try:
        assert np.array_equal(hs.controller.motion.w_plus, ctl.motion.w_plus)
    finally:
        hs.close()
    ctl.select_map_point(sel[1])  # playing one sample again: the crowd goes back to its old size
    settle(ctl)
    assert ctl.state.crowd.members is None and ctl.state.crowd.n == 1 and len(ctl.motion.roles) == 1


def test_previews_come_from_the_worker_and_stay_in_an_lru(ctl):
    pv = ctl.previews
    assert pv.get(7) is None
    pv.want([7])
    ctl.update(0.0)  # the request goes out
    settle(ctl)
    fig = pv.get(7)
    import torch

    joints = ctl.session.model.synthesize(torch.as_tensor(ctl.map.w[7:8]), fast=True).joints[0]
    np.testing.assert_allclose(fig, figure_frames(joints), atol=1e-5)
    assert pv.bones.tolist() == bones(ctl.model_info.parents).tolist()
    ran = len(ctl.worker.ran["preview"])
    pv.want([7])
    ctl.update(0.0)
    assert len(ctl.worker.ran["preview"]) == ran and not ctl.worker.busy("preview"), "cached: no new job"
    pv.capacity = 4
    pv.want(list(range(10, 16)))  # one batch of 6 into an LRU of 4: the first two fall out
    ctl.update(0.0)
    settle(ctl)
    assert [i in pv for i in range(10, 16)] == [False, False, True, True, True, True] and 7 not in pv
    assert len(pv) == 4
    ctl.request_map(force=True)  # the same map again: the same W, the figures stay
    settle(ctl)
    assert 15 in pv
    ctl.set_map_params(n=64)  # another map: other W, the figures go
    settle(ctl)
    assert len(pv) == 0


# ----------------------------------------------------------------------------------- the window
@pytest.mark.gl
def test_window_hover_select_crowd_gallery_filter(tiny_ckpt, tmp_path, xvfb_display):
    from PIL import Image
    from test_window import run_window

    from explorer.headless import HeadlessSession

    st = ExplorerState()
    st.map.n, st.map.method, st.map.k = 128, "pca", 4
    save_state(st, tmp_path / "start.json")
    shots = {k: tmp_path / f"{k}.png" for k in ("hover", "selected", "crowd", "gallery", "filtered")}
    script = [
        {"wait": "motion", "timeout": 60}, {"wait": "map_final", "timeout": 60},
        {"hover_map_point": "isolated"}, {"frames": 2}, {"screenshot": str(shots["hover"])},
        {"mouse": [5, 5]}, {"frames": 2}, {"hover_map_point": "isolated"},
        {"box_select": [[0.05, 0.05], [0.55, 0.55]]}, {"frames": 2},
        {"lasso_select": [[0.1, 0.1], [0.55, 0.1], [0.55, 0.5], [0.1, 0.55]]}, {"mouse": [5, 5]}, {"frames": 2},
        {"screenshot": str(shots["selected"])},
        {"click": "selection_crowd", "until": "motion", "timeout": 30}, {"frames": 2},
        {"screenshot": str(shots["crowd"])},
        {"click": "selection_gallery"}, {"wait": "gallery", "timeout": 30}, {"mouse": [5, 5]}, {"frames": 2},
        {"screenshot": str(shots["gallery"])},
        {"click": "filter_toggle"}, {"click": "filter_range_on"}, {"frames": 2},
        {"drag": "filter_range", "from": 0.9, "to": 0.1, "frames": 20},  # the range's upper end, leftwards
        {"mouse": [5, 5]}, {"frames": 2}, {"screenshot": str(shots["filtered"])},
        {"box_select": [[0.0, 0.0], [1.0, 1.0]]}, {"save_state": str(tmp_path / "end.json")},
        {"ctl": "selection.set_filter", "kwargs": {"rng": [-1e9, -1e8]}}, {"frames": 2},
    ]
    _, rep = run_window(tiny_ckpt, tmp_path, xvfb_display, script, "1280x720", timeout=300)
    assert rep["errors"] == [], rep["errors"]
    steps = {json.dumps(s["step"]): s for s in rep["steps"]}
    hovers = [s for s in rep["steps"] if "hover_map_point" in s["step"]]
    assert all(h["drawn"] for h in hovers) and hovers[1]["was_cached"], hovers
    box = steps[json.dumps(script[8])]
    lasso = steps[json.dumps(script[10])]
    assert box["selected"] > 2 and lasso["selected"] > 2
    crowd = steps[json.dumps(script[14])]
    assert crowd["characters"] == lasso["selected"], (crowd, lasso)
    end = json.loads((tmp_path / "end.json").read_text())
    assert end["map"]["gallery"] is True
    assert end["crowd"]["members"] == lasso["selection"] and end["map"]["filter_attribute"] == "root_speed"
    lo, hi = end["map"]["filter_range"]
    assert lo < hi and 0 < len(end["map"]["selection"]) < 128, "select-all keeps only the points in range"
    assert rep["map_selection"]["selection"] is None, "with every point filtered out nothing is selected"
    print(f"\nwindow: hover->animation {hovers[0]['hover_to_animation_ms']:.0f} ms (again, cached: "
          f"{hovers[1]['hover_to_animation_ms']:.0f} ms); crowd of {crowd['characters']} on screen "
          f"{crowd['click_to_motion_ms']:.0f} ms after the click; previews {rep['map_selection']['preview_seconds']}")
    imgs = {k: np.asarray(Image.open(p).convert("RGB")).astype(int) for k, p in shots.items()}
    gx0, gy0, gx1, gy1 = (int(v) for v in next(s["rect"] for s in rep["steps"] if s["step"].get("wait") == "gallery"))
    gal = imgs["gallery"][gy0:gy1, gx0:gx1]
    r, b = gal[..., 0], gal[..., 2]
    assert ((r - b > 60) & (r > 150)).sum() > 30 * min(lasso["selected"], 36), "each gallery cell draws a figure"
    mx0, my0, mx1, my1 = (int(v) for v in rep["rects"]["map_image"])
    sel_map, filt_map = imgs["selected"][my0:my1, mx0:mx1], imgs["filtered"][my0:my1, mx0:mx1]
    assert filt_map.mean() < sel_map.mean() - 0.3, "filtered-out points are dimmed"
    hs = HeadlessSession(str(tiny_ckpt), load_state(tmp_path / "end.json"))
    try:
        assert hs.controller.motion.roles == ["main"] + ["agent"] * (len(lasso["selection"]) - 1)
    finally:
        hs.close()
