"""BVH reader/writer: parsing, variants, round trips, a corpus of broken files, real data."""
from __future__ import annotations

import os
import random
import re
import tarfile
import time
from pathlib import Path

import numpy as np
import pytest

from modi.errors import BVHError, ModiError
from modi.io.bvh import MAX_DEPTH, MAX_JOINTS, BVHData, format_bvh, parse_bvh, read_bvh, read_bvh_bytes, write_bvh

REAL_CHANNELS = ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")

NAMES = ["Hips", "Spine", "Head", "LeftLeg", "LeftFoot"]
PARENTS = [-1, 0, 1, 0, 3]
OFFSETS = [[0.0, 0.0, 0.0], [0.0, 10.0, 0.0], [0.0, 5.0, 0.5], [2.0, -1.0, 0.0],
           [0.0, -8.0, 0.0]]
NCH = 6 + 4 * 3
FRAMES = 3
ROT = "Zrotation Xrotation Yrotation"


def motion_values(frames: int = FRAMES, nch: int = NCH) -> np.ndarray:
    """(frames, nch) distinct, exactly printable values."""
    f, c = np.meshgrid(np.arange(frames), np.arange(nch), indexing="ij")
    return np.round(f * 10.0 + c * 0.25 - 2.0, 2)


def good_text(frames: int = FRAMES, root_rot: str = ROT, joint_rot: str = ROT,
              frames_line: str | None = None) -> str:
    rows = "\n".join(" ".join(f"{v:g}" for v in row) for row in motion_values(frames))
    return f"""HIERARCHY
ROOT Hips
{{
  OFFSET 0.0 0.0 0.0
  CHANNELS 6 Xposition Yposition Zposition {root_rot}
  JOINT Spine
  {{
    OFFSET 0.0 10.0 0.0
    CHANNELS 3 {joint_rot}
    JOINT Head
    {{
      OFFSET 0.0 5.0 0.5
      CHANNELS 3 {joint_rot}
      End Site
      {{
        OFFSET 0.0 3.0 0.0
      }}
    }}
  }}
  JOINT LeftLeg
  {{
    OFFSET 2.0 -1.0 0.0
    CHANNELS 3 {joint_rot}
    JOINT LeftFoot
    {{
      OFFSET 0.0 -8.0 0.0
      CHANNELS 3 {joint_rot}
      End Site
      {{
        OFFSET 0.0 0.0 2.0
      }}
    }}
  }}
}}
MOTION
{frames_line or f"Frames: {frames}"}
Frame Time: 0.04
{rows}
"""


GOOD = good_text()


def assert_same(a: BVHData, b: BVHData) -> None:
    assert a.names == b.names
    np.testing.assert_array_equal(a.parents, b.parents)
    assert a.channels == b.channels
    np.testing.assert_allclose(a.offsets, b.offsets, atol=1e-5)
    assert a.motion.shape == b.motion.shape
    np.testing.assert_allclose(a.motion, b.motion, atol=1e-4)
    assert abs(a.frame_time - b.frame_time) < 1e-9
    assert sorted(a.end_sites) == sorted(b.end_sites)
    for j in a.end_sites:
        np.testing.assert_allclose(a.end_sites[j], b.end_sites[j], atol=1e-5)


# --------------------------------------------------------------------------- parsing


def test_parse_good_file():
    d = parse_bvh(GOOD, "good.bvh")
    assert d.names == NAMES and d.num_joints == 5 and d.source == "good.bvh"
    assert d.parents.dtype == np.int64
    np.testing.assert_array_equal(d.parents, PARENTS)
    np.testing.assert_array_equal(d.offsets, OFFSETS)
    assert d.channels[0] == ("Xposition", "Yposition", "Zposition",
                             "Zrotation", "Xrotation", "Yrotation")
    assert all(c == ("Zrotation", "Xrotation", "Yrotation") for c in d.channels[1:])
    assert sorted(d.end_sites) == [2, 4]
    np.testing.assert_array_equal(d.end_sites[2], [0, 3, 0])
    np.testing.assert_array_equal(d.end_sites[4], [0, 0, 2])
    assert d.num_frames == 3 and d.motion.shape == (3, NCH) and d.motion.dtype == np.float64
    np.testing.assert_allclose(d.motion, motion_values())
    assert d.frame_time == pytest.approx(0.04) and d.fps == pytest.approx(25.0)
    assert [d.rotation_order(j) for j in range(5)] == ["ZXY"] * 5


