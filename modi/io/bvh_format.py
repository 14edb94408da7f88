"""BVH file-format helpers for :mod:`modi.io.bvh`: data checks, MOTION block reader, writer.

Output is what Blender's BVH importer reads: tab-indented HIERARCHY, ``Frames: N``,
``Frame Time: %.8f`` (more digits only when 8 would not round-trip), and fixed-point
motion values (``%.{precision}f``, never scientific notation).
"""
from __future__ import annotations

import os
import re
import tempfile
import warnings

import numpy as np

from modi.errors import BVHError

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
#: a decimal number as BVH writes it (ASCII digits; nan/inf matched so they can be named)
NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"
                    r"|[+-]?(?:inf|infinity|nan)", re.IGNORECASE)
#: lower-case spelling -> canonical channel name
CANONICAL_CHANNELS = {c.lower(): c for c in POSITION_CHANNELS + ROTATION_CHANNELS}


def check_data(data, where: str) -> None:
    """Raise BVHError (prefixed ``where: ``) unless ``data`` is a consistent BVHData.

    Checks: unique, writable joint names; parents (J,) in depth-first pre-order;
    offsets (J,3) finite; valid, non-repeated channels; motion (F, sum channels)
    finite; End Sites (3,) finite on existing joints; frame_time finite and > 0.
    """
    def fail(msg):
        raise BVHError(f"{where}: {msg}")

    names = list(data.names)
    nj = len(names)
    if nj == 0:
        fail("no joints")
    seen = set()
    for name in names:
        if not isinstance(name, str) or not name or name != " ".join(name.split()) \
                or "{" in name or "}" in name:
            fail(f"joint name {name!r} cannot be written (empty, braces or odd whitespace)")
        if name in seen:
            fail(f"duplicate joint name {name!r}")
        seen.add(name)
    parents = np.asarray(data.parents)
    if parents.shape != (nj,) or not np.issubdtype(parents.dtype, np.integer):
        fail(f"parents must be ({nj},) integers, got shape {parents.shape} {parents.dtype}")
    ancestors: list[int] = []  # chain from a root to the previous joint
    for j, p in enumerate(parents.tolist()):
        while ancestors and ancestors[-1] != p:
            ancestors.pop()
        if p != -1 and not ancestors:
            fail(f"joint {j} ({names[j]!r}): parent {p} is not an earlier joint on the "
                 "current branch (joints must be in depth-first pre-order)")
        ancestors.append(j)
    try:
        offsets = np.asarray(data.offsets, dtype=np.float64)
        motion = np.asarray(data.motion, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        fail(f"offsets and motion must be numeric arrays ({exc})")
    if offsets.shape != (nj, 3):
        fail(f"offsets must have shape ({nj}, 3), got {offsets.shape}")
    if not np.isfinite(offsets).all():
        fail("offsets contain NaN or inf")
    if len(data.channels) != nj:
        fail(f"{len(data.channels)} channel lists for {nj} joints")
    for j, chans in enumerate(data.channels):
        valid = all(c in CANONICAL_CHANNELS.values() for c in chans)
        if not valid or len(set(chans)) != len(chans):
            fail(f"joint {names[j]!r}: invalid or repeated channels {tuple(chans)}")
    nch = sum(len(c) for c in data.channels)
    if motion.ndim != 2 or motion.shape[1] != nch:
        fail(f"motion must have shape (F, {nch}), got {motion.shape}")
    if not np.isfinite(motion).all():
        fail("motion contains NaN or inf")
    for j, off in data.end_sites.items():
        if not (isinstance(j, (int, np.integer)) and 0 <= j < nj):
            fail(f"End Site on unknown joint index {j!r}")
        off = np.asarray(off)
        if off.shape != (3,) or not np.isfinite(off).all():
            fail(f"End Site of {names[j]!r} must be 3 finite numbers, got {off!r}")
    ft = data.frame_time
    if not isinstance(ft, (int, float, np.integer, np.floating)) or not np.isfinite(ft) or ft <= 0:
        fail(f"frame time must be a positive finite number of seconds, got {ft!r}")


def fields_from_arrays(names, parents, offsets, rotations_deg, rotation_orders, root_positions,
                       frame_time, end_sites, position_joints) -> tuple:
    """BVHData fields (names .. motion) for :meth:`modi.io.bvh.BVHData.from_arrays`."""
    where = "<arrays>"
    names = [str(n) for n in names]
    nj = len(names)
    try:
        rot = np.asarray(rotations_deg, dtype=np.float64)
        offsets = np.array(offsets, dtype=np.float64)
        parents = np.asarray(parents).astype(np.int64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise BVHError(f"{where}: arrays must be numeric ({exc})") from None
    if rot.ndim != 3 or rot.shape[1:] != (nj, 3):
        raise BVHError(f"{where}: rotations_deg must be (F, {nj}, 3), got {rot.shape}")
    if offsets.shape != (nj, 3):
        raise BVHError(f"{where}: offsets must be ({nj}, 3), got {offsets.shape}")
    orders = [rotation_orders] * nj if isinstance(rotation_orders, str) else list(rotation_orders)
    orders = [str(o).upper() for o in orders]
    if len(orders) != nj or any(sorted(o) != ["X", "Y", "Z"] for o in orders):
        raise BVHError(f"{where}: rotation_orders must be permutations of 'XYZ' "
                       f"(one or {nj}), got {rotation_orders!r}")
    pos_joints = {int(p) for p in position_joints}
    if any(not 0 <= p < nj for p in pos_joints):
        raise BVHError(f"{where}: position_joints {sorted(pos_joints)} outside 0..{nj - 1}")
    nf = rot.shape[0]
    cols, channels = [], []
    for j in range(nj):
        chans: tuple[str, ...] = ()
        if j in pos_joints:
            if j == 0:
                root = np.asarray(root_positions, dtype=np.float64)
                if root.shape != (nf, 3):
                    raise BVHError(f"{where}: root_positions must be ({nf}, 3), "
                                   f"got {root.shape}")
                cols.append(root)
            else:
                cols.append(np.broadcast_to(offsets[j], (nf, 3)))
            chans += POSITION_CHANNELS
        chans += tuple(a + "rotation" for a in orders[j])
        cols.append(rot[:, j, :])
        channels.append(chans)
    motion = np.concatenate(cols, axis=1) if cols else np.zeros((nf, 0))
    sites = {int(j): np.asarray(v, dtype=np.float64).reshape(-1)
             for j, v in (end_sites or {}).items()}
    return (names, parents, offsets, channels, sites, float(frame_time),
            np.ascontiguousarray(motion))


def channel_label(channels, names, col: int) -> str:
    for name, chans in zip(names, channels):
        if col < len(chans):
            return f"{name}.{chans[col]}"
        col -= len(chans)
    return "?"


def scan_motion(lines, start, want, declared, nch, src, check_extra, last_line, labels):
    """Per-line motion reader that names the offending line; returns (want, nch)."""
    rows = []
    for i in range(start, len(lines)):
        toks = lines[i].split()
        if not toks:
            continue
        if len(rows) == want:
            if not check_extra:
                break
            raise BVHError(f"{src}:{i + 1}: more motion data than the {declared} frames "
                           "declared by 'Frames:'")
        if len(toks) != nch:
            raise BVHError(f"{src}:{i + 1}: frame {len(rows) + 1} has {len(toks)} values, "
                           f"expected {nch} (the sum of the CHANNELS counts)")
        row = []
        for k, tok in enumerate(toks):
            if NUMBER.fullmatch(tok) is None:
                raise BVHError(f"{src}:{i + 1}: non-numeric value {tok[:40]!r} in frame "
                               f"{len(rows) + 1}, column {k + 1} ({labels(k)})")
            value = float(tok)
            if not np.isfinite(value):
                raise BVHError(f"{src}:{i + 1}: non-finite value {tok[:40]!r} in frame "
                               f"{len(rows) + 1}, column {k + 1} ({labels(k)})")
            row.append(value)
        rows.append(row)
        last_line = i + 1
    if len(rows) < want:
        raise BVHError(f"{src}:{last_line}: file ends after {len(rows)} frames, but 'Frames:' "
                       f"declares {declared} (expected {declared} x {nch} values)")
    return np.array(rows, dtype=np.float64).reshape(want, nch)


def parse_motion(lines, start, declared, nch, src, max_frames, last_line, labels):
    """Motion block from line index ``start``: numpy bulk read, per-line scan on any doubt."""
    want = declared if max_frames is None else min(declared, max(int(max_frames), 0))
    check_extra = max_frames is None
    if nch == 0:
        for i in range(start, len(lines) if check_extra else start):
            if lines[i].strip():
                raise BVHError(f"{src}:{i + 1}: motion data, but the hierarchy has no channels")
        return np.zeros((want, 0))
    if want == 0:
        return scan_motion(lines, start, want, declared, nch, src, check_extra, last_line,
                            labels)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            kwargs = {} if check_extra else {"max_rows": min(want, len(lines) - start)}
            arr = np.loadtxt(lines[start:], dtype=np.float64, comments=None, ndmin=2, **kwargs)
        if arr.shape == (want, nch) and np.isfinite(arr).all():
            return arr
    except Exception:  # noqa: BLE001 - fast path only; the scan below reports the problem
        pass
    return scan_motion(lines, start, want, declared, nch, src, check_extra, last_line, labels)


def _frame_time_text(ft: float) -> str:
    text = f"{ft:.8f}"
    if abs(float(text) - ft) > 1e-12 * max(1.0, ft):
        text = f"{ft:.15f}".rstrip("0")
    return text


def format_bvh(data, precision: int = 6, where: str | None = None) -> str:
    """Return BVH text for ``data`` (a BVHData); values are written with ``precision`` decimals."""
    where = data.source if where is None else where
    if not isinstance(precision, (int, np.integer)) or not 0 <= precision <= 17:
        raise BVHError(f"{where}: precision must be an integer in 0..17, got {precision!r}")
    check_data(data, where)
    num = f"%.{precision}f"
    tiny = 0.5 * 10.0 ** -precision  # values that would print as -0.000000 print as 0.000000

    def vec(v):
        v = np.asarray(v, dtype=np.float64)
        return " ".join(num % x for x in np.where(np.abs(v) < tiny, 0.0, v).tolist())

    out = ["HIERARCHY"]
    parents = np.asarray(data.parents).tolist()
    depth = [0] * len(parents)
    open_joints: list[int] = []

    def close(j):
        ind = "\t" * depth[j]
        if j in data.end_sites:
            out.extend([f"{ind}\tEnd Site", f"{ind}\t{{",
                        f"{ind}\t\tOFFSET {vec(data.end_sites[j])}", f"{ind}\t}}"])
        out.append(f"{ind}}}")

    for j, (name, p) in enumerate(zip(data.names, parents)):
        while open_joints and open_joints[-1] != p:
            close(open_joints.pop())
        depth[j] = 0 if p < 0 else depth[p] + 1
        ind = "\t" * depth[j]
        chans = tuple(data.channels[j])
        out.append(f"{ind}{'ROOT' if p < 0 else 'JOINT'} {name}")
        out.append(f"{ind}{{")
        out.append(f"{ind}\tOFFSET {vec(data.offsets[j])}")
        out.append(f"{ind}\tCHANNELS {len(chans)}" + "".join(" " + c for c in chans))
        open_joints.append(j)
    while open_joints:
        close(open_joints.pop())

    motion = np.asarray(data.motion, dtype=np.float64)
    out += ["MOTION", f"Frames: {motion.shape[0]}",
            f"Frame Time: {_frame_time_text(float(data.frame_time))}"]
    if motion.shape[1]:
        row = " ".join([num] * motion.shape[1])
        clean = np.where(np.abs(motion) < tiny, 0.0, motion)
        out.extend(row % tuple(r) for r in clean.tolist())
    out.append("")
    return "\n".join(out)


def write_bvh(path, data, precision: int = 6) -> None:
    """Write ``data`` to ``path`` atomically (temp file in the same folder, then os.replace)."""
    path = os.fspath(path)
    where = os.fsdecode(path)
    payload = format_bvh(data, precision, where=where).encode("utf-8")
    folder = os.path.dirname(os.path.abspath(path))
    try:
        mode = os.stat(path).st_mode & 0o777
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(where) + ".", suffix=".tmp",
                                   dir=folder)
        with os.fdopen(fd, "wb") as fh:
            fh.write(payload)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
        tmp = None
    except OSError as exc:
        raise BVHError(f"{where}: cannot write: {exc.strerror or exc}") from exc
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass
