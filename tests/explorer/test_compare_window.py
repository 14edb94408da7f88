"""The compare view and the plot over time in a real window under Xvfb (a child process, as in
test_window.py): pin two motions through the panel, show them beside the current one, open the plot,
click and drag on it to move the playhead; then the headless renderer draws the saved compare view."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from test_window import REPO, run_window

from explorer.state import ExplorerState, save_state

pytestmark = pytest.mark.gl
SHOTS = os.environ.get("MODI_COMPARE_SHOTS")  # a folder to keep the screenshots in (for a look at them)

# the three characters' palette colours (orange, blue, green), lit and shaded
COLOURS = {"orange": lambda r, g, b: (r - b > 60) & (r > 90) & (g < r - 30),
           "blue": lambda r, g, b: (b - r > 70) & (b > 130),
           "green": lambda r, g, b: (g - r > 35) & (g - b > 35)}


def colour_blobs(img: np.ndarray) -> dict:
    """Colour name -> (pixel count, centre (x, y)) of that character's colour in img (H, W, 3)."""
    r, g, b = (img[..., i].astype(int) for i in range(3))
    out = {}
    for name, test in COLOURS.items():
        ys, xs = np.nonzero(test(r, g, b))
        out[name] = (len(xs), np.array([xs.mean(), ys.mean()]) if len(xs) else np.full(2, -1e3))
    return out


def test_compare_view_and_plot_in_the_window(tiny_ckpt, tmp_path, xvfb_display):
    from PIL import Image

    st = ExplorerState()
    st.map.n, st.map.method, st.map.k = 128, "pca", 4
    st.playback.continuous = False  # the tiny checkpoint has no encoder: the 64-frame window loops
    save_state(st, tmp_path / "start.json")
    out = tmp_path if SHOTS is None else __import__("pathlib").Path(SHOTS)
    out.mkdir(parents=True, exist_ok=True)
    shots = {k: out / f"{k}.png" for k in ("compare3", "plot_clicked", "plot_dragged")}
    script = [
        {"wait": "motion", "timeout": 60}, {"wait": "map_final", "timeout": 60},
        {"open": ["Compare & plot"], "close": ["Truncation", "Interpolation & mixing"]}, {"frames": 2},
        {"click": "compare_pin"},
        {"click_map_point": "isolated"}, {"wait": "motion", "timeout": 60},
        {"click": "compare_pin"},
        {"click_map_point": 7}, {"wait": "motion", "timeout": 60},
        {"click": "compare_view"}, {"wait": "motion", "timeout": 60},
        {"click": "plot_open"},
        {"ctl": "compare.set_quantities", "args": [["joint_speed", "root_speed"]]},
        {"ctl": "scrub", "args": [5]}, {"frames": 3},
        {"screenshot": str(shots["compare3"])},
        {"click": "plot_0", "at": [0.75, 0.5]}, {"frames": 2},
        {"screenshot": str(shots["plot_clicked"])},
        {"drag": "plot_1", "from": 0.1, "to": 0.4, "frames": 12}, {"frames": 2},
        {"screenshot": str(shots["plot_dragged"])},
        {"save_state": str(tmp_path / "end.json")},
    ]
    res, rep = run_window(tiny_ckpt, tmp_path, xvfb_display, script, "1280x720", timeout=240)
    assert rep["errors"] == [], rep["errors"]
    assert rep["view"] == "compare" and rep["roles"] == ["main", "pin 1", "pin 2"], rep["roles"]
    clicked = next(s for s in rep["steps"] if s["step"].get("click") == "plot_0")
    dragged = next(s for s in rep["steps"] if s["step"].get("drag") == "plot_1")
    last = 63  # the plot spans frames 0..63 of the 64-frame window
    assert abs(clicked["frame"] - 0.75 * last) < 1.0, clicked["frame"]
    assert abs(dragged["frame"] - 0.4 * last) < 1.0, dragged["frame"]
    end = json.loads((tmp_path / "end.json").read_text())
    assert end["view"] == "compare" and len(end["compare"]["pinned"]) == 2
    assert end["plot"] == {"open": True, "quantities": ["joint_speed", "root_speed"], "joint": ""}
    assert end["playback"]["playing"] is False and abs(end["playback"]["frame"] - dragged["frame"]) < 1e-6

    # the playhead line is drawn where the click put it
    img = np.asarray(Image.open(shots["plot_clicked"]).convert("RGB")).astype(int)
    x0, y0, x1, y1 = (int(round(v)) for v in rep["rects"]["plot_0"])
    band = img[y0 + 4:y1 - 4, x0:x1]
    line = (band[..., 0] > 230) & (np.abs(band[..., 1] - 217) < 30) & (band[..., 2] < 130)
    cols = np.nonzero(line.sum(0) > 0.5 * line.shape[0])[0]
    want = 0.75 * (x1 - x0)
    assert len(cols) and abs(cols.mean() - want) < 4, (cols, want)
    before = np.asarray(Image.open(shots["compare3"]).convert("RGB")).astype(int)
    vx0, vy0, vx1, vy1 = (int(v) for v in rep["rects"]["view"])
    assert vy0 >= y1, "the plot is above the 3D view, not over it"
    bottom = int(rep["rects"]["timeline_window"][1])  # the timeline floats over the view's bottom
    view, view_before = img[vy0 + 40:bottom, vx0:vx1], before[vy0 + 40:bottom, vx0:vx1]
    assert np.abs(view - view_before).max(-1).mean() > 0.5, "frame 5 -> frame 47: the poses moved"
    seen = colour_blobs(view)
    assert all(n > 60 for n, _ in seen.values()), f"three characters in their colours: {seen}"

    # headless draws the 3D view of the saved state: the same three characters (no labels, no plot)
    hl_path = out / "headless_compare.png"
    res = subprocess.run([sys.executable, "-m", "explorer.app", "--headless", "--ckpt", str(tiny_ckpt), "--state",
                          str(tmp_path / "end.json"), "--screenshot", str(hl_path), "--size", "800x450"],
                         capture_output=True, text=True, cwd=REPO, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    hl = colour_blobs(np.asarray(Image.open(hl_path).convert("RGB")))
    assert all(n > 60 for n, _ in hl.values()), hl
    centres = [c for _, c in hl.values()]
    gaps = [np.linalg.norm(a - b) for i, a in enumerate(centres) for b in centres[i + 1:]]
    assert min(gaps) > 40, f"three characters apart: {hl}"
