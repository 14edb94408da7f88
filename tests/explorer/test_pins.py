"""Direct manipulation (explorer.manipulation, explorer.pin_jobs): the picking geometry, a pin through
the controller and the worker, undo / redo, the state file and the headless CLI reproducing it."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from ctl_helpers import settle

from explorer.controller import Controller
from explorer.jobs import Session, make_worker
from explorer.manipulation import drag_target, mouse_ray, near_weight, pick, pin_label, project, ray_plane
from explorer.render.camera import OrbitCamera
from explorer.state import ExplorerState, StateError, load_state, save_state
from modi import ModiError

REPO = Path(__file__).resolve().parents[2]
RECT = (0.0, 40.0, 800.0, 520.0)


# ------------------------------------------------------------------------------------ geometry
def test_a_projected_point_is_picked_and_its_ray_comes_back_to_it():
    cam = OrbitCamera(target=np.array([0.2, 1.0, -0.3]), yaw_deg=40.0, pitch_deg=20.0, distance=3.0)
    aspect = (RECT[2] - RECT[0]) / (RECT[3] - RECT[1])
    pts = np.array([[0.0, 1.0, 0.0], [0.3, 1.4, -0.2], [-0.4, 0.2, 0.1]])
    scr = project(pts, cam.view_projection(aspect), RECT)
    assert pick(scr, scr[1, :2] + [3.0, -4.0]) == 1  # 5 px away
    assert pick(scr, scr[1, :2] + [30.0, 0.0]) is None
    assert pick(scr, scr[1, :2], skip=[1]) is None or pick(scr, scr[1, :2], skip=[1]) != 1
    o, d = mouse_ray(cam.inverse_view_projection(aspect), RECT, scr[2, :2])
    hit = ray_plane(o, d, pts[2], cam.forward())
    np.testing.assert_allclose(hit, pts[2], atol=1e-4)
    # dragging: the target stays on the plane through the joint that faces the camera
    t = drag_target(cam, RECT, scr[0, :2] + [40.0, -30.0], pts[0])
    assert abs(float((t - pts[0]) @ cam.forward())) < 1e-5 and np.linalg.norm(t - pts[0]) > 0.05
    back = project(t[None], cam.view_projection(aspect), RECT)[0]
    np.testing.assert_allclose(back[:2], scr[0, :2] + [40.0, -30.0], atol=1e-2)


def test_behind_the_camera_and_parallel_rays_give_nothing():
    assert ray_plane([0, 0, 0], [1, 0, 0], [0, 0, 5], [0, 0, 1]) is None  # parallel
    assert ray_plane([0, 0, 0], [0, 0, -1], [0, 0, 5], [0, 0, 1]) is None  # behind
    assert pick(np.array([[10.0, 10.0, -1.0]]), (10.0, 10.0)) is None


def test_marker_weight_and_labels():
    assert near_weight(30, 30, 64) == 1.0 and near_weight(34, 30, 64) == 0.5 and near_weight(50, 30, 64) == 0.0
    assert near_weight(63, 1, 64) > 0.7  # the distance wraps around the loop
    assert pin_label("seed 5 · 1 pin", 2) == "seed 5 · 2 pins" and pin_label("seed 5 · 2 pins", 0) == "seed 5"


# ------------------------------------------------------------------------------------ controller
@pytest.fixture()
def ctl(tiny_ckpt, cache_dir):
    state = ExplorerState()
    state.playback.continuous, state.playback.frame = False, 20.0
    c = Controller(state, make_worker(Session(embed_server=False)), want_map=False)
    c.load_checkpoint(tiny_ckpt)
    settle(c)
    assert c.motion is not None, c.messages
    yield c
    c.worker.close()


def _pin(ctl, offset=(0.12, 0.08, -0.05), joint=None):
    """Pin ``joint`` (default the last pinnable one) at the current frame, offset from where it is."""
    j = _leaves(ctl)[-1] if joint is None else joint
    f = ctl.pins.frame()
    target = ctl.pins.pose()[j] + np.asarray(offset)
    assert ctl.pins.pin(j, target) > 0, ctl.messages
    assert ctl.pins.rough_pose() is not None  # the IK-only ghost shows at once
    np.testing.assert_allclose(ctl.pins.rough_pose()[j], target, atol=0.03)
    settle(ctl)
    assert not ctl.errors, ctl.errors
    return j, f, target


def _leaves(ctl) -> list:
    """Joints no other joint hangs from (hands, feet, head), that IK can move."""
    par = list(ctl.skeleton.parents)
    return [j for j in ctl.pins.pinnable() if j not in par]


def _world(ctl, f, j):
    return ctl.motion.joints[0, f, j] + ctl.pins.shift()


def test_a_pin_through_the_controller_meets_its_target(ctl):
    before = np.array(ctl.motion.joints[0])
    j, f, target = _pin(ctl)
    res = ctl.pins.last
    assert max(res.errors_cm) < 3.0, res.errors_cm
    assert np.linalg.norm(_world(ctl, f, j) - target) < 0.03  # the motion job's motion, after settling
    assert ctl.state.latent.pins[0]["joint"] == ctl.skeleton.names[j] and ctl.state.latent.pins[0]["frame"] == f
    assert ctl.pins.rough_pose() is None and ctl.pins.latency_s is not None
    assert "constraint error" in ctl.status or any("constraint error" in m for m in ctl.messages)
    moved = np.linalg.norm(ctl.motion.joints[0] - before, axis=-1)
    assert moved[f, j] > 0.05  # it did move there


def test_pins_stack_and_undo_redo_restore_exactly(ctl):
    start_latent, start = ctl.state.latent, np.array(ctl.motion.joints)
    j1, f1, t1 = _pin(ctl)
    one_latent, one = ctl.state.latent, np.array(ctl.motion.joints)
    ctl.scrub(40)
    settle(ctl)
    j2, f2, t2 = _pin(ctl, (0.0, 0.1, 0.1), joint=_leaves(ctl)[-2])  # another limb's end
    assert len(ctl.state.latent.pins) == 2
    assert np.linalg.norm(_world(ctl, f1, j1) - t1) < 0.03 and np.linalg.norm(_world(ctl, f2, j2) - t2) < 0.03
    two = np.array(ctl.motion.joints)
    assert ctl.pins.undo()
    settle(ctl)
    assert ctl.state.latent == one_latent
    np.testing.assert_array_equal(ctl.motion.joints, one)
    assert ctl.pins.undo()
    settle(ctl)
    assert ctl.state.latent == start_latent and not ctl.state.latent.pins
    np.testing.assert_array_equal(ctl.motion.joints, start)
    assert not ctl.pins.undo()  # nothing left
    assert ctl.pins.redo() and ctl.pins.redo()
    settle(ctl)
    np.testing.assert_array_equal(ctl.motion.joints, two)
    ctl.pins.clear()
    settle(ctl)
    assert ctl.state.latent == start_latent
    np.testing.assert_array_equal(ctl.motion.joints, start)
    assert ctl.pins.undo()  # a clear is undone too
    settle(ctl)
    np.testing.assert_array_equal(ctl.motion.joints, two)


def test_a_new_latent_drops_the_pins_and_the_history(ctl):
    _pin(ctl)
    ctl.set_seed(7)
    settle(ctl)
    assert ctl.state.latent.pins is None and not ctl.pins.undo()


def test_pins_are_refused_where_they_cannot_apply(ctl):
    ctl.set_view("psi_strip")
    settle(ctl)
    assert ctl.pins.pin(ctl.pins.pinnable()[-1], np.zeros(3)) == 0
    assert "single view" in ctl.errors[-1]
    ctl.errors.clear()
    ctl.set_view("single")
    settle(ctl)
    assert not ctl.pins.begin(0)  # the root
    assert "too close to the root" in ctl.errors[-1]


# ------------------------------------------------------------------------------------ state and headless
def test_state_with_pins_round_trips_and_bad_pins_are_named(ctl, tmp_path):
    _pin(ctl)
    path = save_state(ctl.state, tmp_path / "pinned.json")
    assert load_state(path) == ctl.state
    good = json.loads(path.read_text())
    for bad, msg in (({"frame": -1}, r"latent.pins\[0\].frame"), ({"joint": ""}, r"latent.pins\[0\].joint"),
                     ({"target": [0, 1]}, r"latent.pins\[0\].target"),
                     ({"target": [0, float("nan"), 0]}, r"latent.pins\[0\].target\[1\]")):
        d = json.loads(json.dumps(good))
        d["latent"]["pins"][0].update(bad)
        (tmp_path / "bad.json").write_text(json.dumps(d))
        with pytest.raises(StateError, match=msg):
            load_state(tmp_path / "bad.json")
    old = json.loads(json.dumps(good))
    del old["latent"]["pins"]  # a file from before pins existed
    (tmp_path / "old.json").write_text(json.dumps(old))
    assert load_state(tmp_path / "old.json").latent.pins is None


def test_headless_reproduces_the_pinned_motion(ctl, tiny_ckpt, tmp_path):
    from explorer.headless import HeadlessSession

    j, f, target = _pin(ctl)
    path = save_state(ctl.state, tmp_path / "pinned.json")
    hs = HeadlessSession(str(tiny_ckpt), load_state(path))
    try:
        np.testing.assert_allclose(hs.controller.motion.joints[0], ctl.motion.joints[0], atol=1e-5)
        assert np.linalg.norm(hs.controller.motion.joints[0, f, j] + ctl.pins.shift() - target) < 0.03
    finally:
        hs.close()


def test_a_state_whose_pins_do_not_exist_fails_clearly(tiny_ckpt, tmp_path):
    from explorer.headless import HeadlessSession

    st = ExplorerState()
    st.latent.pins = [{"frame": 3, "joint": "NoSuchJoint", "target": [0.0, 1.0, 0.0]}]
    with pytest.raises(ModiError, match=r"latent.pins\[0\].joint: no joint 'NoSuchJoint'"):
        HeadlessSession(str(tiny_ckpt), st).close()
    from modi import load_model

    last = load_model(tiny_ckpt).skeleton.names[-1]
    st.latent.pins = [{"frame": 500, "joint": last, "target": [0.0, 1.0, 0.0]}]
    save_state(st, tmp_path / "s.json")
    res = subprocess.run([sys.executable, "-m", "explorer.app", "--headless", "--ckpt", str(tiny_ckpt), "--state",
                          str(tmp_path / "s.json"), "--screenshot", str(tmp_path / "x.png")],
                         check=False, capture_output=True, text=True, cwd=REPO, timeout=180)
    assert res.returncode == 2 and "latent.pins[0].frame: 500 is outside the motion" in res.stderr, res.stderr
    assert "Traceback" not in res.stderr
