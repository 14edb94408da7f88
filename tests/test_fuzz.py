"""The loader fuzz harness (tests/fuzz.py) in small: a few hundred mutated BVH, checkpoint, explorer state,
dataset and encoder files reach the real loaders and each ends in success or the project's one-line error
naming the file: no leaked exception, no hang, no allocation sized by the file, nothing unpickled. The full
run: ``python3 tests/fuzz.py --bvh 10000 --ckpt 1000 --state 1000 --data 1000 --enc 1000 --seed 0``."""
from __future__ import annotations

import pickle
import time

import numpy as np
import pytest
from fuzz import KindStats, Probe, address_space_cap, format_report, run_case, run_fuzz, scan_unpickling

from modi.errors import BVHError

SMALL_RUN = {"bvh": 200, "ckpt": 50, "state": 120, "data": 80, "enc": 60}


def test_small_fuzz_run_has_no_failures_or_hangs(tmp_path):
    t0 = time.perf_counter()
    report = run_fuzz(SMALL_RUN, seed=0, work=tmp_path)
    text = format_report(report)
    assert report["failures"] == 0 and report["hangs"] == 0, text
    for kind, n in SMALL_RUN.items():
        k = report["kinds"][kind]
        assert k["cases"] == n, text
        assert k["ok"] + k["clear"] + k["known"] == n, text
        assert k["ok"] > 0 and k["clear"] > 0, f"{kind}: the mutations should reach both outcomes\n{text}"
    assert time.perf_counter() - t0 < 60, text


def test_nothing_is_unpickled():
    scan = scan_unpickling()
    assert scan["unsafe"] == [], scan
    assert scan["numpy_default_allow_pickle"] is False  # what the np.load calls without the argument rely on


def _outcome(fn, names=("bad.bvh",), timeout=5.0):
    return run_case([Probe("probe", fn)], list(names), KindStats(), "test", None, None, "test", 0, timeout=timeout)


def test_the_harness_tells_clear_errors_from_failures():
    def leak():
        raise IndexError("list index out of range")

    def clear():
        raise BVHError("bad.bvh:3: expected a number")

    def unnamed():
        raise BVHError("expected a number")

    def two_lines():
        raise BVHError("bad.bvh:3: expected\na number")

    def hang():
        while True:
            pass

    def unpickle():
        pickle.loads(pickle.dumps(1))

    assert _outcome(lambda: None) == "ok"
    assert _outcome(clear) == "clear"
    assert _outcome(leak) == "failure"
    assert _outcome(unnamed) == "failure"
    assert _outcome(two_lines) == "failure"
    assert _outcome(unpickle) == "failure"
    assert _outcome(hang, timeout=0.3) == "hang"


def test_the_address_space_cap_turns_a_huge_allocation_into_memory_error():
    with address_space_cap(512) as cap:
        if cap is None:
            pytest.skip("no /proc/self/status: the cap is Linux-only")
        with pytest.raises(MemoryError):
            np.empty(2 ** 31)  # 16 GB, never touched
    np.empty(2 ** 20)  # the limit is lifted again