def test_rotations_and_positions():
    d = parse_bvh(GOOD)
    m = motion_values()
    rot = d.rotations_deg()
    assert rot.shape == (3, 5, 3)
    np.testing.assert_allclose(rot[:, 0], m[:, 3:6])          # root Z X Y as listed
    for j in range(1, 5):
        np.testing.assert_allclose(rot[:, j], m[:, 6 + 3 * (j - 1):9 + 3 * (j - 1)])
    pos = d.positions()
    assert pos.shape == (3, 5, 3)
    np.testing.assert_allclose(pos[:, 0], m[:, 0:3])          # position channels replace OFFSET
    np.testing.assert_allclose(pos[:, 1:], np.broadcast_to(np.array(OFFSETS)[1:], (3, 4, 3)))


def test_partial_channels_positions_and_rotations():
    text = GOOD.replace("CHANNELS 6 Xposition Yposition Zposition " + ROT,
                        "CHANNELS 4 Yposition Xrotation Zrotation Yrotation", 1)
    text = text.replace("CHANNELS 3 " + ROT, "CHANNELS 1 Yrotation", 1)
    nch = 4 + 1 + 3 * 3
    rows = "\n".join(" ".join(str(v) for v in r) for r in motion_values(3, nch))
    text = text[:text.index("Frame Time")] + "Frame Time: 0.04\n" + rows + "\n"
    d = parse_bvh(text)
    m = motion_values(3, nch)
    assert d.rotation_order(0) == "XZY" and d.rotation_order(1) == "Y"
    pos = d.positions()
    np.testing.assert_allclose(pos[:, 0, 1], m[:, 0])
    np.testing.assert_allclose(pos[:, 0, [0, 2]], 0.0)        # offset for missing axes
    rot = d.rotations_deg()
    np.testing.assert_allclose(rot[:, 0], m[:, 1:4])
    np.testing.assert_allclose(rot[:, 1], np.stack([m[:, 4], 0 * m[:, 4], 0 * m[:, 4]], 1))


def _variant(name: str) -> str:
    t = GOOD
    if name == "tabs":
        return re.sub(r"[ ]+", "\t", t)
    if name == "crlf":
        return t.replace("\n", "\r\n")
    if name == "cr":
        return t.replace("\n", "\r")
    if name == "blank_lines_spaces":
        t = t.replace("\n", "\n\n   ").replace(" ", "   ")
        return t.replace("Frames:   3", "Frames:3").replace("Frame   Time:   ", "Frame  Time :\t")
    if name == "lowercase":
        for kw in ("HIERARCHY", "ROOT", "JOINT", "End Site", "OFFSET", "CHANNELS", "MOTION",
                   "Frames:", "Frame Time:", "rotation", "position"):
            t = t.replace(kw, kw.lower())
        return t
    if name == "bom_and_trailing_blank":
        return "\ufeff" + t + "\n\n   \n"
    raise KeyError(name)


@pytest.mark.parametrize("name", ["tabs", "crlf", "cr", "blank_lines_spaces", "lowercase",
                                  "bom_and_trailing_blank"])
def test_whitespace_and_case_variants(name):
    text = _variant(name)
    d = parse_bvh(text, "v.bvh")
    assert_same(d, parse_bvh(GOOD))
    assert_same(read_bvh_bytes(text.encode("utf-8"), "v.bvh"), d)


@pytest.mark.parametrize("order", ["XYZ", "YXZ", "ZYX"])
def test_rotation_orders(order):
    chans = " ".join(a + "rotation" for a in order)
    d = parse_bvh(good_text(root_rot=chans, joint_rot=chans))
    assert all(d.rotation_order(j) == order for j in range(5))
    np.testing.assert_allclose(d.rotations_deg()[:, 2], motion_values()[:, 9:12])


def test_three_channel_root_and_zero_channel_joint():
    text = GOOD.replace("CHANNELS 6 Xposition Yposition Zposition", "CHANNELS 3", 1)
    head = text.index("JOINT Head")
    text = text[:head] + text[head:].replace("CHANNELS 3 " + ROT, "CHANNELS 0", 1)
    nch = 3 + 2 * 3 + 0 + 3
    rows = "\n".join(" ".join(str(v) for v in r) for r in motion_values(2, nch))
    text = text[:text.index("Frames:")] + "Frames: 2\nFrame Time: 0.5\n" + rows + "\n"
    d = parse_bvh(text)
    assert d.channels[0] == ("Zrotation", "Xrotation", "Yrotation") and d.channels[2] == ()
    assert d.rotation_order(2) == "" and d.motion.shape == (2, nch) and d.fps == 2.0
    np.testing.assert_allclose(d.rotations_deg()[:, 2], 0.0)
    np.testing.assert_allclose(d.positions()[:, 0], np.zeros((2, 3)))  # OFFSET of root
    assert_same(parse_bvh(format_bvh(d)), d)


