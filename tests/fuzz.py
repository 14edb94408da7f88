"""Fuzz harness for the project's file loaders (issue #23, item 3).

Mutates valid inputs of four kinds and feeds each one to the real loader, then (where the loader
accepts it) to the first thing that uses what was loaded:

* ``bvh``:   BVH text -> ``read_bvh_bytes`` / ``read_bvh`` / ``parse_bvh`` -> ``bvh_to_clip`` -> windows
* ``ckpt``:  a small exported generator (safetensors) -> ``Model.load`` + one synthesis, and
             ``read_generator_start``
* ``state``: explorer state JSON -> ``load_state`` (+ a save/load round trip of what it accepted)
* ``data``:  a prepared dataset (.npz) -> ``load_dataset`` (+ labels and normalisation of a window)
* ``enc``:   an encoder file (safetensors) -> ``load_encoder`` (with or without the generator check)
             + one inversion

Known problems outside the loaders are counted as ``known``, not as failures (today: NaN from a finite file).

The only acceptable outcomes of a case are success or the project's own clear error: a
``modi.errors.ModiError`` (what the CLI prints as one line and exit 2) whose message is one line and
names the file. Anything else is a failure, and so is a case that runs over 5 s (a hang), grows the
peak memory by more than 256 MB (an allocation sized from the file) or unpickles anything.

    python3 tests/fuzz.py --bvh 10000 --ckpt 1000 --state 1000 --data 1000 --enc 1000 --seed 0 [--json]

Case ``i`` of kind ``k`` uses ``random.Random(f"{seed}:{k}:{i}")``, so ``--only k:i`` replays one case
and ``--save DIR`` keeps the inputs of the failing ones. Exit status 1 if any case failed or hung.
"""
from __future__ import annotations

import argparse
import ast
import base64
import contextlib
import faulthandler
import io
import json
import math
import os
import pickle
import random
import re
import resource
import shutil
import signal
import struct
import sys
import tempfile
import time
import traceback
import warnings
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
if str(HERE) not in sys.path:  # run as a script: tests/ holds synth.py
    sys.path.insert(0, str(HERE))

KINDS = ("bvh", "ckpt", "state", "data", "enc")
CASE_TIMEOUT_S = 5.0
RSS_JUMP_MB = 256.0          # one case raising the peak RSS by this much allocated from a size in the file
WATCHDOG_S = 60.0            # a case stuck in C code past this dumps its traceback and ends the run
ADDRESS_SPACE_MB = 3072      # headroom of the address-space limit during a run: a larger allocation fails


class CaseTimeout(BaseException):
    """Raised by the per-case alarm (a BaseException so loaders' ``except Exception`` cannot swallow it)."""


class Unpickled(BaseException):
    """Raised when anything calls pickle.load/loads during a case."""


class KnownIssue(BaseException):
    """A probe met a problem already reported outside the files this harness guards (counted as
    'known', not as a failure); the message says which."""




# ------------------------------------------------------------------------------------ outcomes
@dataclass
class KindStats:
    cases: int = 0
    ok: int = 0
    clear: int = 0
    known: int = 0
    failures: int = 0
    hangs: int = 0
    seconds: float = 0.0
    slowest_s: float = 0.0
    slowest_case: str = ""
    max_case_rss_jump_mb: float = 0.0
    peak_rss_mb: float = 0.0
    examples: list = field(default_factory=list)   # one dict per distinct failure signature
    signatures: dict = field(default_factory=dict)  # signature -> count
    known_kinds: dict = field(default_factory=dict)  # known issue -> count
    clear_kinds: dict = field(default_factory=dict)  # "probe: ErrorType at file:line" -> [count, a message]

    def as_dict(self) -> dict:
        d = {k: getattr(self, k) for k in ("cases", "ok", "clear", "known", "failures", "hangs", "seconds",
                                            "slowest_s", "slowest_case", "max_case_rss_jump_mb", "peak_rss_mb")}
        d["seconds"] = round(d["seconds"], 2)
        d["slowest_s"] = round(d["slowest_s"], 3)
        d["failure_kinds"] = dict(self.signatures)
        d["known_kinds"] = dict(self.known_kinds)
        d["clear_kinds"] = {k: {"count": v[0], "example": v[1]} for k, v in self.clear_kinds.items()}
        d["examples"] = self.examples
        return d


def peak_rss_mb() -> float:
    kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # kilobytes on Linux
    return kb / (1024.0 * 1024.0) if sys.platform == "darwin" else kb / 1024.0


def _where(exc: BaseException) -> str:
    """file:line of the innermost traceback frame inside the project (else the innermost)."""
    frames = traceback.extract_tb(exc.__traceback__)
    inside = [f for f in frames if str(REPO) in f.filename and "/tests/" not in f.filename] or frames
    if not inside:
        return "?"
    f = inside[-1]
    return f"{os.path.relpath(f.filename, REPO)}:{f.lineno}"


def classify(exc: BaseException | None, names: list[str], strict: bool = False) -> tuple[str, str]:
    """-> (outcome, why): outcome 'ok', 'clear' or 'failure'. A clear error is a ModiError whose
    message is one line and names one of ``names`` (the file). ``strict``: any error is a failure
    (a use of something the loader accepted)."""
    from modi.errors import ModiError

    if exc is None:
        return "ok", ""
    if isinstance(exc, KnownIssue):
        return "known", str(exc)
    msg = str(exc)
    if isinstance(exc, ModiError) and not strict:
        if "\n" in msg:
            return "failure", "message is not one line"
        if names and not any(n in msg for n in names):
            return "failure", "message does not name the file"
        return "clear", ""
    return "failure", "leaked" if not strict else "use of a loaded value failed"


@contextlib.contextmanager
def no_unpickling():
    """pickle.load/loads raise Unpickled while active (np.load with allow_pickle=True and
    torch.load without weights_only both go through them)."""
    saved = pickle.load, pickle.loads

    def refuse(*args, **kwargs):
        raise Unpickled("pickle used while loading a fuzz case")

    pickle.load = pickle.loads = refuse
    try:
        yield
    finally:
        pickle.load, pickle.loads = saved


def _vm_size_mb() -> float | None:
    try:
        with open("/proc/self/status") as fh:
            return next(int(line.split()[1]) / 1024 for line in fh if line.startswith("VmSize:"))
    except (OSError, StopIteration, ValueError):
        return None


@contextlib.contextmanager
def address_space_cap(headroom_mb: float):
    """Lower the soft RLIMIT_AS to the current size + ``headroom_mb`` (Linux), so that an allocation
    sized from a file fails with MemoryError (a failure of its case) instead of exhausting the machine.
    Yields the cap in MB (None where it cannot be set)."""
    now = _vm_size_mb()
    if now is None:
        yield None
        return
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    cap = int((now + headroom_mb) * 1024 * 1024)
    if hard != resource.RLIM_INFINITY:
        cap = min(cap, hard)
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    try:
        yield round(cap / 1024 / 1024)
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


@contextlib.contextmanager
def alarm(seconds: float):
    """SIGALRM after ``seconds`` raises CaseTimeout (main thread only; elsewhere only timed)."""
    usable = hasattr(signal, "setitimer") and _main_thread()
    if usable:
        def on_alarm(signum, frame):
            raise CaseTimeout(f"case ran over {seconds:g} s")

        old = signal.signal(signal.SIGALRM, on_alarm)
        signal.setitimer(signal.ITIMER_REAL, seconds)
    faulthandler.dump_traceback_later(WATCHDOG_S, exit=True)
    try:
        yield
    finally:
        faulthandler.cancel_dump_traceback_later()
        if usable:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, old)


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


@dataclass
class Probe:
    """One loader call (or a chain) of a case. ``strict``: it uses an accepted value, so any error fails."""

    name: str
    fn: object
    strict: bool = False


