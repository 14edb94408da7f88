"""A real window under Xvfb (in a child process: EGL and GLX must not share one): click a map
point through imgui's input queue, drag the ψ slider, screenshot, close."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from explorer.state import ExplorerState, save_state

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.gl


def run_window(ckpt, tmp_path, display, script, size, timeout=180, **env):
    """Run ``script`` in a real window under Xvfb, in a child process, from the state in
    tmp_path/start.json; (the finished process, its test report)."""
    (tmp_path / "script.json").write_text(json.dumps(script))
    env = dict(os.environ, DISPLAY=display, MODI_EXPLORER_CACHE=str(tmp_path / "cache"), **env)
    res = subprocess.run([sys.executable, "-m", "explorer.app", "--ckpt", str(ckpt), "--state",
                          str(tmp_path / "start.json"), "--size", size, "--test-script", str(tmp_path / "script.json"),
                          "--test-report", str(tmp_path / "report.json")],
                         capture_output=True, text=True, cwd=REPO, timeout=timeout, env=env)
    assert res.returncode == 0, res.stderr[-3000:]
    return res, json.loads((tmp_path / "report.json").read_text())


def test_window_click_drag_screenshot(tiny_ckpt, tmp_path, xvfb_display):
    from PIL import Image

    st = ExplorerState()
    st.map.n, st.map.method, st.map.k = 256, "pca", 6
    save_state(st, tmp_path / "start.json")
    shot = tmp_path / "window.png"
    script = [
        {"wait": "motion", "timeout": 60},
        {"wait": "map_final", "timeout": 60},
        {"click_map_point": "isolated"},
        {"frames": 3},
        {"drag": "psi_slider", "from": 0.05, "to": 0.6, "frames": 30},
        {"key": "space"},
        {"key": "h"},
        {"frames": 2},
        {"screenshot": str(tmp_path / "help.png")},
        {"key": "h"},
        {"frames": 2},
        {"save_state": str(tmp_path / "end.json")},
        {"screenshot": str(shot)},
    ]
    res, rep = run_window(tiny_ckpt, tmp_path, xvfb_display, script, "1024x640")
    assert rep["errors"] == [], rep["errors"]
    clicked = next(s for s in rep["steps"] if "click_map_point" in s["step"])
    assert rep["selected"] == clicked["index"] and rep["latent_label"].startswith(f"map #{clicked['index']}")
    drag = next(s for s in rep["steps"] if "drag" in s["step"])
    assert abs(rep["psi"] - 0.7) > 0.05 and drag["motions_shown_during_drag"] >= 1
    print(f"\nwindow: click->motion {clicked['click_to_motion_ms']:.0f} ms, drag {drag['fps_mean']:.1f} fps "
          f"(p95 {drag['p95_ms']:.0f} ms)")
    end = json.loads((tmp_path / "end.json").read_text())
    assert end["playback"]["playing"] is False and end["map"]["selected"] == clicked["index"]
    img = np.asarray(Image.open(shot).convert("RGB"))
    assert img.shape == (640, 1024, 3)
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 200, "panels, text and the 3D view are drawn"
    x0, y0, x1, y1 = (int(v) for v in rep["rects"]["view"])
    view = img[y0:y1, x0:x1]
    r, b = view[..., 0].astype(int), view[..., 2].astype(int)
    assert ((r - b > 60) & (r > 90)).sum() > 100, "the character is in the 3D view"
    help_img = np.asarray(Image.open(tmp_path / "help.png").convert("RGB"))
    assert np.abs(help_img.astype(int) - img.astype(int)).max(-1).mean() > 2, "the help overlay shows"

    # the headless renderer draws the same 3D view from the saved state
    res = subprocess.run([sys.executable, "-m", "explorer.app", "--headless", "--ckpt", str(tiny_ckpt), "--state",
                          str(tmp_path / "end.json"), "--screenshot", str(tmp_path / "headless.png"),
                          "--size", f"{x1 - x0}x{y1 - y0}"], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    hl = np.asarray(Image.open(tmp_path / "headless.png").convert("RGB")).astype(int)
    top = int(rep["rects"]["timeline_window"][1]) - y0  # below: the timeline floats over the view
    diff = np.abs(hl - view.astype(int)).max(-1)[40:top]  # above 40 px: the view's caption
    frac = (diff > 2).mean()  # (a lone edge pixel may round differently between GLX and EGL)
    assert frac < 1e-3, f"window and headless differ by up to {diff.max()} in {frac:.2%} of pixels"


def test_window_run_leaves_no_gl_error(tiny_ckpt, tmp_path, xvfb_display):
    """Every start used to print 'the scene pass left GL_INVALID_VALUE': the depth pass's vertex
    arrays asked for attributes its program does not have. A run through stick and skinned figures,
    one character and a crowd, prints no such note."""
    st = ExplorerState()
    st.map.n, st.map.method, st.map.k = 64, "pca", 4
    save_state(st, tmp_path / "start.json")
    script = [{"wait": "motion", "timeout": 60}, {"frames": 3},
              {"ctl": "set_style", "kwargs": {"shape": "skinned"}}, {"frames": 3},
              {"ctl": "set_crowd", "kwargs": {"n": 9}}, {"wait": "motion", "timeout": 60}, {"frames": 3},
              {"ctl": "set_style", "kwargs": {"shape": "stick"}}, {"frames": 3}]
    res, rep = run_window(tiny_ckpt, tmp_path, xvfb_display, script, "800x480")
    assert rep["errors"] == [] and len(rep["roles"]) == 9, rep
    assert "GL_" not in res.stderr, res.stderr[-2000:]


def test_window_drop_a_bvh_and_edit(tiny_ckpt, tiny_encoder, tmp_path, xvfb_display):
    """Drop a BVH onto the window (the glfw drop callback), see it beside its reconstruction, drop
    a foreign one (error popup naming the joints), compute directions and edit in the Edit panel."""
    import shutil

    from PIL import Image

    from modi.data.synthetic import walk_text

    ckpt = shutil.copy(tiny_ckpt, tmp_path / "tiny.safetensors")  # its directions are written beside it
    walk, foreign, walk2 = tmp_path / "walk.bvh", tmp_path / "foreign.bvh", tmp_path / "walk2.bvh"
    walk.write_text(walk_text(n_frames=90, seed=2))
    walk2.write_text(walk_text(n_frames=80, seed=4))
    foreign.write_text(walk_text(n_frames=70).replace("LowerArm_L", "ForeArm_L"))
    st = ExplorerState()
    st.map.n, st.map.method, st.map.k = 128, "pca", 4
    save_state(st, tmp_path / "start.json")
    shots = {k: tmp_path / f"{k}.png" for k in ("side", "edit")}
    script = [
        {"wait": "motion", "timeout": 60}, {"wait": "map_final", "timeout": 60},
        {"ctl": "imports.set_options", "kwargs": {"encoder": str(tiny_encoder)}},
        {"drop": [str(walk)]}, {"wait": "import", "timeout": 60}, {"frames": 3},
        {"screenshot": str(shots["side"])},
        {"drop": [str(foreign)]}, {"wait": "idle", "timeout": 60}, {"frames": 2},
        {"drop": [str(tmp_path / "start.json")]}, {"frames": 2},
        {"open": ["Edit (directions)"], "close": ["Truncation", "Interpolation & mixing", "Imported BVH"]},
        {"ctl": "edits.compute_directions", "args": [160]}, {"wait": "idle", "timeout": 120},
        {"ctl": "edits.set_step", "args": ["root_speed", 0.5]}, {"ctl": "edits.select_direction", "args": ["root_speed"]},
        {"wait": "idle", "timeout": 60}, {"frames": 3},
        {"screenshot": str(shots["edit"])}, {"save_state": str(tmp_path / "end.json")},
        # the "..." file dialog: the built-in browser opens in the dropped file's folder (no native
        # backend under Xvfb here); choose walk2.bvh and Open imports it
        {"click": "error_ok"}, {"open": ["Files & export"], "close": ["Edit (directions)"]}, {"frames": 2},
        {"click": "browse_import"}, {"frames": 3}, {"screenshot": str(tmp_path / "browser.png")},
        {"click": "browser_entry_walk2.bvh"}, {"click": "browser_ok"}, {"wait": "import", "timeout": 60},
        {"save_state": str(tmp_path / "end2.json")},
    ]
    res, rep = run_window(ckpt, tmp_path, xvfb_display, script, "1024x640", timeout=240, MODI_NO_NATIVE_DIALOG="1")
    assert len(rep["errors"]) == 2 and "LowerArm_L" in rep["errors"][0] and "foreign.bvh" in rep["errors"][0], rep
    assert "drop a .bvh" in rep["errors"][1]
    end = json.loads((tmp_path / "end.json").read_text())
    assert end["imported"]["path"] == str(walk.resolve()) and end["imported"]["method"] == "encoder"
    assert end["edit"]["steps"] == {"root_speed": 0.5} and "edit_curve" in rep["rects"]
    assert "browser_entry_foreign.bvh" in rep["rects"] and "browser_entry_start.json" not in rep["rects"]
    end2 = json.loads((tmp_path / "end2.json").read_text())
    assert end2["imported"]["path"] == str(walk2.resolve()), "choosing a file in the browser imports it"
    img = np.asarray(Image.open(shots["side"]).convert("RGB")).astype(int)
    x0, y0, x1, y1 = (int(v) for v in rep["rects"]["view"])
    view = img[y0:y1, x0:x1]
    r, b = view[..., 0], view[..., 2]
    assert ((r - b > 60) & (r > 90)).sum() > 100, "the reconstruction (orange) is drawn"
    assert rep["roles"] == ["main", "original"], "the original is drawn beside it"
    edit = np.asarray(Image.open(shots["edit"]).convert("RGB")).astype(int)
    assert np.abs(edit[:, x1:] - img[:, x1:]).max(-1).mean() > 2, "the Edit panel shows"