def test_frames_zero():
    text = GOOD[:GOOD.index("Frames:")] + "Frames: 0\nFrame Time: 0.0333333\n"
    d = parse_bvh(text)
    assert d.motion.shape == (0, NCH) and d.num_frames == 0
    assert d.rotations_deg().shape == (0, 5, 3) and d.positions().shape == (0, 5, 3)
    assert_same(parse_bvh(format_bvh(d)), d)


def test_max_frames_and_stream(tmp_path):
    d = parse_bvh(good_text(frames=5), max_frames=2)
    np.testing.assert_allclose(d.motion, motion_values(5)[:2])
    p = tmp_path / "s.bvh"
    p.write_text(GOOD)
    with open(p, "rb") as fh:
        assert_same(read_bvh(fh), parse_bvh(GOOD))
    assert read_bvh(p).source == str(p)


# --------------------------------------------------------------------------- writing


def test_round_trip_file(tmp_path):
    d = read_bvh_bytes(GOOD.encode(), "good.bvh")
    out = tmp_path / "out.bvh"
    write_bvh(out, d)
    text = out.read_text()
    assert text.startswith("HIERARCHY\nROOT Hips\n{\n\tOFFSET ")
    assert "\nMOTION\nFrames: 3\nFrame Time: 0.04000000\n" in text
    assert "e-" not in text and "e+" not in text and "End Site" in text
    back = read_bvh(out)
    assert_same(back, d)
    assert out.name in back.source


def test_format_has_no_scientific_notation_and_no_negative_zero():
    d = parse_bvh(GOOD)
    d.motion[0, :4] = [1e-9, -1e-9, 123456789.125, -3.5e-5]
    text = format_bvh(d)
    line = text.split("Frame Time: 0.04000000\n")[1].split("\n")[0].split()
    assert line[:4] == ["0.000000", "0.000000", "123456789.125000", "-0.000035"]


def test_frame_time_written_from_data():
    d = parse_bvh(GOOD)
    d.frame_time = 1.0 / 30.0
    text = format_bvh(d)
    assert "Frame Time: 0.0333333333" in text
    assert abs(parse_bvh(text).frame_time - 1 / 30) < 1e-12
    d.frame_time = 0.0333333
    assert "Frame Time: 0.03333330\n" in format_bvh(d)


def test_from_arrays_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    nf = 7
    rot = rng.uniform(-180, 180, (nf, 5, 3))
    root = rng.normal(0, 50, (nf, 3))
    orders = ["ZXY", "XYZ", "YZX", "ZYX", "XZY"]
    d = BVHData.from_arrays(NAMES, PARENTS, OFFSETS, rot, orders, root, 1 / 60,
                            end_sites={2: [0, 3, 0]}, position_joints=(0, 3))
    assert d.channels[0] == ("Xposition", "Yposition", "Zposition",
                             "Zrotation", "Xrotation", "Yrotation")
    assert d.channels[1] == ("Xrotation", "Yrotation", "Zrotation")
    assert len(d.channels[3]) == 6 and d.motion.shape == (nf, 6 + 3 + 3 + 6 + 3)
    assert d.fps == pytest.approx(60.0)
    np.testing.assert_allclose(d.rotations_deg(), rot)
    np.testing.assert_allclose(d.positions()[:, 0], root)
    np.testing.assert_allclose(d.positions()[:, 3], np.broadcast_to(OFFSETS[3], (nf, 3)))
    write_bvh(tmp_path / "a.bvh", d)
    back = read_bvh(tmp_path / "a.bvh")
    assert_same(back, d)
    np.testing.assert_allclose(back.rotations_deg(), rot, atol=1e-4)
    assert [back.rotation_order(j) for j in range(5)] == orders
    # a single order string applies to every joint
    single = BVHData.from_arrays(NAMES, PARENTS, OFFSETS, rot, "yxz", root, 0.04)
    assert all(single.rotation_order(j) == "YXZ" for j in range(5))