def run_case(probes: list[Probe], names: list[str], stats: KindStats, label: str, payload: bytes | None,
             save_dir: Path | None, kind: str, index, timeout: float = CASE_TIMEOUT_S) -> str:
    """Run the probes of one case under the alarm; update ``stats``; -> the case's outcome."""
    rss0 = peak_rss_mb()
    t0 = time.perf_counter()
    results: list[tuple[str, str, BaseException | None, str]] = []  # (probe, outcome, exc, why)
    hung = False
    with no_unpickling(), alarm(timeout):
        try:
            for probe in probes:
                try:
                    probe.fn()
                    results.append((probe.name, "ok", None, ""))
                except (CaseTimeout, KeyboardInterrupt):
                    raise
                except BaseException as exc:  # noqa: BLE001 - the harness judges every outcome
                    outcome, why = classify(exc, names, probe.strict)
                    results.append((probe.name, outcome, exc, why))
                    if isinstance(exc, (RecursionError, MemoryError, Unpickled)):
                        break
        except CaseTimeout as exc:
            hung = True
            results.append(("timeout", "hang", exc, f"over {timeout:g} s"))
    elapsed = time.perf_counter() - t0
    jump = peak_rss_mb() - rss0
    stats.cases += 1
    stats.seconds += elapsed
    if elapsed > stats.slowest_s:
        stats.slowest_s, stats.slowest_case = elapsed, f"{kind}:{index} [{label[:60]}]"
    stats.max_case_rss_jump_mb = round(max(stats.max_case_rss_jump_mb, jump), 1)
    if not hung and elapsed > timeout:
        hung = True
        results.append(("timing", "hang", None, f"took {elapsed:.1f} s"))
    if jump > RSS_JUMP_MB:
        results.append(("memory", "failure", None, f"peak RSS grew {jump:.0f} MB in one case"))
    outcomes = [r[1] for r in results]
    if hung:
        stats.hangs += 1
        outcome = "hang"
    elif "failure" in outcomes:
        stats.failures += 1
        outcome = "failure"
    elif "known" in outcomes:
        stats.known += 1
        outcome = "known"
        why = next(r[3] for r in results if r[1] == "known")
        why = re.sub(r"\d[\d.e+-]*", "N", why)
        if why not in stats.known_kinds:
            stats.examples.append({"case": f"{kind}:{index}", "mutation": label, "probe": "known", "why": why,
                                   "error": "KnownIssue", "message": next(r[3] for r in results if r[1] == "known")})
        stats.known_kinds[why] = stats.known_kinds.get(why, 0) + 1
    elif "clear" in outcomes:
        stats.clear += 1
        outcome = "clear"
        probe, _, exc, _ = next(r for r in results if r[1] == "clear")
        entry = stats.clear_kinds.setdefault(f"{probe}: {type(exc).__name__} at {_where(exc)}", [0, str(exc)[:300]])
        entry[0] += 1
    else:
        stats.ok += 1
        outcome = "ok"
    if outcome in ("hang", "failure"):
        for probe, out, exc, why in results:
            if out not in ("hang", "failure"):
                continue
            etype = type(exc).__name__ if exc is not None else why
            sig = f"{probe}: {etype} at {_where(exc) if exc is not None else '-'} ({why})"
            stats.signatures[sig] = stats.signatures.get(sig, 0) + 1
            if stats.signatures[sig] == 1 and len(stats.examples) < 50:
                stats.examples.append({"case": f"{kind}:{index}", "mutation": label, "probe": probe,
                                       "why": why, "error": etype,
                                       "message": (str(exc) if exc is not None else "")[:300]})
        if save_dir is not None and payload is not None:
            save_dir.mkdir(parents=True, exist_ok=True)
            (save_dir / f"{kind}-{index}.bin").write_bytes(payload)
    return outcome


# ------------------------------------------------------------------------------------ byte mutations
INTERESTING_BYTES = b"{}[]\n\r\t :,.-+eE0123456789\"\\\x00\x7f\x80\xff"


def mutate_bytes(rng: random.Random, data: bytes, tokens: list[bytes]) -> tuple[bytes, str]:
    """One generic byte-level edit."""
    b = bytearray(data)
    n = len(b)
    op = rng.choice(["flip", "set", "truncate", "delete", "insert", "dup_span", "zero_span"])
    if n == 0:
        op = "insert"
    i = rng.randrange(n) if n else 0
    if op == "flip":
        for _ in range(rng.randint(1, 8)):
            j = rng.randrange(n)
            b[j] ^= 1 << rng.randrange(8)
    elif op == "set":
        for _ in range(rng.randint(1, 4)):
            b[rng.randrange(n)] = rng.choice(INTERESTING_BYTES)
    elif op == "truncate":
        del b[i:]
    elif op == "delete":
        del b[i:i + rng.choice([1, 2, 8, 64, 1024])]
    elif op == "insert":
        b[i:i] = rng.choice(tokens)
    elif op == "dup_span":
        k = rng.choice([1, 16, 256, 4096])
        b[i:i] = b[i:i + k] * rng.choice([1, 2, 50])
    else:
        k = rng.choice([1, 8, 64, 512])
        b[i:i + k] = bytes(len(b[i:i + k]))
    return bytes(b), op


# ------------------------------------------------------------------------------------ JSON mutations
DEEP_MARK = "@@deep{}@@"
HUGE_DIGITS = "9" * 5000   # over Python's int_max_str_digits (4300)


def _odd_value(rng: random.Random):
    return rng.choice([
        None, True, False, 0, -1, 1, 3, 2 ** 31, 2 ** 63, 2 ** 64 + 1, -(2 ** 63), 10 ** 30, 10 ** 400,
        1e308, -1e308, float("nan"), float("inf"), float("-inf"), 0.5, -0.0, 1e-320,
        "", "x", "nan", "1", "A" * rng.choice([1000, 1_000_000]), "\u0000", "\ud800", "é" * 100,
        [], {}, [1, 2], [[[]]], {"a": 1}, [None] * 5, list(range(100)),
        DEEP_MARK.format(rng.choice([50, 1000, 100_000])), "@@hugeint@@",
    ])


def _paths(obj, prefix=(), out=None, limit=4000):
    out = [] if out is None else out
    if len(out) >= limit:
        return out
    out.append(prefix)
    if isinstance(obj, dict):
        for k, v in obj.items():
            _paths(v, prefix + (k,), out, limit)
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            _paths(v, prefix + (i,), out, limit)
    return out


def _get(obj, path):
    for p in path:
        obj = obj[p]
    return obj


def _perturb_number(rng: random.Random, v):
    if isinstance(v, bool):
        return not v if rng.random() < 0.5 else int(v)
    ops = [lambda x: -x, lambda x: x + 1, lambda x: x - 1, lambda x: x * 10 ** rng.choice([3, 10, 300]),
           lambda x: float(x) + 0.5, lambda x: str(x), lambda x: [x]]
    if isinstance(v, float) and math.isfinite(v):
        ops.append(lambda x: int(x))
    if isinstance(v, int):
        ops.append(lambda x: float(x))
    try:
        return rng.choice(ops)(v)
    except (OverflowError, ValueError):
        return float("inf")


def _perturb_string(rng: random.Random, s: str):
    op = rng.randrange(8)
    if op == 0:
        return s[:rng.randrange(len(s) + 1)]
    if op == 1:
        return s + rng.choice(["!", "=", "==", "A", "\n", "\x00", "é", " "])
    if op == 2 and s:
        i = rng.randrange(len(s))
        return s[:i] + rng.choice("!*-_ =\n\x00é") + s[i + 1:]
    if op == 3:
        return s.upper() if rng.random() < 0.5 else s * rng.choice([2, 1000])
    if op == 4:
        return s.replace("A", "-").replace("/", "_")   # url-safe base64 alphabet
    if op == 5:
        return s[: len(s) // 2] + "\n" + s[len(s) // 2:]
    if op == 6:
        return base64.b64encode(bytes(rng.randrange(256) for _ in range(rng.choice([1, 3, 5, 8, 128])))).decode()
    return rng.choice(["", "x", "0", "null", "[]", "{}", "true"])


def mutate_json(rng: random.Random, obj, n_ops: int = 1) -> tuple[object, str]:
    """Structured edits of a JSON-able tree (a deep copy): delete keys, type swaps, odd values,
    number/string perturbations, extra keys, list length changes. -> (tree, description)."""
    obj = json.loads(json.dumps(obj))
    ops = []
    for _ in range(n_ops):
        paths = _paths(obj)
        path = rng.choice(paths)
        op = rng.choice(["delete", "swap", "swap", "perturb", "perturb", "extra", "list"])
        if not path:
            op = rng.choice(["swap", "extra"])
        ops.append(f"{op}@{'.'.join(map(str, path)) or '<root>'}")
        if op == "delete":
            parent = _get(obj, path[:-1])
            del parent[path[-1]]
        elif op == "swap" or op == "perturb":
            v = _get(obj, path)
            if op == "perturb" and isinstance(v, (int, float)):
                new = _perturb_number(rng, v)
            elif op == "perturb" and isinstance(v, str):
                new = _perturb_string(rng, v)
            else:
                new = _odd_value(rng)
            if path:
                _get(obj, path[:-1])[path[-1]] = new
            else:
                obj = new
        elif op == "extra":
            v = _get(obj, path)
            if isinstance(v, dict):
                v[rng.choice(["extra", "", "version", "w", "x" * 100])] = _odd_value(rng)
            elif isinstance(v, list):
                v.append(_odd_value(rng))
            elif path:
                _get(obj, path[:-1])[path[-1]] = {"value": v}
        else:  # list length
            v = _get(obj, path)
            if isinstance(v, list) and v:
                if rng.random() < 0.5:
                    del v[rng.randrange(len(v)):]
                else:
                    v.extend(v[:1] * rng.choice([1, 10, 1000]))
            elif path:
                _get(obj, path[:-1])[path[-1]] = [v]
    return obj, " ".join(ops)


def dump_json(obj, indent=None) -> str:
    """json.dumps with NaN/Infinity tokens, deep-nesting and huge-integer markers expanded."""
    text = json.dumps(obj, indent=indent, allow_nan=True)
    if "@@" in text:
        text = re.sub(r'"@@deep(\d+)@@"', lambda m: "[" * int(m.group(1)) + "]" * int(m.group(1)), text)
        text = text.replace('"@@hugeint@@"', HUGE_DIGITS)
    return text


JSON_TOKENS = [b"{", b"}", b"[", b"]", b",", b":", b'"', b"NaN", b"Infinity", b"-Infinity", b"1e999",
               HUGE_DIGITS.encode(), b"[" * 100_000, b"\xff\xfe", b"\xc3", b"\xed\xa0\x80", b"\xef\xbb\xbf",
               b"null", b"true", b"\\u0000", b"\\ud800", b'"x":1,', b"\x00"]


# ------------------------------------------------------------------------------------ BVH
BVH_NUMBERS = ["1e308", "-1e308", "1e309", "-1e400", "1e-320", "9" * 400, "1" + "0" * 5000, "nan", "NaN",
               "inf", "-Infinity", "0x1p3", "1_0", "\u0663", "1e", ".", "-", "+.e5", "0" * 30 + "1", "--1",
               "1.2.3", "\uff11", "1e+308", "4.9e-324"]
BVH_FRAMES = ["0", "1", "-1", "2", "999999999", "1" * 15, "1" * 16, "18446744073709551616", "1.5", "",
              "abc", "+5", "1 2", "1e3", "0x10", "00000000000000000003", "-0", "\u0663"]
BVH_FRAME_TIMES = ["0", "-0.033", "nan", "inf", "1e-300", "1e300", "1000", "10", "1", "0.001", "5e-324",
                   "1e-9", "0.0333333", "", "x", "0.5", "3600", "1e6"]
BVH_TOKENS = [b"{", b"}", b"\n", b"JOINT x\n{\n", b"End Site", b" 1e999", b"CHANNELS 9", b"MOTION\n",
              b"Frames: 9\n", b"ROOT r\n{\n", b"nan", b"-inf", b"\xef\xbb\xbf", b"\x00", b"\x01", b"\xff",
              b"\xc3", b"\xed\xa0\x80", b"\xc0\xaf", b"\r", b"\r\n", b"OFFSET", b"HIERARCHY\n"]
CHANNEL_NAMES = ["Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation"]


def _replace_random_match(rng, text: str, pattern: str, make) -> str:
    matches = list(re.finditer(pattern, text))
    if not matches:
        return text
    m = rng.choice(matches)
    return text[:m.start()] + make(m) + text[m.end():]


def _deep_block(depth: int, channels: bool) -> str:
    ch = "CHANNELS 3 Zrotation Xrotation Yrotation\n" if channels else "CHANNELS 0\n"
    return "".join(f"JOINT deep{i}\n{{\nOFFSET 0 1 0\n{ch}" for i in range(depth)) + "}\n" * depth


def mutate_bvh_text(rng: random.Random, text: str) -> tuple[str, str]:
    """One BVH-aware text edit."""
    op = rng.choice(["dup_line", "remove_line", "swap_lines", "number", "number", "frames", "frame_time",
                     "channels", "channel_names", "deep", "many_joints", "rename", "keyword_case",
                     "offset", "motion_row", "motion_rows", "trailing", "long_line", "end_site", "braces",
                     "crlf", "whitespace"])
    lines = text.split("\n")
    n = len(lines)
    if op == "dup_line":
        i = rng.randrange(n)
        lines[i:i] = [lines[i]] * rng.choice([1, 1, 2, 100])
    elif op == "remove_line":
        del lines[rng.randrange(n)]
    elif op == "swap_lines":
        i, j = rng.randrange(n), rng.randrange(n)
        lines[i], lines[j] = lines[j], lines[i]
    elif op == "number":
        return _replace_random_match(rng, text, r"-?\d+\.\d+", lambda m: rng.choice(BVH_NUMBERS)), op
    elif op == "frames":
        return re.sub(r"Frames:.*", "Frames: " + rng.choice(BVH_FRAMES), text, count=1), op
    elif op == "frame_time":
        return re.sub(r"Frame Time:.*", "Frame Time: " + rng.choice(BVH_FRAME_TIMES), text, count=1), op
    elif op == "channels":
        count = rng.choice(["0", "1", "2", "4", "5", "6", "7", "999", "-1", "1e3", "3.0", "", "x", "0003"])
        return _replace_random_match(rng, text, r"CHANNELS \d+", lambda m: "CHANNELS " + count), op
    elif op == "channel_names":
        def names(m):
            k = int(m.group(1))
            pick = rng.choice(["shuffle", "dup", "unknown", "lower", "drop", "add"])
            chans = m.group(2).split()
            if pick == "shuffle":
                rng.shuffle(chans)
            elif pick == "dup" and chans:
                chans[-1] = chans[0]
            elif pick == "unknown" and chans:
                chans[rng.randrange(len(chans))] = rng.choice(["Wrotation", "Xpos", "rotation", "X", "{"])
            elif pick == "lower":
                chans = [c.lower() for c in chans]
            elif pick == "drop" and chans:
                chans.pop()
            else:
                chans.append(rng.choice(CHANNEL_NAMES))
            return f"CHANNELS {k} " + " ".join(chans)
        return _replace_random_match(rng, text, r"CHANNELS (\d+) ([A-Za-z ]+)", names), op
    elif op == "deep":
        depth = rng.choice([5, 50, 500, 999, 1000, 1001, 3000])
        block = _deep_block(depth, channels=rng.random() < 0.2)
        i = next((k for k, line in enumerate(lines) if line.strip().startswith("End Site")), 3)
        lines.insert(i, block)
    elif op == "many_joints":
        count = rng.choice([50, 1000, 10_001])
        body = "".join(f"JOINT extra{k}\n{{\nOFFSET 0 0 0\nCHANNELS 0\n}}\n" for k in range(count))
        i = next((k for k, line in enumerate(lines) if line.strip().startswith("End Site")), 3)
        lines.insert(i, body)
    elif op == "rename":
        def rename(m):
            return m.group(1) + rng.choice(["Hips", "Spine", "", "a b", "x" * 100_000, "Foot_L", "{", "é", "\t"])
        return _replace_random_match(rng, text, r"((?:JOINT|ROOT) )\S+", rename), op
    elif op == "keyword_case":
        kw = rng.choice(["HIERARCHY", "ROOT", "JOINT", "OFFSET", "CHANNELS", "MOTION", "End Site", "Frames",
                         "Frame Time"])
        return text.replace(kw, rng.choice([kw.lower(), kw.upper(), kw + "x", kw[:-1]]), rng.choice([1, -1])), op
    elif op == "offset":
        def offset(m):
            vals = m.group(1).split()
            pick = rng.randrange(4)
            if pick == 0:
                vals = vals[:2]
            elif pick == 1:
                vals = vals + ["1.0"]
            elif pick == 2:
                vals = [rng.choice(BVH_NUMBERS)] + vals[1:]
            else:
                vals = ["1e300", "1e300", "1e300"]
            return "OFFSET " + " ".join(vals)
        return _replace_random_match(rng, text, r"OFFSET ([^\n]*)", offset), op
    elif op in ("motion_row", "motion_rows"):
        start = next((k for k, line in enumerate(lines) if line.startswith("Frame Time")), n - 2) + 1
        if start >= n - 1:
            return text + "\n0 0 0", op
        i = rng.randrange(start, n)
        vals = lines[i].split()
        pick = rng.randrange(6)
        if op == "motion_rows":
            del lines[start + rng.randrange(max(1, n - start)):]
        elif pick == 0 and vals:
            lines[i] = " ".join(vals[:-1])
        elif pick == 1:
            lines[i] = " ".join(vals + ["0.0"])
        elif pick == 2 and vals:
            vals[rng.randrange(len(vals))] = rng.choice(BVH_NUMBERS)
            lines[i] = " ".join(vals)
        elif pick == 3:
            lines[i] = " ".join(vals * 1000)
        elif pick == 4:
            lines[i:i] = [lines[i]] * 1000
        else:
            lines[i] = lines[i].replace(" ", "\t") + " \t "
    elif op == "trailing":
        lines.append(rng.choice(["", "garbage", "MOTION", "}", "0 " * 10, "\x00", "HIERARCHY"]))
    elif op == "long_line":
        i = rng.randrange(n)
        lines[i] = lines[i] + " " + rng.choice(["x", "1.0", "{"]) * rng.choice([10_000, 1_000_000])
    elif op == "end_site":
        return _replace_random_match(rng, text, r"End Site", lambda m: rng.choice(
            ["End", "End Site Site", "End Site\n{\nCHANNELS 1 Xrotation", "JOINT end", "End Site\n{\n}"])), op
    elif op == "braces":
        ch = rng.choice(["{", "}"])
        return _replace_random_match(rng, text, r"[{}]", lambda m: rng.choice(["", ch * 2, ch * 50_000, "{}"])), op
    elif op == "crlf":
        return text.replace("\n", rng.choice(["\r\n", "\r", "\n\n", "\x0b", "\x0c", "\u2028"])), op
    else:
        return re.sub(r"[ \t]+", rng.choice(["\t", "  ", " \t ", "\u00a0", "\u3000"]), text), op
    return "\n".join(lines), op


def mutate_bvh(rng: random.Random, seeds: list[str]) -> tuple[bytes, str]:
    text = rng.choice(seeds)
    labels = []
    for _ in range(rng.choice([1, 1, 1, 2, 3])):
        text, op = mutate_bvh_text(rng, text)
        labels.append(op)
    enc = rng.random()
    if enc < 0.05:
        data = ("\ufeff" + text).encode("utf-16")  # valid UTF-16 with BOM
        labels.append("utf16")
    elif enc < 0.07:
        data = text.encode("utf-16-le")  # no BOM: NUL bytes
        labels.append("utf16-nobom")
    elif enc < 0.09:
        data = text.encode("latin-1", "replace")
        labels.append("latin1")
    else:
        data = text.encode("utf-8", "surrogatepass")
    for _ in range(rng.choice([0, 0, 1, 2])):
        data, op = mutate_bytes(rng, data, BVH_TOKENS)
        labels.append("bytes:" + op)
    return data, " ".join(labels)


# ------------------------------------------------------------------------------------ safetensors
def split_safetensors(blob: bytes) -> tuple[dict, bytes]:
    (n,) = struct.unpack("<Q", blob[:8])
    return json.loads(blob[8:8 + n]), blob[8 + n:]


def join_safetensors(header: dict | str | bytes, data: bytes, pad: bool = True) -> bytes:
    raw = header if isinstance(header, bytes) else (header if isinstance(header, str) else json.dumps(header))
    raw = raw.encode("utf-8", "surrogatepass") if isinstance(raw, str) else raw
    if pad:
        raw += b" " * (-len(raw) % 8)
    return struct.pack("<Q", len(raw)) + raw + data


ST_DTYPES = {"F16": np.float16, "F32": np.float32, "F64": np.float64, "I8": np.int8, "U8": np.uint8,
             "I16": np.int16, "I32": np.int32, "I64": np.int64, "BOOL": np.bool_}


def _resave(tensors: dict[str, np.ndarray], metadata: dict) -> bytes:
    from safetensors.numpy import save

    return save({k: np.ascontiguousarray(v) for k, v in tensors.items()}, metadata=metadata)


def mutate_ckpt(rng: random.Random, seeds: list[bytes]) -> tuple[bytes, str]:
    from safetensors.numpy import load

    blob = rng.choice(seeds)
    header, data = split_safetensors(blob)
    metadata = dict(header.get("__metadata__", {}))
    tensor_keys = [k for k in header if k != "__metadata__"]
    op = rng.choice(["bytes", "bytes", "header_len", "header_text", "dtype_raw", "shape_raw", "offsets_raw",
                     "drop_raw", "dtype", "shape", "missing", "extra", "format", "meta_text", "meta_json",
                     "meta_json", "meta_json", "metadata_type", "garbage", "nonfinite"])
    if op == "bytes":
        out = blob
        for _ in range(rng.choice([1, 1, 2, 4])):
            out, sub = mutate_bytes(rng, out, JSON_TOKENS)
        return out, f"bytes:{sub}"
    if op == "header_len":
        n = struct.unpack("<Q", blob[:8])[0]
        value = rng.choice([0, 1, 7, n - 1, n + 1, n + 8, len(blob), len(blob) - 8, 2 ** 32, 2 ** 63,
                            2 ** 64 - 1, 100_000_001, 99_999_999, rng.randrange(2 ** 64)])
        return struct.pack("<Q", value % 2 ** 64) + blob[8:], f"header_len={value}"
    if op == "header_text":
        raw = json.dumps(header)
        choice = rng.randrange(5)
        if choice == 0:
            raw = rng.choice(["{}", "[]", "null", "1", '"x"', "{" * 100_000, "[" * 5000 + "]" * 5000])
        elif choice == 1:
            i = rng.randrange(len(raw))
            raw = raw[:i] + rng.choice('{}[]":,x\\') + raw[i + 1:]
        elif choice == 2:
            raw = raw[:rng.randrange(len(raw))]
        elif choice == 3:
            raw = raw.replace('"', "'", 1)
        else:
            return join_safetensors(json.dumps(header).encode() + b"\xff\xc3", data), "header_text:non_utf8"
        return join_safetensors(raw, data), f"header_text:{choice}"
    if op in ("dtype_raw", "shape_raw", "offsets_raw", "drop_raw"):
        h = json.loads(json.dumps(header))
        k = rng.choice(tensor_keys)
        if op == "dtype_raw":
            h[k]["dtype"] = rng.choice(["F16", "F32", "F64", "BF16", "I8", "U8", "I64", "BOOL", "F8_E4M3",
                                        "F8_E5M2", "C64", "XYZ", "", 3, None])
        elif op == "shape_raw":
            shape = list(h[k]["shape"])
            h[k]["shape"] = rng.choice([shape[::-1], shape + [1], shape[:-1], [0], [], [2 ** 62, 2 ** 62],
                                        [-1], [2 ** 64], [1] * 1000, ["a"], [10 ** 12]])
        elif op == "offsets_raw":
            a, b = h[k]["data_offsets"]
            h[k]["data_offsets"] = rng.choice([[b, a], [a, b + 1], [a - 1, b], [0, 2 ** 63], [a, 2 ** 64 - 1],
                                               [-1, b], [a], [a, b, 0], [0, 0]])
        else:
            del h[k]
        return join_safetensors(h, data), f"{op}:{k}"
    if op == "garbage":
        return rng.choice([b"", b"\0" * 8, b"\0" * 7, blob[:8], os.urandom(rng.choice([8, 100, 5000])),
                           b"PK\x03\x04" + os.urandom(100), pickle.dumps({"a": 1})]), "garbage"
    # the rest rewrite a valid file whose content is wrong
    tensors = dict(load(blob))
    if op == "dtype":
        k = rng.choice(tensor_keys)
        tensors[k] = tensors[k].astype(rng.choice(list(ST_DTYPES.values())))
    elif op == "nonfinite":  # a weight with NaN / Inf in it (a diverged run): refused at load
        k = rng.choice([kk for kk in tensor_keys if tensors[kk].dtype.kind == "f" and tensors[kk].size])
        t = tensors[k].copy()
        bad = rng.choice([np.nan, np.inf, -np.inf])
        if rng.random() < 0.5:
            t.reshape(-1)[rng.randrange(t.size)] = bad
        else:
            t[...] = bad
        tensors[k] = t
        k = f"{k}={bad}"
    elif op == "shape":
        k = rng.choice(tensor_keys)
        t = tensors[k]
        tensors[k] = rng.choice([t.reshape(-1), t[..., :1], t[:0], np.concatenate([t.reshape(-1)] * 2),
                                 t.reshape(1, *t.shape), np.zeros((), t.dtype)])
    elif op == "missing":
        k = rng.choice(tensor_keys + ["w_avg"] * 3)
        tensors.pop(k, None)
        if rng.random() < 0.2:
            tensors = {kk: v for kk, v in tensors.items() if not kk.startswith("g_ema.")}
    elif op == "extra":
        k = rng.choice(["g_ema.extra", "enc.weight", "w_avg2", "g_ema.", "", "d.x"])
        tensors[k] = np.zeros(rng.choice([(1,), (3, 3), (0,)]), np.float32)
        k = "+" + k
    elif op == "format":
        k = rng.choice(["drop", "other", "empty"])
        if k == "drop":
            metadata.pop("format", None)
        else:
            metadata["format"] = "modi-checkpoint/2" if k == "other" else ""
    elif op == "meta_text":
        text = metadata.get("meta", "")
        k = rng.randrange(4)
        if k == 0:
            metadata["meta"] = text[:rng.randrange(len(text) + 1)]
        elif k == 1 and text:
            i = rng.randrange(len(text))
            metadata["meta"] = text[:i] + rng.choice('{}[]":,x\\') + text[i + 1:]
        elif k == 2:
            metadata["meta"] = rng.choice(["", "null", "[]", "1", "NaN", "[" * 100_000, "{" * 10_000,
                                           HUGE_DIGITS, '"x"'])
        else:
            metadata.pop("meta", None)
        k = f"meta_text:{k}"
    elif op == "meta_json":
        meta = json.loads(metadata["meta"])
        meta, k = mutate_json(rng, meta, rng.choice([1, 1, 2]))
        metadata["meta"] = dump_json(meta)
    else:  # metadata_type: a non-string metadata value (written by hand, not by safetensors)
        h = json.loads(json.dumps(header))
        h["__metadata__"]["meta"] = rng.choice([1, None, [], {"a": "b"}])
        return join_safetensors(h, data), op
    return _resave(tensors, metadata), f"{op}:{k}"


# ------------------------------------------------------------------------------------ explorer state
def state_seeds() -> list[dict]:
    from explorer.state import ExplorerState, Imported, Latent, encode_w

    base = ExplorerState()
    seeds = [base.to_dict()]
    s = ExplorerState()
    s.latent = Latent(seed=None, w=encode_w(np.linspace(-1, 1, 32)), label="w")
    s.interp.a, s.interp.b = Latent(seed=3), Latent(seed=None, w=encode_w(np.ones(32 * 14)))
    s.camera = {"target": [0.0, 1.0, 0.0], "yaw": 0.3, "pitch": 0.2, "distance": 4.0}
    s.imported = Imported(path="/clips/walk.bvh", window_start=16, w=encode_w(np.zeros(32 * 14)),
                          method="encoder", label="walk")
    s.edit.steps = {"speed": 1.5, "arms": -0.5}
    s.edit.slots = [0, 5]
    s.edit.selected = "speed"
    s.map.selected, s.map.cluster = 7, 2
    s.view = "interp"
    seeds.append(s.to_dict())
    old = base.to_dict()
    old["version"] = 1
    del old["imported"], old["edit"]
    seeds.append(old)
    return seeds


def mutate_state(rng: random.Random, seeds: list[dict]) -> tuple[bytes, str]:
    obj = rng.choice(seeds)
    r = rng.random()
    if r < 0.7:
        obj, label = mutate_json(rng, obj, rng.choice([1, 1, 1, 2, 3]))
        text = dump_json(obj, indent=rng.choice([None, 1]))
    elif r < 0.8:  # W base64 damage
        obj = json.loads(json.dumps(obj))
        targets = [("latent",), ("interp", "a"), ("interp", "b"), ("imported",)]
        where = rng.choice(targets)
        node = obj
        for p in where:
            node = node.get(p) if isinstance(node, dict) else None
            if node is None:
                break
        if not isinstance(node, dict):
            node = obj["latent"]
        w = node.get("w") or base64.b64encode(np.ones(32, "<f4").tobytes()).decode()
        node["w"] = rng.choice([
            _perturb_string(rng, w), w[:-1], w[:-4], w + "A", w + "====", "!!!!", "", " " + w, w.replace("A", "\n"),
            base64.b64encode(np.full(32, np.nan, "<f4").tobytes()).decode(),
            base64.b64encode(np.full(32, np.inf, "<f4").tobytes()).decode(),
            base64.b64encode(b"\x00\x00\x80").decode(), "AAAA" * 3_000_000, "é", "\ud800",
        ])
        label = f"base64@{'.'.join(where)}"
        text = dump_json(obj)
    else:
        text = dump_json(obj)
        label = "text"
    data = text.encode("utf-8", "surrogatepass")
    if r >= 0.8 or rng.random() < 0.15:
        for _ in range(rng.choice([1, 1, 2])):
            data, op = mutate_bytes(rng, data, JSON_TOKENS)
            label += f" bytes:{op}"
    return data, label


# ------------------------------------------------------------------------------------ datasets
def _npz_members(blob: bytes) -> dict[str, bytes]:
    with zipfile.ZipFile(io.BytesIO(blob)) as zf:
        return {i.filename: zf.read(i) for i in zf.infolist()}


def _zip(members: dict[str, bytes], compress: bool = False) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED) as zf:
        for name, raw in members.items():
            zf.writestr(name, raw)
    return buf.getvalue()


