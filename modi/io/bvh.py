"""BVH motion-capture files: a robust reader and a Blender-compatible writer.

A BVH file is a HIERARCHY (ROOT/JOINT blocks with OFFSET and CHANNELS, End Sites)
followed by MOTION (``Frames:``, ``Frame Time:``, one line of channel values per frame).
Every problem raises :class:`~modi.errors.BVHError` naming the file and 1-based line,
e.g. ``walk.bvh:17: expected '{' after JOINT name, got 'OFFSET'``.
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass

import numpy as np

from modi.errors import BVHError
from modi.io.bvh_format import (
    CANONICAL_CHANNELS,
    NUMBER,
    channel_label,
    check_data,
    fields_from_arrays,
    format_bvh,
    parse_motion,
    write_bvh,
)

__all__ = ["BVHData", "parse_bvh", "read_bvh", "read_bvh_bytes", "format_bvh", "write_bvh",
           "MAX_JOINTS", "MAX_DEPTH"]

MAX_JOINTS = 10_000
MAX_DEPTH = 1_000
_KEYWORDS = {"HIERARCHY", "ROOT", "JOINT", "END", "OFFSET", "CHANNELS", "MOTION"}
_TOKEN = re.compile(r"[{}]|[^\s{}]+")
_CONTROL = re.compile(r"[\x00-\x08\x0e-\x1f\x7f]")
_UINT = re.compile(r"\+?[0-9]+")
_FRAMES = re.compile(r"\s*frames\s*:?\s*(.*?)\s*\Z", re.I)
_FRAME_TIME = re.compile(r"\s*frame\s*time\s*:?\s*(.*?)\s*\Z", re.I)


@dataclass
class BVHData:
    """One BVH file. J joints in depth-first pre-order (End Sites are not joints), F frames."""

    names: list[str]                  # (J,)
    parents: np.ndarray               # (J,) int64, -1 for a root
    offsets: np.ndarray               # (J, 3) float64 OFFSET values
    channels: list[tuple[str, ...]]   # per joint, e.g. ('Zrotation', 'Xrotation', 'Yrotation')
    end_sites: dict[int, np.ndarray]  # joint index -> End Site offset (3,)
    frame_time: float                 # seconds per frame
    motion: np.ndarray                # (F, sum of channel counts) float64
    source: str = "<string>"

    @property
    def num_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def num_joints(self) -> int:
        return len(self.names)

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    def rotation_order(self, j: int) -> str:
        """Axes of joint ``j``'s rotation channels as listed, e.g. 'ZXY' ('' if none)."""
        return "".join(c[0] for c in self.channels[j] if c.endswith("rotation"))

    def _columns(self, kind: str, by_axis: bool) -> np.ndarray:
        """(J, 3) motion column of each joint's ``kind`` channels, -1 where absent.

        Slot = axis X/Y/Z if ``by_axis`` else position among that joint's listed channels."""
        cols = np.full((len(self.channels), 3), -1, dtype=np.int64)
        start = 0
        for j, chans in enumerate(self.channels):
            k = 0
            for c, name in enumerate(chans):
                if name.endswith(kind):
                    cols[j, "XYZ".index(name[0]) if by_axis else k] = start + c
                    k += 1
            start += len(chans)
        return cols

    def rotations_deg(self) -> np.ndarray:
        """(F, J, 3) Euler angles in degrees, joint j's in the order ``rotation_order(j)``.

        Zeros for joints without rotation channels (and for the slots past
        ``len(rotation_order(j))`` of a joint with only one or two rotation channels)."""
        cols = self._columns("rotation", by_axis=False)
        padded = np.concatenate([self.motion, np.zeros((self.num_frames, 1))], axis=1)
        return padded[:, cols]  # column -1 is the zero padding

    def positions(self) -> np.ndarray:
        """(F, J, 3) local translations: position channels where present, else OFFSET."""
        cols = self._columns("position", by_axis=True)
        out = np.repeat(np.asarray(self.offsets, dtype=np.float64)[None], self.num_frames, axis=0)
        present = cols >= 0
        out[:, present] = self.motion[:, cols[present]]
        return out

    @classmethod
    def from_arrays(cls, names, parents, offsets, rotations_deg, rotation_orders,
                    root_positions, frame_time, end_sites=None,
                    position_joints=(0,)) -> "BVHData":
        """Build a BVHData from arrays.

        rotations_deg (F, J, 3): joint j's angles in the order rotation_orders[j]
        (one str for all joints, or a list of J). root_positions (F, 3) for joint 0.
        Joints in ``position_joints`` get X/Y/Zposition channels before their
        rotations (joint 0 from root_positions, others their offset, constant)."""
        fields = fields_from_arrays(names, parents, offsets, rotations_deg, rotation_orders,
                                    root_positions, frame_time, end_sites, position_joints)
        data = cls(*fields)
        check_data(data, "<arrays>")
        return data