@pytest.mark.parametrize("kwargs", [
    {"parents": [-1, 0, 3, 0, 3]},                   # parent after child: not pre-order
    {"rotation_orders": "ZXX"},
    {"offsets": np.zeros((4, 3))},
    {"frame_time": 0.0},
    {"root_positions": np.zeros((2, 3))},
    {"names": ["a", "b", "a", "c", "d"]},
])
def test_from_arrays_rejects_bad_input(kwargs):
    args = dict(names=NAMES, parents=PARENTS, offsets=OFFSETS, rotations_deg=np.zeros((3, 5, 3)),
                rotation_orders="ZXY", root_positions=np.zeros((3, 3)), frame_time=0.04)
    args.update(kwargs)
    with pytest.raises(BVHError, match="<arrays>"):
        BVHData.from_arrays(**args)


def test_write_is_atomic_and_replaces(tmp_path):
    out = tmp_path / "clip.bvh"
    out.write_text("old contents")
    d = parse_bvh(GOOD)
    write_bvh(out, d)
    assert read_bvh(out).num_frames == 3
    assert sorted(os.listdir(tmp_path)) == ["clip.bvh"]        # no temp file left behind
    d.motion = d.motion[:, :-1]                                # inconsistent -> refuses
    with pytest.raises(BVHError, match="clip.bvh"):
        write_bvh(out, d)
    assert read_bvh(out).num_frames == 3 and sorted(os.listdir(tmp_path)) == ["clip.bvh"]
    with pytest.raises(BVHError, match="missing"):
        write_bvh(tmp_path / "missing" / "x.bvh", parse_bvh(GOOD))
    assert sorted(os.listdir(tmp_path)) == ["clip.bvh"]


def test_write_nan_rejected(tmp_path):
    d = parse_bvh(GOOD)
    d.motion[1, 4] = np.nan
    with pytest.raises(BVHError, match="NaN"):
        write_bvh(tmp_path / "n.bvh", d)
    assert not list(tmp_path.iterdir())


def test_read_missing_file(tmp_path):
    with pytest.raises(BVHError, match="nope.bvh"):
        read_bvh(tmp_path / "nope.bvh")


# --------------------------------------------------------------------------- broken corpus


def _cut_points() -> list[int]:
    """10 byte offsets spread over the hierarchy and motion, all before the last frame line
    (cutting inside the last line can still leave a valid, shorter number)."""
    last_line = GOOD.rstrip("\n").rindex("\n") + 1
    return [int(last_line * f) for f in (0.02, 0.1, 0.2, 0.35, 0.5, 0.62, 0.75, 0.85, 0.93, 0.99)]


def _replace_row(text: str, row: int, new: str) -> str:
    lines = text.split("\n")
    start = lines.index("Frame Time: 0.04") + 1
    lines[start + row] = new
    return "\n".join(lines)


def _first_row() -> list[str]:
    return GOOD.split("Frame Time: 0.04\n")[1].split("\n")[0].split()


def _deep_joints(depth: int) -> str:
    body = "".join(f"JOINT j{i}\n{{\nOFFSET 0 0 0\nCHANNELS 0\n" for i in range(depth))
    return "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\n" + body + "}\n" * (depth + 1) + \
        "MOTION\nFrames: 0\nFrame Time: 0.1\n"


def _many_joints(n: int) -> str:
    body = "".join(f"JOINT j{i}\n{{\nOFFSET 0 0 0\nCHANNELS 0\n}}\n" for i in range(n))
    return "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\n" + body + "}\nMOTION\nFrames: 0\nFrame Time: 0.1\n"