def _npy(arr: np.ndarray, allow_pickle: bool = False) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=allow_pickle)
    return buf.getvalue()


def mutate_data(rng: random.Random, seeds: list[bytes]) -> tuple[bytes, str]:
    blob = rng.choice(seeds)
    op = rng.choice(["bytes", "bytes", "truncate", "npy_header", "npy_header", "dtype", "shape", "missing",
                     "extra", "object", "object", "meta_json", "meta_json", "meta_type", "values",
                     "compressed", "not_npz"])
    if op == "bytes":
        out = blob
        for _ in range(rng.choice([1, 1, 2, 8])):
            out, sub = mutate_bytes(rng, out, [b"PK\x03\x04", b"PK\x05\x06", b"\x93NUMPY", b"\xff" * 8])
        return out, f"bytes:{sub}"
    if op == "truncate":
        cut = rng.choice([rng.randrange(len(blob)), len(blob) - 22, len(blob) - rng.randrange(1, 200), 4, 30])
        return blob[:max(0, cut)], f"truncate@{cut}"
    if op == "not_npz":
        arr = np.zeros((2, 3), np.float32)
        return rng.choice([_npy(arr), _npy(np.array([{}], dtype=object), allow_pickle=True), b"",
                           pickle.dumps({"train": 1}), b"PK\x05\x06" + bytes(18), os.urandom(300)]), op
    members = _npz_members(blob)
    names = sorted(members)
    name = rng.choice(names)
    key = name[:-4]
    arrays = {m[:-4]: np.load(io.BytesIO(members[m]), allow_pickle=False) for m in names}
    if op == "npy_header":
        raw = members[name]
        hlen = 10 + struct.unpack("<H", raw[8:10])[0]
        head = raw[:hlen].decode("latin-1")
        sub = rng.randrange(4)
        if sub == 0:
            shape = rng.choice(["(1000000000000,)", "(99999999999, 99999999999)", "(-1,)", "(2**40,)",
                                "(" + ", ".join(["1"] * 40) + ")", "(0,)", "()", "(3.5,)", "('a',)",
                                "(100000, 100000, 100000)"])
            head = re.sub(r"'shape': \([^)]*\)", "'shape': " + shape, head)
        elif sub == 1:
            head = re.sub(r"'descr': '[^']*'", "'descr': " + rng.choice(
                ["'|O'", "'<f8'", "'<i2'", "'x'", "'<U1000000000'", "'|V0'", "'<f4'", "[('a', '<f4')]", "None",
                 "'<c16'", "'|S0'"]), head)
        elif sub == 2:
            head = head.replace("False", "True") if rng.random() < 0.5 else head.replace("'fortran_order'", "'x'")
        else:
            head = head[:rng.randrange(10, len(head))].ljust(hlen - 1) + "\n"
        new_head = head.encode("latin-1")
        if sub != 3:  # keep the length field right unless it is the point
            body = new_head[10:]
            new_head = raw[:8] + struct.pack("<H", len(body)) + body
        members[name] = new_head + raw[hlen:]
        return _zip(members), f"npy_header:{key}:{sub}"
    if op == "dtype":
        try:
            arrays[key] = arrays[key].astype(rng.choice([np.float64, np.float16, np.int32, np.int64, np.bool_,
                                                         np.complex64, np.uint8, "U5", "S5"]))
        except (ValueError, TypeError):  # e.g. text that is no number
            arrays[key] = np.zeros(arrays[key].shape, np.float16)
    elif op == "shape":
        a = arrays[key]
        arrays[key] = rng.choice([lambda: a.reshape(-1), lambda: a.reshape(-1)[:0], lambda: a[None],
                                  lambda: np.zeros(()), lambda: np.zeros((2, 2)), lambda: a[..., :1] if a.ndim else a[None],
                                  lambda: np.swapaxes(a, 0, -1) if a.ndim > 1 else a[None, None]])()
    elif op == "missing":
        del arrays[key]
    elif op == "extra":
        arrays[rng.choice(["extra", "train2", "meta2"])] = np.zeros(3)
    elif op == "object":
        members[name] = _npy(rng.choice([np.array([{"a": 1}], dtype=object), np.array(["x", None], dtype=object),
                                         np.array(None, dtype=object)]), allow_pickle=True)
        return _zip(members), f"object:{key}"
    elif op == "meta_json":
        meta = json.loads(str(arrays["meta"]))
        meta, sub = mutate_json(rng, meta, rng.choice([1, 1, 2]))
        arrays["meta"] = np.array(dump_json(meta))
        key = sub
    elif op == "meta_type":
        arrays["meta"] = rng.choice([np.array(1.5), np.array(["{}", "{}"]), np.array(b"{}"), np.array("[]"),
                                     np.array("null"), np.array("[" * 100_000), np.array(HUGE_DIGITS),
                                     np.array("{" + str(arrays["meta"])[1:-1])])
    elif op == "values":
        target = rng.choice(["train", "test", "train_clip", "test_clip", "clip_content", "clip_style"])
        a = arrays[target].copy()
        if a.size:
            flat = a.reshape(-1)
            flat[rng.randrange(flat.size)] = rng.choice([-1, 10 ** 6, -(10 ** 6), 0, 2 ** 31 - 1]) \
                if np.issubdtype(a.dtype, np.integer) else rng.choice([np.nan, np.inf, 1e38, -1e38])
        arrays[target] = a
        key = target
    members = {f"{k}.npy": _npy(v) for k, v in arrays.items()}
    return _zip(members, compress=(op == "compressed")), f"{op}:{key}"


