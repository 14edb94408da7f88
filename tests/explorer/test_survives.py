"""The explorer survives bad input (#23): in one real window under Xvfb, bad files dropped on it, damaged
and foreign checkpoints, missing, vanished and unwritable paths each show a one-line error naming the
file, later steps still work (a motion is shown, a screenshot and a state save), the process exits 0,
and files that a failed save targeted keep their bytes."""
from __future__ import annotations

import json
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from synth import NAMES, OFFSETS, PARENTS, small_trainer, walk_arrays, walk_text
from test_window import run_window

from explorer.state import ExplorerState, save_state

pytestmark = pytest.mark.gl


def _no_arms_bvh() -> str:
    """A walk whose hierarchy has no arms (no shoulder, arm or hand joints): no limb to map them from."""
    from modi.io.bvh import BVHData, format_bvh

    keep = [i for i, n in enumerate(NAMES) if not n.startswith(("Shoulder", "UpperArm", "LowerArm", "Hand"))]
    new = {old: k for k, old in enumerate(keep)}
    ang, root = walk_arrays(90)
    parents = np.array([new.get(PARENTS[i], -1) for i in keep])
    data = BVHData.from_arrays(names=[NAMES[i] for i in keep], parents=parents, offsets=OFFSETS[keep],
                               rotations_deg=ang[:, keep], rotation_orders="ZXY", root_positions=root,
                               frame_time=1 / 30, end_sites={new[5]: np.array([0, 8.0, 0]),
                                                             new[17]: np.array([0, 0, 4.0]),
                                                             new[21]: np.array([0, 0, 4.0])})
    return format_bvh(data)


def _garbage_numbers(text: str) -> str:
    """The motion section with a word and an out-of-range number among its values."""
    head, motion = text.split("MOTION", 1)
    lines = motion.splitlines()
    vals = lines[4].split()
    vals[3], vals[7] = "banana", "1e999"
    lines[4] = " ".join(vals)
    return head + "MOTION" + "\n".join(lines) + "\n"