_rng = random.Random(1234)
BROKEN: dict[str, bytes | str] = {f"truncated@{p}": GOOD[:p] for p in _cut_points()}
BROKEN.update({
    "channels_count_too_big": GOOD.replace("CHANNELS 3 " + ROT, "CHANNELS 4 " + ROT, 1),
    "channels_count_too_small": GOOD.replace("CHANNELS 3 " + ROT, "CHANNELS 2 " + ROT, 1),
    "channels_count_not_int": GOOD.replace("CHANNELS 3 ", "CHANNELS three ", 1),
    "unknown_channel": GOOD.replace("CHANNELS 3 Zrotation", "CHANNELS 3 Wrotation", 1),
    "duplicate_channel": GOOD.replace("CHANNELS 3 Zrotation Xrotation",
                                      "CHANNELS 3 Zrotation Zrotation", 1),
    "offset_not_number": GOOD.replace("OFFSET 0.0 10.0 0.0", "OFFSET 0.0 ten 0.0"),
    "offset_nan": GOOD.replace("OFFSET 0.0 10.0 0.0", "OFFSET 0.0 nan 0.0"),
    "offset_missing_value": GOOD.replace("OFFSET 0.0 10.0 0.0", "OFFSET 0.0 10.0"),
    "missing_offset": GOOD.replace("    OFFSET 0.0 10.0 0.0\n", ""),
    "motion_not_number": _replace_row(GOOD, 1, " ".join(_first_row()[:-1] + ["abc"])),
    "motion_nan": _replace_row(GOOD, 1, " ".join(["nan"] + _first_row()[1:])),
    "motion_inf": _replace_row(GOOD, 2, " ".join(_first_row()[:5] + ["-inf"] + _first_row()[6:])),
    "missing_motion": GOOD.replace("MOTION\n", ""),
    "missing_hierarchy": GOOD.replace("HIERARCHY\n", ""),
    "missing_frames_line": GOOD.replace("Frames: 3\n", ""),
    "missing_frame_time": GOOD.replace("Frame Time: 0.04\n", ""),
    "fewer_frames_than_declared": good_text(frames_line="Frames: 5"),
    "more_frames_than_declared": good_text(frames_line="Frames: 2"),
    "short_motion_line": _replace_row(GOOD, 1, " ".join(_first_row()[:-1])),
    "long_motion_line": _replace_row(GOOD, 0, " ".join(_first_row() + ["1.0"])),
    "huge_frames_declared": good_text(frames=2, frames_line="Frames: 1000000000"),
    "negative_frames": good_text(frames_line="Frames: -3"),
    "non_integer_frames": good_text(frames_line="Frames: 3.5"),
    "zero_frame_time": GOOD.replace("Frame Time: 0.04", "Frame Time: 0"),
    "negative_frame_time": GOOD.replace("Frame Time: 0.04", "Frame Time: -0.04"),
    "nan_frame_time": GOOD.replace("Frame Time: 0.04", "Frame Time: nan"),
    "binary_junk": bytes(_rng.randrange(256) for _ in range(2000)) + b"\0",
    "junk_after_header": GOOD.encode()[:300] + b"\x00\xff\xfe" + GOOD.encode()[300:],
    "not_utf8": GOOD.encode().replace(b"Spine", b"Sp\xe9ne"),
    "control_chars": GOOD.replace("Head", "He\x01ad"),
    "empty": b"",
    "only_whitespace": "  \n\t\r\n   \n",
    "extra_closing_brace": GOOD.replace("}\nMOTION", "}\n}\nMOTION"),
    "missing_closing_brace": GOOD.replace("    }\n  }\n  JOINT LeftLeg", "    }\n  JOINT LeftLeg"),
    "missing_open_brace": GOOD.replace("JOINT Spine\n  {", "JOINT Spine\n"),
    "duplicate_joint_names": GOOD.replace("JOINT LeftFoot", "JOINT Spine"),
    "end_site_with_channels": GOOD.replace("End Site\n      {\n",
                                           "End Site\n      {\n CHANNELS 1 Xrotation\n", 1),
    "deeply_nested_braces": "HIERARCHY\nROOT a\n" + "{\n" * 50_000,
    "deeply_nested_joints": _deep_joints(MAX_DEPTH + 5),
    "too_many_joints": _many_joints(MAX_JOINTS + 1),
    "junk_text": "hello world\nthis is not a bvh file\n" * 100,
})


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_broken_file_raises_bvherror(case):
    blob = BROKEN[case]
    data = blob.encode("utf-8") if isinstance(blob, str) else blob
    t0 = time.perf_counter()
    with pytest.raises(BVHError) as info:
        read_bvh_bytes(data, "broken.bvh")
    elapsed = time.perf_counter() - t0
    msg = str(info.value)
    assert isinstance(info.value, ModiError)
    assert "broken.bvh" in msg
    if case != "empty":
        assert re.search(r"broken\.bvh:\d+: ", msg), msg
    assert "internal" not in msg
    if isinstance(blob, str):                       # same verdict through the str entry point
        with pytest.raises(BVHError, match=r"broken\.bvh"):
            parse_bvh(blob, "broken.bvh")
    assert elapsed < 5.0, f"{case} took {elapsed:.2f}s"