# ------------------------------------------------------------------------------------ setup
@dataclass
class Fixtures:
    work: Path
    bvh_seeds: list
    skeleton: object
    ckpt_seeds: list
    state_seeds: list
    data_seeds: list
    enc_seeds: list = field(default_factory=list)
    model: object = None  # the generator the encoder seeds belong to
    window: object = None  # one real window (1, E, 4, T) of the dataset, for the encoder to invert


def make_fixtures(work: Path, kinds) -> Fixtures:
    """Valid inputs: synthetic walks (BVH), a tiny dataset prepared from them, a SMALL generator
    exported from it (fp16 and fp32), explorer states."""
    import torch
    from synth import SMALL, walk_dataset, walk_text

    from modi.data.dataset import load_dataset

    torch.set_num_threads(1)
    need_data = bool({"ckpt", "data", "bvh", "enc"} & set(kinds))
    skeleton, data_seeds, ckpt_seeds = None, [], []
    if need_data:
        ds_path = walk_dataset(work, n_clips=3, n_frames=64)
        data_seeds.append(ds_path.read_bytes())
        skeleton = load_dataset(ds_path).skeleton
    if {"ckpt", "enc"} & set(kinds):
        from modi.io.checkpoint import export_generator, prefixed, save_checkpoint
        from modi.model import build_generator
        from modi.nn.generator import ModelConfig

        ds = load_dataset(ds_path)
        cfg = ModelConfig(**SMALL)
        torch.manual_seed(0)
        G = build_generator(cfg, ds.skeleton)
        tensors = prefixed(G.state_dict(), "g_ema")
        tensors["w_avg"] = G.mean_latent(64)
        meta = {"config": cfg.to_dict(), "train": {"batch": 4, "iters": 4}, "skeleton": ds.skeleton.to_dict(),
                "normalizer": ds.normalizer.to_dict(), "iteration": 4, "elapsed_s": 1.0, "data": str(ds_path),
                "n_latent": G.n_latent}
        full = work / "gen32.safetensors"
        save_checkpoint(full, tensors, meta)
        export_generator(full, work / "gen16.safetensors", half=True)
        ckpt_seeds = [(work / "gen16.safetensors").read_bytes(), full.read_bytes()]
    bvh_seeds = []
    if "bvh" in kinds:
        bvh_seeds = [walk_text(n_frames=64, seed=1), walk_text(n_frames=40, fps=24.0, seed=2),
                     walk_text(n_frames=96, fps=60.0, seed=3), walk_text(n_frames=2, seed=4),
                     walk_text(n_frames=0, seed=5), walk_text(n_frames=70, fps=120.0, seed=6)]
    fx = Fixtures(work, bvh_seeds, skeleton, ckpt_seeds, state_seeds() if "state" in kinds else [], data_seeds)
    if "enc" in kinds:
        from modi.model import Model
        from modi.nn.encoder import EncoderConfig, build_encoder, save_encoder

        fx.model = Model.load(work / "gen16.safetensors")
        save_encoder(work / "enc.safetensors", build_encoder(fx.model), fx.model)
        torch.manual_seed(1)  # one with finer levels and a small head, exported in fp16
        fine = EncoderConfig(reduce=8, hidden=32, fine=1, fine_reduce=4, mask="prefix:8-56", unmasked=0.5)
        save_encoder(work / "enc-fine32.safetensors", build_encoder(fx.model, fine), fx.model)
        export_generator(work / "enc-fine32.safetensors", work / "enc-fine16.safetensors", half=True)
        fx.enc_seeds = [(work / n).read_bytes() for n in ("enc.safetensors", "enc-fine16.safetensors")]
        fx.window = torch.as_tensor(load_dataset(ds_path).train[:1])
    return fx