def _show(tok: str) -> str:
    """Quote a token for an error message, shortened."""
    return repr(tok if len(tok) <= 40 else tok[:37] + "...")


class _Lexer:
    """Whitespace/brace tokenizer over a list of lines that knows each token's line."""

    def __init__(self, lines: list[str], src: str):
        self.lines, self.src = lines, src
        self.next_line = 0   # index of the next line to tokenize
        self.line = 1        # 1-based line of the current token buffer
        self.buf: list[str] = []
        self.pos = 0

    def error(self, msg: str, line: int | None = None) -> BVHError:
        return BVHError(f"{self.src}:{self.line if line is None else line}: {msg}")

    def peek(self) -> str | None:
        while self.pos >= len(self.buf):
            if self.next_line >= len(self.lines):
                return None
            self.buf, self.pos = _TOKEN.findall(self.lines[self.next_line]), 0
            self.next_line += 1
            self.line = self.next_line
        return self.buf[self.pos]

    def take(self, what: str) -> str:
        tok = self.peek()
        if tok is None:
            raise self.error(f"unexpected end of file, expected {what}")
        self.pos += 1
        return tok

    def rest_of_line(self) -> list[str]:
        """Consume the tokens left on the current line up to a brace."""
        start = self.pos
        while self.pos < len(self.buf) and self.buf[self.pos] not in "{}":
            self.pos += 1
        return self.buf[start:self.pos]

    def number(self, what: str) -> float:
        tok = self.take(what)
        if NUMBER.fullmatch(tok) is None:
            raise self.error(f"expected a number for {what}, got {_show(tok)}")
        value = float(tok)
        if not np.isfinite(value):
            raise self.error(f"non-finite value {_show(tok)} for {what}")
        return value


class _Open:
    """A ROOT/JOINT/End Site block whose '}' has not been read yet."""
    __slots__ = ("joint", "line", "end_site", "offset", "has_channels")

    def __init__(self, joint: int, line: int, end_site: bool):
        self.joint, self.line, self.end_site = joint, line, end_site
        self.offset: list[float] | None = None
        self.has_channels = False


def _parse_hierarchy(lex: _Lexer):
    """Parse up to and including the MOTION keyword; returns the hierarchy lists."""
    tok = lex.take("'HIERARCHY'")
    if tok.upper() != "HIERARCHY":
        raise lex.error(f"expected 'HIERARCHY' at the start of the file, got {_show(tok)}")
    names, parents, offsets, channels, end_sites = [], [], [], [], {}
    first_line: dict[str, int] = {}
    stack: list[_Open] = []
    while True:
        tok = lex.peek()
        if tok is None:
            if stack:
                what = "End Site" if stack[-1].end_site else f"joint {_show(names[stack[-1].joint])}"
                raise lex.error(f"unexpected end of file inside {what} opened at line "
                                f"{stack[-1].line} (missing '}}' and MOTION section)")
            raise lex.error("missing MOTION section after the hierarchy")
        key = tok.upper()
        lex.pos += 1
        top = stack[-1] if stack else None
        if key in ("ROOT", "JOINT") and (key == "ROOT") == (top is None):
            if top is not None and top.end_site:
                raise lex.error("JOINT inside an End Site (End Site may contain only OFFSET)")
            if len(stack) >= MAX_DEPTH:
                raise lex.error(f"hierarchy nested deeper than {MAX_DEPTH} joints")
            if len(names) >= MAX_JOINTS:
                raise lex.error(f"more than {MAX_JOINTS} joints")
            name = " ".join(lex.rest_of_line())
            if not name:
                raise lex.error(f"expected a joint name after {key}")
            if name in first_line:
                raise lex.error(f"duplicate joint name {_show(name)} (first defined at line "
                                f"{first_line[name]})")
            first_line[name] = lex.line
            brace = lex.take(f"'{{' after {key} name")
            if brace != "{":
                raise lex.error(f"expected '{{' after {key} name, got {_show(brace)}")
            stack.append(_Open(len(names), lex.line, False))
            names.append(name)
            parents.append(top.joint if top else -1)
            offsets.append(None)
            channels.append(())
        elif key == "MOTION" and top is None:
            if not names:
                raise lex.error("MOTION before any ROOT joint")
            if lex.pos < len(lex.buf):
                raise lex.error(f"unexpected {_show(lex.buf[lex.pos])} after MOTION")
            return names, parents, offsets, channels, end_sites
        elif top is None:
            raise lex.error(f"expected 'ROOT' or 'MOTION', got {_show(tok)}"
                            + (" (unbalanced braces: extra '}')" if tok == "}" else ""))
        elif key == "OFFSET":
            if top.offset is not None:
                raise lex.error("second OFFSET in the same block")
            top.offset = [lex.number(f"OFFSET {axis}") for axis in "XYZ"]
        elif key == "CHANNELS" and not top.end_site:
            if top.has_channels:
                raise lex.error("second CHANNELS in the same joint")
            top.has_channels = True
            channels[top.joint] = _parse_channels(lex)
        elif key == "END" and not top.end_site:
            site = lex.take("'Site' after End")
            if site.upper() != "SITE":
                raise lex.error(f"expected 'Site' after 'End', got {_show(site)}")
            if top.joint in end_sites:
                raise lex.error(f"second End Site in joint {_show(names[top.joint])}")
            lex.rest_of_line()
            brace = lex.take("'{' after End Site")
            if brace != "{":
                raise lex.error(f"expected '{{' after End Site, got {_show(brace)}")
            if len(stack) >= MAX_DEPTH:
                raise lex.error(f"hierarchy nested deeper than {MAX_DEPTH} joints")
            end_sites[top.joint] = None
            stack.append(_Open(top.joint, lex.line, True))
        elif key == "}":
            if top.offset is None:
                what = "End Site" if top.end_site else f"joint {_show(names[top.joint])}"
                raise lex.error(f"{what} opened at line {top.line} has no OFFSET")
            if top.end_site:
                end_sites[top.joint] = np.array(top.offset, dtype=np.float64)
            else:
                offsets[top.joint] = top.offset
            stack.pop()
        else:
            where = "End Site" if top.end_site else f"joint {_show(names[top.joint])}"
            hint = {"MOTION": " (unbalanced braces: missing '}')",
                    "ROOT": " (unbalanced braces: missing '}')",
                    "CHANNELS": " (End Site may contain only OFFSET)",
                    "END": " (End Site may contain only OFFSET)"}.get(key, "")
            raise lex.error(f"unexpected {_show(tok)} in {where} opened at line {top.line}{hint}")


