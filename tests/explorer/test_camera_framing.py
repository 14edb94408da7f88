"""The automatic camera and camera follow on synthetic walks (pure numpy: no model, no GL):
a walker stays framed while it walks, a crowd fills the view, old state files keep their follow."""
from __future__ import annotations

import json

import numpy as np
import pytest

from explorer.controller import Controller
from explorer.latents import MotionResult, crowd_layout, frame_offsets
from explorer.render import synthetic as S
from explorer.render.camera import OrbitCamera
from explorer.scene_build import camera_for, frame_indices, placed_joints
from explorer.state import ExplorerState, load_state, save_state

W, H = 960, 540
WALK = S.synthetic_walk(64)  # 1.9 m forward in 64 frames


def walk_motion(n: int = 1, layout: str = "grid", offsets: bool = True) -> MotionResult:
    """n synthetic walkers placed like a crowd of the explorer (agent 0 in the middle)."""
    joints = np.repeat(WALK[None], n, 0).astype(np.float32)
    return MotionResult(spec={}, joints=joints, contacts=np.zeros((n, 64, 2), np.float32),
                        positions=crowd_layout(n, layout, 1.5, 0), offsets=frame_offsets(n, 0, offsets),
                        roles=["main"] + ["agent"] * (n - 1), w_plus=np.zeros((n, 1, 1), np.float32),
                        main_w=np.zeros((1, 1), np.float32))


def screen_boxes(state, motion, cam=None) -> np.ndarray:
    """(B, 4) x0, y0, x1, y1 in pixels of every character at the state's frame."""
    cam = cam or camera_for(state, motion, W / H)
    fi = frame_indices(state, motion)
    pose = placed_joints(motion)[np.arange(len(fi)), fi]
    p = np.c_[pose.reshape(-1, 3), np.ones(pose.shape[0] * pose.shape[1])] @ cam.view_projection(W / H).T
    ndc = (p[:, :2] / p[:, 3:]).reshape(len(pose), -1, 2)
    x, y = (ndc[..., 0] + 1) / 2 * W, (1 - ndc[..., 1]) / 2 * H
    return np.stack([x.min(1), y.min(1), x.max(1), y.max(1)], 1)


def inside(box) -> bool:
    return bool(box[0] >= 0 and box[1] >= 0 and box[2] <= W and box[3] <= H)


def test_follow_is_on_by_default_and_old_files_keep_their_setting(tmp_path):
    assert ExplorerState().style.follow is True
    old = ExplorerState().to_dict()
    old["style"]["follow"] = False
    for version in (1, 2):
        d = dict(old, version=version)
        if version == 1:
            d.pop("imported"), d.pop("edit")
        (tmp_path / "old.json").write_text(json.dumps(d))
        assert load_state(tmp_path / "old.json").style.follow is False
    d = dict(old)
    del d["style"]["follow"]  # a hand-written file without the key: today's default
    (tmp_path / "bare.json").write_text(json.dumps(d))
    assert load_state(tmp_path / "bare.json").style.follow is True
    st = ExplorerState()
    save_state(st, tmp_path / "new.json")
    assert load_state(tmp_path / "new.json").style.follow is True


def test_the_default_view_follows_a_walker_and_keeps_it_framed():
    """Follow on (the default): at every frame the walker is inside the view and fills much of its
    height, at one distance; with follow off the automatic camera frames the whole path."""
    mo, st = walk_motion(), ExplorerState()
    heights, dists = [], set()
    for f in range(0, 64, 3):
        st.playback.frame = float(f)
        box = screen_boxes(st, mo)[0]
        assert inside(box), (f, box)
        heights.append(box[3] - box[1])
        dists.add(round(camera_for(st, mo, W / H).distance, 6))
    assert len(dists) == 1, "the distance stays put while following (no zoom pumping)"
    assert min(heights) > 0.5 * H
    st.style.follow = False
    for f in (0, 63):
        st.playback.frame = float(f)
        assert inside(screen_boxes(st, mo)[0])


def test_a_zoomed_in_camera_keeps_the_walker_with_follow_and_loses_it_without():
    """The report: a close camera and a walker that walks out of it. Following, the hips stay where
    they were on screen; orbit and zoom still act on the followed view."""
    mo = walk_motion()
    st = ExplorerState()
    st.camera = OrbitCamera(target=WALK[0, 0] * [1, 0, 1] + [0, 0.9, 0], yaw_deg=90.0, pitch_deg=10.0, distance=3.0).to_dict()
    st.playback.frame = 63.0
    assert inside(screen_boxes(st, mo)[0])
    st.style.follow = False
    assert not inside(screen_boxes(st, mo)[0]), "without follow the walker leaves a close view"
    ctl = Controller(ExplorerState(), worker=None)
    ctl.motion, ctl.aspect = mo, W / H
    ctl.state.camera, ctl.state.playback.frame = dict(st.camera), 40.0
    before = ctl.camera.current().target.copy()
    ctl.camera.zoom(2)
    assert np.allclose(ctl.camera.current().target, before, atol=1e-5) and ctl.camera.current().distance < 3.0
    ctl.camera.set_follow(False)  # turning follow off (or on) keeps what is on screen right now
    assert np.allclose(ctl.camera.current().target, before, atol=1e-5)
    ctl.set_style(follow=True)
    assert np.allclose(ctl.camera.current().target, before, atol=1e-5) and ctl.state.style.follow


@pytest.mark.parametrize("n, min_height", [(16, 0.19), (64, 0.10)])
def test_the_default_view_of_a_crowd_makes_each_agent_readable(n, min_height):
    """Every agent stays inside the view over the whole clip and the median agent is at least
    min_height of the view tall (the old bounding-sphere framing: 16 agents at 0.14-0.16, 64 at ~0.07)."""
    mo = walk_motion(n)
    for follow in (True, False):
        st = ExplorerState()
        st.crowd.n, st.style.follow = n, follow
        for f in (0, 20, 40, 63):
            st.playback.frame = float(f)
            boxes = screen_boxes(st, mo)
            assert all(inside(b) for b in boxes), (follow, f)
            assert np.median(boxes[:, 3] - boxes[:, 1]) > min_height * H, (follow, f)