# ------------------------------------------------------------------------------------ feeding
def bvh_probes(fx: Fixtures, rng: random.Random, payload: bytes, path: Path) -> tuple[list[Probe], list[str]]:
    from modi.io.bvh import parse_bvh, read_bvh, read_bvh_bytes
    from modi.motion.representation import bvh_to_clip, clip_to_representation, windows

    src = path.name
    how = rng.random()
    max_frames = rng.choice([None, None, None, 0, 1, 64, 10 ** 9])
    if how < 0.15:
        path.write_bytes(payload)
        read = lambda: read_bvh(path, max_frames=max_frames)
        names = [str(path)]
    elif how < 0.25:
        try:
            text = payload.decode("utf-8")
        except UnicodeDecodeError:
            text = payload
        read = lambda: parse_bvh(text, src, max_frames=max_frames)
        names = [src]
    else:
        read = lambda: read_bvh_bytes(payload, src, max_frames=max_frames)
        names = [src]

    def chain():
        data = read()
        clip = bvh_to_clip(data, fx.skeleton)
        windows(clip_to_representation(clip))
        if not (np.isfinite(clip.quats).all() and np.isfinite(clip.root_pos).all()):
            raise KnownIssue("bvh_to_clip made NaN/inf from a finite file")

    return [Probe("bvh->clip", chain)], names