def _parse_channels(lex: _Lexer) -> tuple[str, ...]:
    line = lex.line  # of the CHANNELS keyword
    count = lex.take("channel count")
    if not _UINT.fullmatch(count) or len(count) > 3:
        raise lex.error("CHANNELS count must be a small non-negative integer, "
                        f"got {_show(count)}")
    n = int(count)
    if n > len(CANONICAL_CHANNELS):
        raise lex.error(f"CHANNELS {n}: a joint has at most {len(CANONICAL_CHANNELS)} channels")
    chans: list[str] = []
    for k in range(n):
        tok = lex.peek()
        canon = CANONICAL_CHANNELS.get(tok.lower()) if tok is not None else None
        if canon is None:
            if tok is None or tok in "{}" or tok.upper() in _KEYWORDS:
                raise lex.error(f"CHANNELS declares {n} channels but lists {k}", line)
            raise lex.error(f"unknown channel name {_show(tok)} "
                            "(expected X/Y/Z position or rotation)")
        if canon in chans:
            raise lex.error(f"duplicate channel {canon!r}")
        chans.append(canon)
        lex.pos += 1
    same_line = lex.pos < len(lex.buf)
    tok = lex.peek()
    if tok is not None and (tok.lower() in CANONICAL_CHANNELS or (
            same_line and tok not in "{}" and tok.upper() not in _KEYWORDS)):
        raise lex.error(f"CHANNELS declares {n} channels but lists more ({_show(tok)})", line)
    return tuple(chans)


def _header_value(lines: list[str], i: int, pattern, label: str, src: str) -> tuple[str, int]:
    """Find the next non-blank line from index ``i``; return (value text, its index)."""
    while i < len(lines) and not lines[i].strip():
        i += 1
    if i >= len(lines):
        raise BVHError(f"{src}:{len(lines)}: unexpected end of file, expected '{label}'")
    match = pattern.match(lines[i])
    if match is None:
        raise BVHError(f"{src}:{i + 1}: expected '{label}', got {_show(lines[i].strip())}")
    if not match.group(1):
        raise BVHError(f"{src}:{i + 1}: missing value after '{label}'")
    return match.group(1), i