def _damaged_ckpts(src: Path, root: Path) -> dict[str, Path]:
    """Copies of a safetensors checkpoint: cut in half, a bit flipped in its JSON header, NaN weights."""
    raw = src.read_bytes()
    n = int.from_bytes(raw[:8], "little")
    header = json.loads(raw[8:8 + n])
    out = {"truncated": root / "truncated.safetensors", "flipped": root / "flipped.safetensors",
           "nan": root / "nan.safetensors"}
    out["truncated"].write_bytes(raw[:len(raw) // 2])
    flipped = bytearray(raw)
    flipped[8 + n // 2] ^= 0x80  # a bit flip in the header: not UTF-8 / JSON any more
    out["flipped"].write_bytes(bytes(flipped))
    # the data section: every byte of the first generator weight 0xff, a NaN in float16 and float32
    name = next(k for k, v in header.items() if k.startswith("g_ema.") and v["dtype"] in ("F16", "F32"))
    a, b = header[name]["data_offsets"]
    nan = bytearray(raw)
    nan[8 + n + a:8 + n + b] = b"\xff" * (b - a)
    out["nan"].write_bytes(bytes(nan))
    return out


def _other_skeleton_ckpt(root: Path) -> Path:
    """A checkpoint of another skeleton: walks whose hands are called Paw_L / Paw_R, 1 training step."""
    from modi.data.dataset import prepare_dataset

    clips = root / "clips"
    clips.mkdir(parents=True)
    for i in range(4):
        (clips / f"paw_{i}.bvh").write_text(walk_text(n_frames=100, seed=i, turn=0.3 * i).replace("Hand_", "Paw_"))
    prepare_dataset([str(clips)], str(root / "paw.npz"), workers=1, progress=False)
    tr = small_trainer(root / "paw.npz", root / "run", iters=1)
    tr.step()
    return Path(tr.save())


def _writable(d: Path) -> bool:
    try:
        (d / ".probe").write_text("x")
    except OSError:
        return False
    (d / ".probe").unlink()
    return True


def _block_writes(d: Path) -> str:
    """Make folder d refuse new files: chmod 0o500; root (these tests run as root in the sandbox)
    writes through that, so then `chattr +i` (ext4, xfs, btrfs; needs CAP_LINUX_IMMUTABLE). Returns
    how, or '' when neither blocks writes (then the read-only cases rely on the parent-is-a-file and
    target-is-a-folder paths, which fail for root too)."""
    d.chmod(0o500)
    if not _writable(d):
        return "chmod"
    chattr = shutil.which("chattr")
    if chattr and subprocess.run([chattr, "+i", str(d)], capture_output=True, check=False).returncode == 0:
        if not _writable(d):
            return "chattr"
        subprocess.run(["chattr", "-i", str(d)], capture_output=True, check=False)
    return ""


def _unblock(d: Path, how: str) -> None:
    if how == "chattr":
        subprocess.run(["chattr", "-i", str(d)], capture_output=True, check=False)
    d.chmod(0o700)


def test_window_survives_bad_input(tiny_ckpt, tmp_path, xvfb_display):
    from PIL import Image

    t0 = time.perf_counter()
    ckpt = Path(shutil.copy(tiny_ckpt, tmp_path / "tiny.safetensors"))
    other = _other_skeleton_ckpt(tmp_path / "other")
    bad = tmp_path / "bad"
    bad.mkdir()
    walk = walk_text(n_frames=90, seed=2)
    files = {
        "truncated.bvh": walk[:len(walk) // 2],
        "garbage.bvh": _garbage_numbers(walk),
        "notbvh.bvh": "name,frame,x\nwalk,0,1.5\n",
        "binary.bvh": bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8)),
        "empty.bvh": "",
        "noarms.bvh": _no_arms_bvh(),
        "badstate.json": '{"psi": 0.7, "map": {"n": ',
        "wrongstate.json": json.dumps(dict(ExplorerState().to_dict(), psi="high")),
    }
    for name, body in files.items():
        (bad / name).write_bytes(body if isinstance(body, bytes) else body.encode())
    (bad / "folder.bvh").mkdir()
    (bad / "folder").mkdir()
    dmg = _damaged_ckpts(ckpt, bad)
    good = tmp_path / "walk.bvh"
    good.write_text(walk)
    missing = tmp_path / "nowhere" / "missing.bvh"

    # unwritable targets: a folder that refuses writes (with files in it that must keep their bytes),
    # paths whose parent is a regular file and targets that are folders (both fail for root too)
    ro = tmp_path / "ro"
    ro.mkdir()
    (ro / "keep.json").write_text('{"old": "state"}\n')
    (ro / "keep.bvh").write_text(walk)
    (ro / "keep.png").write_bytes(b"old png")
    old = {p.name: p.read_bytes() for p in ro.iterdir()}
    blocker = tmp_path / "blocker.txt"
    blocker.write_text("a regular file")
    for name in ("isdir.json", "isdir.bvh", "isdir.png"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "inside.txt").write_text("kept")

    st = ExplorerState()
    st.map.n, st.map.method, st.map.k = 64, "pca", 4
    save_state(st, tmp_path / "start.json")
    wait_import, wait_idle = {"wait": "import", "timeout": 60}, {"wait": "idle", "timeout": 90}
    script = [{"wait": "motion", "timeout": 60}, {"wait": "map_final", "timeout": 60},
              {"ctl": "imports.set_options", "kwargs": {"method": "optimisation", "steps": 10}}]
    for name in ("truncated.bvh", "garbage.bvh", "notbvh.bvh", "binary.bvh", "empty.bvh", "noarms.bvh",
                 "folder.bvh", "folder", "badstate.json", "truncated.safetensors"):
        script += [{"drop": [str(bad / name)]}, wait_import]
    script += [{"drop": [str(missing)]}, {"ctl": "imports.import_bvh", "args": [str(missing)]},
               {"ctl": "files.load_state", "args": [str(bad / "badstate.json")]},
               {"ctl": "files.load_state", "args": [str(bad / "wrongstate.json")]},
               {"ctl": "files.load_state", "args": [str(bad / "folder")]},
               {"ctl": "files.load_state", "args": [str(tmp_path / "nowhere.json")]}]
    for p in dmg.values():
        script += [{"ctl": "load_checkpoint", "args": [str(p)]}, wait_idle]
    script += [{"ctl": "load_checkpoint", "args": [str(ckpt)]}, wait_idle,  # back from the NaN one
               {"drop": [str(good)]}, wait_import, {"frames": 3}, {"screenshot": str(tmp_path / "imported.png")},
               # another skeleton (hands named Paw_*): the imported walk is retargeted and encoded again
               {"ctl": "load_checkpoint", "args": [str(other)]}, wait_idle, {"frames": 3},
               {"screenshot": str(tmp_path / "other.png")}, {"save_state": str(tmp_path / "other.json")},
               {"ctl": "load_checkpoint", "args": [str(ckpt)]}, wait_idle,
               # the imported file disappears: another window of it, the original re-read for a new motion
               {"delete": str(good)}, {"ctl": "imports.set_window", "args": [8]}, wait_import,
               {"ctl": "set_psi", "args": [0.8]}, {"wait": "motion", "timeout": 60},
               {"drop": [str(good)]}, wait_import]
    how = _block_writes(ro)
    targets = [(blocker / "state.json", blocker / "out.bvh", blocker / "shot.png"),
               (tmp_path / "isdir.json", tmp_path / "isdir.bvh", tmp_path / "isdir.png")]
    if how:  # the files in ro/ are the ones that must keep their bytes
        targets.insert(0, (ro / "keep.json", ro / "keep.bvh", ro / "keep.png"))
    for state_path, bvh_path, png_path in targets:
        script += [{"save_state": str(state_path)}, {"ctl": "files.export_bvh", "args": [str(bvh_path)]},
                   {"wait": "idle", "timeout": 30}, {"screenshot": str(png_path)}]
    script += [{"frames": 5}, {"screenshot": str(tmp_path / "after.png")}, {"save_state": str(tmp_path / "end.json")},
               {"ctl": "files.export_bvh", "args": [str(tmp_path / "end.bvh")]}, {"wait": "idle", "timeout": 30}]

    try:
        _, rep = run_window(ckpt, tmp_path, xvfb_display, script, "1024x640", timeout=300)
    finally:
        _unblock(ro, how)
    errors = rep["errors"]
    print(f"\nread-only folder blocked by: {how or 'nothing'}; {time.perf_counter() - t0:.0f} s")
    for e in errors:
        print("  error:", e)
    assert not any(e.startswith(("TimeoutError", "KeyError", "Traceback")) for e in errors), errors  # script ran on

    def shown(*words) -> str:
        hit = [e for e in errors if all(w in e for w in words)]
        assert hit, f"no error mentioning {words}: {errors}"
        assert all("\n" not in e for e in hit)
        return hit[0]

    for name in ("truncated.bvh", "garbage.bvh", "notbvh.bvh", "binary.bvh", "empty.bvh", "noarms.bvh", "folder.bvh"):
        shown(name)
    shown("drop a .bvh", "(got folder)"), shown("drop a .bvh", "badstate.json")
    shown("drop a .bvh", "truncated.safetensors")
    shown("missing.bvh", "no such file")
    shown("badstate.json", "JSON"), shown("wrongstate.json", "psi"), shown("nowhere.json")
    shown("folder: cannot read")
    shown("truncated.safetensors"), shown("flipped.safetensors")
    shown("walk.bvh", "no such file")
    shown("nan.safetensors", "contains NaN or Inf")  # refused at load, before a NaN motion reaches the view
    for state_path, bvh_path, png_path in targets:
        shown("save the state", str(state_path)), shown(str(bvh_path)), shown("screenshot", str(png_path))

    # ... and the app kept working: a motion, a screenshot and a state save after all of that
    assert rep["roles"] == ["main"], rep["roles"]  # (the original is not drawn: its file is gone)
    end = json.loads((tmp_path / "end.json").read_text())
    assert end["checkpoint"] == str(ckpt) and end["psi"] == pytest.approx(0.8)
    assert (tmp_path / "end.bvh").read_text().startswith("HIERARCHY")
    img = np.asarray(Image.open(tmp_path / "after.png").convert("RGB"))
    assert img.shape == (640, 1024, 3) and len(np.unique(img.reshape(-1, 3), axis=0)) > 200
    assert json.loads((tmp_path / "other.json").read_text())["checkpoint"] == str(other)

    # nothing on disk lost: the targets of the failed saves keep their bytes, no temp file is left
    assert {p.name: p.read_bytes() for p in ro.iterdir()} == old
    assert blocker.read_text() == "a regular file"
    for name in ("isdir.json", "isdir.bvh", "isdir.png"):
        assert [p.name for p in (tmp_path / name).iterdir()] == ["inside.txt"]
    left = [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]
    assert left == [], f"temp files left behind: {left}"
    assert all((bad / n).read_bytes() == (b if isinstance(b, bytes) else b.encode()) for n, b in files.items())
    assert not good.exists()
    print(f"test time {time.perf_counter() - t0:.0f} s")


def _box_in(box, w: float, h: float) -> bool:
    x0, y0, x1, y1 = box
    return 0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h


def test_error_popup_fits_a_small_window(tiny_ckpt, tmp_path, xvfb_display):
    """Many long errors in a 640x480 window: the popup stays inside the window (its messages scroll),
    its OK button is on screen and dismisses it, and the app goes on."""
    from PIL import Image

    bad = tmp_path / "bad"
    bad.mkdir()
    names = [f"a_motion_capture_take_with_a_rather_long_descriptive_file_name_number_{i:02d}.bvh" for i in range(14)]
    for i, name in enumerate(names):
        (bad / name).write_text(["HIERARCHY\nROOT Hips\n{\n", "not a bvh at all\n", ""][i % 3])
    trace = "Traceback (most recent call last):\n" + "".join(
        f'  File "/usr/lib/python3/site-packages/some/deep/module_{i}.py", line {10 * i}, in step_{i}\n'
        f"    result = call_something_long(argument_{i}, another_argument, yet_another_one)\n" for i in range(30))
    st = ExplorerState()
    st.map.n, st.map.method, st.map.k = 64, "pca", 4
    save_state(st, tmp_path / "start.json")
    wait_import = {"wait": "import", "timeout": 60}
    batch = [step for name in names for step in ({"drop": [str(bad / name)]}, wait_import)]
    script = [{"wait": "motion", "timeout": 60}, *batch, {"ctl": "error", "args": [trace + "RuntimeError: boom"]},
              {"frames": 4}, {"screenshot": str(tmp_path / "popup1.png")},
              {"click": "error_ok"}, {"frames": 3},
              {"ctl": "set_psi", "args": [0.8]}, {"wait": "motion", "timeout": 60}, {"frames": 3},
              {"screenshot": str(tmp_path / "after_ok.png")},
              *batch[:8], {"ctl": "error", "args": [trace]}, {"frames": 4},
              {"screenshot": str(tmp_path / "popup2.png")}]
    _, rep = run_window(tiny_ckpt, tmp_path, xvfb_display, script, "640x480", timeout=240)
    errors = rep["errors"]
    assert not any(e.startswith(("TimeoutError", "KeyError")) for e in errors), errors  # the script ran on
    for name in names:
        assert any(name in e for e in errors), (name, errors)
    w, h = rep["window_size"]
    assert (w, h) == (640, 480), rep["window_size"]
    rects = rep["rects"]
    popup, text, ok = rects["error_popup"], rects["error_text"], rects["error_ok"]  # the popup open at the end
    print(f"\npopup {popup}, text {text}, OK {ok} in a {w}x{h} window")
    assert _box_in(popup, w, h) and _box_in(ok, w, h), rects
    assert popup[1] <= text[1] < text[3] <= ok[1] < ok[3] <= popup[3], rects  # messages above OK, both inside
    assert popup[3] - popup[1] > h / 2  # bounded by the window, not by the (much taller) text
    assert rep["psi"] == pytest.approx(0.8)  # after OK the app went on
    shots = {n: np.asarray(Image.open(tmp_path / f"{n}.png").convert("RGB")).astype(int)
             for n in ("popup1", "after_ok", "popup2")}
    assert all(img.shape == (480, 640, 3) for img in shots.values())
    x0, y0, x1, y1 = (int(v) for v in popup)
    region = (slice(y0, y1), slice(x0, x1))
    assert np.abs(shots["popup1"][region] - shots["after_ok"][region]).mean() > 12  # ... and gone after OK
