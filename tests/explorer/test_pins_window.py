"""Direct manipulation in a real window under Xvfb: hover Hand_R, drag it through imgui's input queue
(the camera must not orbit), release, the refit on screen meets the target; Ctrl+Z / Ctrl+Y; the
saved state reproduces the pinned joint headless."""
from __future__ import annotations

import json

import numpy as np
import pytest
from test_window import run_window

from explorer.state import ExplorerState, load_state, save_state

pytestmark = pytest.mark.gl


def test_drag_a_joint_pin_undo_redo(tiny_ckpt, tmp_path, xvfb_display):
    from explorer.headless import HeadlessSession

    st = ExplorerState()
    st.map.n, st.map.method, st.map.k = 128, "pca", 4
    st.playback.continuous, st.playback.frame, st.playback.playing = False, 20.0, False
    save_state(st, tmp_path / "start.json")
    script = [
        {"wait": "motion", "timeout": 60},
        {"wait": "idle", "timeout": 90},
        {"drag_joint": "Hand_R", "by_px": [40, -30], "moves": 10, "shot_before": str(tmp_path / "drag.png")},
        {"wait": "motion", "timeout": 30},
        {"save_state": str(tmp_path / "pinned.json")},
        {"key_ctrl": "z"},
        {"wait": "motion", "timeout": 30},
        {"key_ctrl": "y"},
        {"wait": "motion", "timeout": 30},
        {"save_state": str(tmp_path / "redone.json")},
    ]
    _, rep = run_window(tiny_ckpt, tmp_path, xvfb_display, script, "1024x640")
    assert rep["errors"] == [], rep["errors"]
    drag = next(s for s in rep["steps"] if "drag_joint" in s["step"])
    assert drag["hovered"] == "Hand_R" and drag["drag_started"] and drag["ghost_after_release"], drag
    assert drag["camera_unchanged"], "a drag on a joint must not orbit the camera"
    assert drag["pins"] == 1 and max(drag["errors_cm"]) < 3.0, drag
    undo, redo = (s for s in rep["steps"] if "key_ctrl" in s["step"])
    assert undo["pins"] == 0 and redo["pins"] == 1
    print(f"\npin: release -> result on screen {drag['release_to_result_ms']:.0f} ms ({drag['steps']} refit steps, "
          f"job {drag['job_s']:.2f} s), error {max(drag['errors_cm']):.2f} cm, generator alone "
          f"{drag['generator_errors_cm'][0]:.1f} cm, other joints {drag['other_change_cm']:.1f} cm")
    pinned = load_state(tmp_path / "pinned.json")
    assert json.loads((tmp_path / "redone.json").read_text())["latent"] == json.loads(
        (tmp_path / "pinned.json").read_text())["latent"]
    pin = pinned.latent.pins[0]
    hs = HeadlessSession(str(tiny_ckpt), pinned)
    try:
        names = list(hs.controller.skeleton.names)
        got = hs.controller.motion.joints[0, pin["frame"], names.index("Hand_R")]
        assert np.linalg.norm(got - np.asarray(pin["target"])) < 0.03
        assert np.linalg.norm(np.subtract(pin["target"], drag["target"])) < 1e-3  # world = motion here (1 character)
    finally:
        hs.close()