def ckpt_probes(fx: Fixtures, rng: random.Random, payload: bytes, path: Path) -> tuple[list[Probe], list[str]]:
    from modi.model import Model
    from modi.train.warm_start import read_generator_start

    path.write_bytes(payload)
    holder = {}

    def load():
        holder["model"] = Model.load(path)

    def use():
        model = holder.get("model")
        if model is not None:
            motion = model.synthesize(model.sample_w([0], truncation=0.7))
            if not np.isfinite(motion.joints).all():
                raise AssertionError("an accepted checkpoint made NaN/Inf motion")

    return [Probe("Model.load", load), Probe("Model.synthesize", use, strict=True),
            Probe("read_generator_start", lambda: read_generator_start(path, fx.skeleton))], [str(path)]


def state_probes(fx: Fixtures, rng: random.Random, payload: bytes, path: Path) -> tuple[list[Probe], list[str]]:
    from explorer.state import load_state, save_state

    path.write_bytes(payload)
    holder = {}

    def load():
        holder["state"] = load_state(path)

    def round_trip():
        s = holder.get("state")
        if s is not None:
            again = path.with_name(path.stem + "-again.json")
            save_state(s, again)
            load_state(again)

    return [Probe("load_state", load), Probe("save_state+load_state", round_trip, strict=True)], [str(path)]


def data_probes(fx: Fixtures, rng: random.Random, payload: bytes, path: Path) -> tuple[list[Probe], list[str]]:
    from modi.data.dataset import load_dataset

    path.write_bytes(payload)
    holder = {}

    def load():
        holder["ds"] = load_dataset(path)

    def use():
        ds = holder.get("ds")
        if ds is None:
            return
        for split in ("train", "test"):
            ds.labels(split)
            x = getattr(ds, split)
            ds.normalizer.normalize(x[:2])
        ds.clip_names[ds.train_clip].tolist()
        assert ds.skeleton.num_joints + 3 == ds.train.shape[1]

    return [Probe("load_dataset", load), Probe("use dataset", use, strict=True)], [str(path)]


def enc_probes(fx: Fixtures, rng: random.Random, payload: bytes, path: Path) -> tuple[list[Probe], list[str]]:
    import torch

    from modi.nn.encoder import invert, load_encoder

    path.write_bytes(payload)
    any_generator = rng.random() < 0.5  # the generator check (hash / fingerprint read from the file) or not
    holder = {}

    def load():
        holder["enc"] = load_encoder(path, fx.model, any_generator=any_generator)

    def use():
        enc = holder.get("enc")
        if enc is not None:
            w = invert(fx.model, fx.window, enc)
            if not torch.isfinite(w).all():
                raise AssertionError("an accepted encoder made NaN/Inf latents")

    return [Probe("load_encoder", load), Probe("invert", use, strict=True)], [str(path)]


MUTATORS = {"bvh": (mutate_bvh, "bvh_seeds", bvh_probes, ".bvh"),
            "ckpt": (mutate_ckpt, "ckpt_seeds", ckpt_probes, ".safetensors"),
            "state": (mutate_state, "state_seeds", state_probes, ".json"),
            "data": (mutate_data, "data_seeds", data_probes, ".npz"),
            "enc": (mutate_ckpt, "enc_seeds", enc_probes, ".safetensors")}


# ------------------------------------------------------------------------------------ unpickling scan
def scan_unpickling(roots=("modi", "explorer")) -> dict:
    """Every np.load / torch.load / pickle.load(s) call in the project's packages (by AST).

    -> {"unsafe": [...], "implicit": [...], "numpy_default_allow_pickle": bool}: ``unsafe`` lists
    torch.load without weights_only=True, np.load with allow_pickle not False (or, for an omitted
    argument, when numpy's own default is not False), and any pickle use; ``implicit`` lists np.load
    calls that rely on numpy's default (False since numpy 1.16.3) instead of saying so."""
    import inspect

    default = inspect.signature(np.load).parameters["allow_pickle"].default
    unsafe, implicit = [], []
    for root in roots:
        for f in sorted((REPO / root).rglob("*.py")):
            text = f.read_text()
            rel = os.path.relpath(f, REPO)
            if re.search(r"^\s*from\s+(c?pickle|dill|joblib|numpy|torch)\s+import\s+[^\n]*\b(load|loads|Unpickler)\b",
                         text, re.MULTILINE):
                unsafe.append(f"{rel}: imports load/loads/Unpickler by name (calls not checkable here)")
            if not re.search(r"\b(np|numpy|torch|pickle|cPickle|dill|joblib)\.(load|loads|Unpickler)\b", text):
                continue
            tree = ast.parse(text, str(f))
            for node in ast.walk(tree):
                if not isinstance(node, ast.Call) or not isinstance(node.func, ast.Attribute):
                    continue
                owner = node.func.value
                owner = owner.id if isinstance(owner, ast.Name) else getattr(owner, "attr", "")
                name = node.func.attr
                kw = {k.arg: k.value for k in node.keywords if k.arg}
                where = f"{rel}:{node.lineno}: {owner}.{name}"
                if owner in ("np", "numpy") and name == "load":
                    val = kw.get("allow_pickle")
                    if val is None:
                        (implicit if default is False else unsafe).append(where)
                    elif not (isinstance(val, ast.Constant) and val.value is False):
                        unsafe.append(where + " (allow_pickle not False)")
                elif owner == "torch" and name == "load":
                    val = kw.get("weights_only")
                    if not (isinstance(val, ast.Constant) and val.value is True):
                        unsafe.append(where + " (without weights_only=True)")
                elif owner in ("pickle", "cPickle", "dill", "joblib") and name in ("load", "loads", "Unpickler"):
                    unsafe.append(where)
    return {"unsafe": unsafe, "implicit": implicit, "numpy_default_allow_pickle": default}


