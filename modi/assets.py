"""Where the shipped assets live and how a missing one is reported."""
from __future__ import annotations

import os
from pathlib import Path

from .errors import CheckpointError

ASSETS = Path(__file__).resolve().parents[1] / "assets"
DEFAULT_CKPT = ASSETS / "default.safetensors"
CLASSIFIER = ASSETS / "classifier.safetensors"


def resolve_checkpoint(path: str | None = None) -> Path:
    """``path``, else $MODI_CKPT, else the shipped default; a clear error when none exists."""
    chosen = path or os.environ.get("MODI_CKPT") or str(DEFAULT_CKPT)
    p = Path(chosen)
    if not p.is_file():
        raise CheckpointError(
            f"{p}: checkpoint not found. Pass --ckpt PATH, set MODI_CKPT, or train one with "
            "`modi data prepare ... --out data/bandai.npz && modi train --data data/bandai.npz --out runs/x` "
            "(the shipped default lives in assets/default.safetensors)")
    return p