@pytest.mark.parametrize("case, line, words", [
    ("short_motion_line", GOOD.count("\n", 0, GOOD.index("Frame Time")) + 3, "17 values"),
    ("fewer_frames_than_declared", GOOD.count("\n") , "after 3 frames"),
    ("more_frames_than_declared", GOOD.count("\n"), "more motion data"),
    ("huge_frames_declared", GOOD.count("\n") - 1, "1000000000"),
    ("motion_not_number", GOOD.count("\n", 0, GOOD.index("Frame Time")) + 3, "'abc'"),
    ("motion_inf", GOOD.count("\n", 0, GOOD.index("Frame Time")) + 4, "Hips.Yrotation"),
    ("unknown_channel", 9, "Wrotation"),
    ("channels_count_too_big", 9, "declares 4 channels but lists 3"),
    ("channels_count_too_small", 9, "declares 2 channels but lists more"),
    ("missing_open_brace", 8, "expected '{' after JOINT name, got 'OFFSET'"),
    ("duplicate_joint_names", 24, "first defined at line 6"),
    ("negative_frames", GOOD.count("\n", 0, GOOD.index("Frames")) + 1, "negative"),
    ("zero_frame_time", GOOD.count("\n", 0, GOOD.index("Frame Time")) + 1, "frame time"),
])
def test_error_names_the_right_line(case, line, words):
    with pytest.raises(BVHError) as info:
        parse_bvh(BROKEN[case], "walk.bvh")
    assert f"walk.bvh:{line}: " in str(info.value), str(info.value)
    assert words in str(info.value)


def test_random_mutations_never_escape():
    """Random byte edits of a good file either parse or raise BVHError, never anything else."""
    rng = random.Random(7)
    base = bytearray(GOOD.encode())
    for _ in range(400):
        blob = bytearray(base)
        for _ in range(rng.randint(1, 4)):
            i = rng.randrange(len(blob))
            op = rng.random()
            if op < 0.4:
                del blob[i:i + rng.randint(1, 20)]
            elif op < 0.7:
                blob[i] = rng.choice(b"{}\n\r\t 0123456789.-+eEnaXYZ:\x00\xff")
            else:
                blob[i:i] = rng.choice([b"{", b"}", b"\n", b"JOINT x", b"End Site", b" 1e999",
                                        b"CHANNELS 9", b"MOTION\n", b"Frames: 9\n"])
        try:
            read_bvh_bytes(bytes(blob), "fuzz.bvh")
        except BVHError as exc:
            assert "fuzz.bvh" in str(exc) and "internal" not in str(exc)


def test_large_motion_round_trip():
    """A long clip (5 joints x 6 channels, 2000 frames) formats and parses back."""
    d = parse_bvh(GOOD)
    d = BVHData(d.names, d.parents, d.offsets, [REAL_CHANNELS] * 5, d.end_sites, 1 / 30,
                np.random.default_rng(1).normal(0, 90, (2000, 30)))
    assert_same(parse_bvh(format_bvh(d)), d)


# --------------------------------------------------------------------------- real data

DATA = Path(__file__).resolve().parents[3] / "shared/data/bandai-namco"
DATASET1 = DATA / "Bandai-Namco-Research-Motiondataset-1/data"
ARCHIVE_NAME = "Bandai-Namco-Research-Motiondataset-2.tar.xz"


def _check_real(d: BVHData) -> None:
    assert d.num_joints == 22, d.source
    assert all(c == REAL_CHANNELS for c in d.channels), d.source
    assert d.fps == pytest.approx(30.0, abs=1e-3), d.source
    assert d.num_frames > 0 and d.motion.shape == (d.num_frames, 22 * 6)
    assert_same(parse_bvh(format_bvh(d), d.source), d)


@pytest.mark.realdata
def test_realdata_dataset1_round_trip():
    if not DATASET1.is_dir():
        pytest.skip(f"real data not present at {DATASET1}")
    files = sorted(DATASET1.glob("*.bvh"))
    if not files:
        pytest.skip(f"no .bvh files in {DATASET1}")
    for f in files:
        _check_real(read_bvh(f))


@pytest.mark.realdata
def test_realdata_dataset2_archive_stream():
    candidates = [DATASET1 / ARCHIVE_NAME, DATASET1.parent / ARCHIVE_NAME, DATA / ARCHIVE_NAME]
    archive = next((p for p in candidates if p.is_file()), None)
    if archive is None:
        pytest.skip(f"{ARCHIVE_NAME} not present next to {DATASET1}")
    seen = 0
    with tarfile.open(archive, "r|xz") as tar:
        for member in tar:
            if not (member.isfile() and member.name.lower().endswith(".bvh")):
                continue
            _check_real(read_bvh_bytes(tar.extractfile(member).read(),
                                       f"{archive.name}:{member.name}"))
            seen += 1
            if seen == 50:
                break
    assert seen > 0, f"no .bvh members in {archive}"