def parse_bvh(text: str, source: str = "<string>", max_frames: int | None = None) -> BVHData:
    """Parse BVH ``text``; errors name ``source`` and the line. ``max_frames`` keeps at most
    that many frames (later lines are not read)."""
    if isinstance(text, (bytes, bytearray, memoryview)):
        return read_bvh_bytes(bytes(text), source, max_frames)
    src = str(source)
    if not isinstance(text, str):
        raise BVHError(f"{src}: expected BVH text (str), got {type(text).__name__}")
    try:
        return _parse_text(text, src, max_frames)
    except MemoryError:
        raise BVHError(f"{src}: out of memory while parsing (file too large?)") from None
    except RecursionError:
        raise BVHError(f"{src}: structure too deeply nested") from None


def _parse_text(text: str, src: str, max_frames: int | None) -> BVHData:
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    text = text.removeprefix("\ufeff")
    bad = _CONTROL.search(text)
    if bad is not None:
        line = text.count("\n", 0, bad.start()) + 1
        raise BVHError(f"{src}:{line}: binary data (control character "
                       f"0x{ord(bad.group()):02x}); not a text BVH file")
    if not text.strip():
        raise BVHError(f"{src}:1: file is empty" + (" (only whitespace)" if text else ""))
    lines = text.split("\n")
    lex = _Lexer(lines, src)
    names, parents, offsets, channels, end_sites = _parse_hierarchy(lex)
    frames_text, i = _header_value(lines, lex.next_line, _FRAMES, "Frames:", src)
    if frames_text.startswith("-") and _UINT.fullmatch(frames_text[1:]):
        raise BVHError(f"{src}:{i + 1}: negative frame count {_show(frames_text)}")
    if not _UINT.fullmatch(frames_text):
        raise BVHError(f"{src}:{i + 1}: frame count must be a non-negative integer, "
                       f"got {_show(frames_text)}")
    if len(frames_text) > 15:
        raise BVHError(f"{src}:{i + 1}: implausible frame count {_show(frames_text)}")
    declared = int(frames_text)
    time_text, i = _header_value(lines, i + 1, _FRAME_TIME, "Frame Time:", src)
    try:
        frame_time = float(time_text)
    except ValueError:
        raise BVHError(f"{src}:{i + 1}: frame time must be a number, got "
                       f"{_show(time_text)}") from None
    if not np.isfinite(frame_time) or frame_time <= 0:
        raise BVHError(f"{src}:{i + 1}: frame time must be positive and finite, "
                       f"got {_show(time_text)}")
    if not np.isfinite(1.0 / frame_time):
        raise BVHError(f"{src}:{i + 1}: frame time {_show(time_text)} is too small (the frame rate "
                       "would be infinite)")
    nch = sum(len(c) for c in channels)
    motion = parse_motion(lines, i + 1, declared, nch, src, max_frames, i + 1,
                           lambda col: channel_label(channels, names, col))
    return BVHData(names=names, parents=np.array(parents, dtype=np.int64),
                   offsets=np.array(offsets, dtype=np.float64).reshape(len(names), 3),
                   channels=channels, end_sites=end_sites, frame_time=frame_time,
                   motion=motion, source=src)


def _line_of_byte(data: bytes, pos: int) -> int:
    head = data[:pos]
    return head.count(b"\n") + head.count(b"\r") - head.count(b"\r\n") + 1


def read_bvh_bytes(data: bytes, source: str = "<bytes>", max_frames: int | None = None) -> BVHData:
    """Decode (UTF-8, optional BOM; UTF-16 with BOM) and parse BVH bytes, e.g. a tar member."""
    data = bytes(data)
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        try:
            return parse_bvh(data.decode("utf-16"), source, max_frames)
        except UnicodeDecodeError:
            raise BVHError(f"{source}:1: invalid UTF-16 text") from None
    nul = data.find(b"\0")
    if nul >= 0:
        raise BVHError(f"{source}:{_line_of_byte(data, nul)}: binary data (NUL byte at offset "
                       f"{nul}); not a text BVH file")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise BVHError(f"{source}:{_line_of_byte(data, exc.start)}: not UTF-8 text (byte "
                       f"0x{data[exc.start]:02x} at offset {exc.start})") from None
    except MemoryError:
        raise BVHError(f"{source}: file too large to decode") from None
    return parse_bvh(text, source, max_frames)


def read_bvh(path, max_frames: int | None = None) -> BVHData:
    """Read a BVH file from a path or a binary file-like object (``.read()``)."""
    if hasattr(path, "read"):
        src = str(getattr(path, "name", "<stream>"))
        try:
            data = path.read()
        except OSError as exc:
            raise BVHError(f"{src}: cannot read: {exc}") from exc
        return parse_bvh(data, src, max_frames)
    src = os.fsdecode(os.fspath(path))
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        raise BVHError(f"{src}: cannot read: {exc.strerror or exc}") from exc
    except MemoryError:
        raise BVHError(f"{src}: file too large to read") from None
    return read_bvh_bytes(data, src, max_frames)