# ------------------------------------------------------------------------------------ driver
def seed_payload(kind: str, value) -> bytes:
    """The file bytes of an unmutated seed."""
    if kind == "bvh":
        return value.encode("utf-8")
    if kind == "state":
        return dump_json(value).encode("utf-8")
    return value


def make_input(mutate, rng: random.Random, seeds: list, case: str) -> tuple[bytes, str]:
    """A mutated input; a mutation that does not apply to the input it picked (an edit of an array
    it does not have) draws again from the same generator, so a case stays reproducible."""
    for _ in range(20):
        try:
            return mutate(rng, seeds)
        except (ValueError, TypeError, IndexError, KeyError, zipfile.BadZipFile, struct.error):
            continue
    raise RuntimeError(f"{case}: no applicable mutation in 20 draws")


def run_fuzz(counts: dict[str, int], seed: int = 0, work: Path | None = None, save_dir: Path | None = None,
             only: str | None = None, progress: bool = False) -> dict:
    """Run ``counts[kind]`` mutated cases of each kind -> a report dict (per kind stats, scan, totals)."""
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")  # numpy's overflow/invalid-value warnings on damaged numbers
        return _run_fuzz(counts, seed, work, save_dir, only, progress)


def _run_fuzz(counts, seed, work, save_dir, only, progress) -> dict:
    import torch

    torch.set_num_threads(1)
    kinds = [k for k in KINDS if counts.get(k)]
    if only:
        kind, _, idx = only.partition(":")
        kinds, picked = [kind], int(idx)
    own = work is None
    work = Path(tempfile.mkdtemp(prefix="modi-fuzz-")) if own else Path(work)
    report: dict = {"seed": seed, "kinds": {}}
    try:
        t0 = time.perf_counter()
        (work / "fixtures").mkdir(parents=True)
        fx = make_fixtures(work / "fixtures", kinds)
        report["setup_s"] = round(time.perf_counter() - t0, 2)
        cases = work / "cases"
        cases.mkdir()
        with address_space_cap(ADDRESS_SPACE_MB) as cap:
            report["address_space_cap_mb"] = cap
            for kind in kinds:
                mutate, seeds_attr, probes_of, suffix = MUTATORS[kind]
                seeds = getattr(fx, seeds_attr)
                stats = KindStats()
                warm = KindStats()  # the unmutated seeds: they must load (and warm the loaders up, untimed)
                for n, seed_value in enumerate(seeds):
                    payload = seed_payload(kind, seed_value)
                    probes, names = probes_of(fx, random.Random(n), payload, cases / f"seed-{kind}-{n}{suffix}")
                    run_case(probes, names, warm, "unmutated seed", payload, save_dir, kind, f"seed{n}",
                             timeout=WATCHDOG_S / 2)
                stats.failures, stats.hangs = warm.failures, warm.hangs
                stats.examples, stats.signatures = warm.examples, warm.signatures
                indices = [picked] if only else range(counts[kind])
                for i in indices:
                    rng = random.Random(f"{seed}:{kind}:{i}")
                    payload, label = make_input(mutate, rng, seeds, f"{kind}:{i}")
                    path = cases / f"fuzz-{kind}-{i}{suffix}"
                    probes, names = probes_of(fx, rng, payload, path)
                    outcome = run_case(probes, names, stats, label, payload, save_dir, kind, i)
                    if only:
                        print(f"{kind}:{i} [{label}] -> {outcome}", file=sys.stderr)
                    for f in cases.iterdir():
                        f.unlink()
                    if progress and (i + 1) % 500 == 0:
                        print(f"  {kind}: {i + 1}/{counts[kind]} ({stats.failures} failures, {stats.hangs} hangs)",
                              file=sys.stderr)
                stats.peak_rss_mb = round(peak_rss_mb(), 1)
                report["kinds"][kind] = stats.as_dict()
    finally:
        if own:
            shutil.rmtree(work, ignore_errors=True)
    report["unpickling"] = scan_unpickling()
    report["failures"] = sum(k["failures"] for k in report["kinds"].values())
    report["hangs"] = sum(k["hangs"] for k in report["kinds"].values())
    report["peak_rss_mb"] = round(peak_rss_mb(), 1)
    report["seconds"] = round(sum(k["seconds"] for k in report["kinds"].values()), 1)
    return report


def format_report(report: dict, verbose: bool = False) -> str:
    head = f"{'kind':6s} {'cases':>7s} {'ok':>7s} {'clear':>7s} {'known':>6s} {'fail':>6s} {'hang':>5s} {'peakMB':>7s} " \
           f"{'jumpMB':>7s} {'slow_s':>7s} {'secs':>7s}"
    out = [head]
    for kind, k in report["kinds"].items():
        out.append(f"{kind:6s} {k['cases']:7d} {k['ok']:7d} {k['clear']:7d} {k['known']:6d} {k['failures']:6d} {k['hangs']:5d} "
                   f"{k['peak_rss_mb']:7.1f} {k['max_case_rss_jump_mb']:7.1f} {k['slowest_s']:7.3f} "
                   f"{k['seconds']:7.1f}")
        out.append(f"    slowest: {k['slowest_case']}")
        if verbose:
            for sig, c in sorted(k["clear_kinds"].items(), key=lambda kv: -kv[1]["count"]):
                out.append(f"    {c['count']:5d} clear: {sig}: {c['example'][:150]!r}")
        for why, n in k["known_kinds"].items():
            out.append(f"    {n:5d} known: {why}")
        for sig, n in k["failure_kinds"].items():
            out.append(f"    {n:5d} x {sig}")
        for ex in k["examples"][:10]:
            out.append(f"      e.g. {ex['case']} [{ex['mutation'][:80]}] {ex['error']}: {ex['message'][:160]!r}")
    scan = report["unpickling"]
    out.append(f"unpickling: {len(scan['unsafe'])} unsafe loads, {len(scan['implicit'])} np.load relying on "
               f"numpy's default allow_pickle={scan['numpy_default_allow_pickle']}")
    out += [f"    unsafe: {u}" for u in scan["unsafe"]] + [f"    implicit: {u}" for u in scan["implicit"]]
    out.append(f"total: {report['failures']} failures, {report['hangs']} hangs, peak RSS {report['peak_rss_mb']} MB "
               f"(address space capped at {report.get('address_space_cap_mb')} MB), {report['seconds']} s in loaders "
               f"(setup {report.get('setup_s')} s)")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for kind, default in (("bvh", 10_000), ("ckpt", 1000), ("state", 1000), ("data", 1000), ("enc", 1000)):
        ap.add_argument(f"--{kind}", type=int, default=default, help=f"mutated {kind} cases (default {default})")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true", help="print the report as JSON")
    ap.add_argument("--save", type=Path, default=None, help="keep the inputs of failing cases in this folder")
    ap.add_argument("--only", default=None, help="replay one case, e.g. bvh:123")
    ap.add_argument("--progress", action="store_true")
    ap.add_argument("--verbose", action="store_true", help="also list the kinds of clear errors met")
    args = ap.parse_args(argv)
    counts = {k: getattr(args, k) for k in KINDS}
    report = run_fuzz(counts, args.seed, save_dir=args.save, only=args.only, progress=args.progress)
    print(json.dumps(report, indent=1) if args.json else format_report(report, args.verbose))
    return 1 if report["failures"] or report["hangs"] or report["unpickling"]["unsafe"] else 0


if __name__ == "__main__":
    sys.exit(main())
