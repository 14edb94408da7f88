"""``modi-explorer --bench-ui [--json]``: frame times of the real window in the situations where
the model competes with the UI, through the same scripted input as the tests (explorer.testing).

    drag ψ, 1 character          the ψ slider dragged across for ~4 s, a new motion each step
    drag ψ, 64-agent crowd       the same with a 64-agent stick crowd
    endless, 16 characters       10 s of continuous playback of a 16-agent crowd
    idle while the map builds    6 s of playback while a UMAP of a fresh sample runs

Each reports fps, mean / p99 / max frame time (ms); the endless case also the longest stall.
Timings depend on what else runs on the machine: say what did when quoting them.
"""

from __future__ import annotations

import json

SCENARIOS = [
    ("drag_psi_1", [{"wait": "motion", "timeout": 300}, {"ctl": "set_continuous", "args": [False]},
                    {"wait": "motion", "timeout": 300},
                    {"drag": "psi_slider", "from": 0.05, "to": 0.95, "frames": 120}]),
    ("drag_psi_crowd64", [{"ctl": "set_crowd", "kwargs": {"n": 64}}, {"ctl": "set_style", "kwargs": {"shape": "stick"}},
                          {"wait": "motion", "timeout": 300},
                          {"drag": "psi_slider", "from": 0.95, "to": 0.05, "frames": 120}]),
    ("endless_16", [{"ctl": "set_crowd", "kwargs": {"n": 16}}, {"ctl": "set_continuous", "args": [True]},
                    {"wait": "motion", "timeout": 300}, {"seconds": 2}, {"seconds": 10}]),
    ("idle_while_map_builds", [{"ctl": "set_map_params", "kwargs": {"n": 1536, "method": "umap"}}, {"seconds": 6}]),
]
KEYS = ("fps", "fps_mean", "mean_ms", "p99_ms", "max_ms", "frames", "longest_stall_ms", "motions_shown_during_drag")


def script() -> tuple[list[dict], list[tuple[str, int]]]:
    """The steps of every scenario in one script, and (name, index of the step it is measured at)."""
    steps, marks = [], []
    for name, part in SCENARIOS:
        steps += part
        marks.append((name, len(steps) - 1))
    return steps, marks


def summary(report: dict, marks) -> dict:
    """{scenario: its measured step's statistics} plus the run's errors."""
    out = {name: {k: v for k, v in report["steps"][i].items() if k in KEYS} if i < len(report["steps"]) else None
           for name, i in marks}
    out["errors"] = report.get("errors", [])
    return out


def run_bench(app, as_json: bool) -> int:
    from .testing import run_script_steps

    steps, marks = script()
    res = summary(run_script_steps(app, steps), marks)
    if as_json:
        print(json.dumps(res))
    else:
        for name, stats in res.items():
            print(f"{name:24s} {stats}")
    return 1 if res["errors"] else 0
