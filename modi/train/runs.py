"""Where training runs live: outside the checkout, so a new checkout on the same machine resumes
them. ``$MODI_RUNS``, default ``~/.cache/modi/runs``; a run named without a folder goes there."""
from __future__ import annotations

import os
import time
from pathlib import Path

from modi.errors import CheckpointError


def runs_root() -> Path:
    return Path(os.environ.get("MODI_RUNS") or Path.home() / ".cache" / "modi" / "runs")


def run_path(name: str) -> Path:
    """``--out NAME``: a bare name is the run ``runs_root()/NAME``; a path (with a folder) is itself."""
    p = Path(name).expanduser()
    if len(p.parts) == 1 and not p.is_absolute() and name not in (".", ".."):
        return runs_root() / name
    return p


def known_runs() -> list[str]:
    """Run names under runs_root() that hold a checkpoint."""
    root = runs_root()
    if not root.is_dir():
        return []
    return sorted(p.parent.name for p in root.glob("*/checkpoint.safetensors"))


def missing_run_error(run: Path) -> CheckpointError:
    runs = known_runs()
    where = f"; runs in {runs_root()}: {', '.join(runs)}" if runs else f"; {runs_root()} holds no runs"
    return CheckpointError(f"{run}: nothing to resume (no checkpoint.safetensors there){where}. Without the run "
                           "folder, start again from an export with --init-gen CKPT")


def describe_resume(run: Path, meta: dict) -> str:
    """One line on what a resume found: iteration, training time, when it was saved."""
    ckpt = run / "checkpoint.safetensors"
    saved = time.strftime("%Y-%m-%d %H:%M", time.localtime(ckpt.stat().st_mtime))
    minutes = float(meta.get("elapsed_s", 0.0)) / 60
    return (f"resuming {run}: iteration {int(meta.get('iteration', 0))}, {minutes:.0f} min of training, "
            f"checkpoint saved {saved}")
