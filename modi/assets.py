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


ENCODER = ASSETS / "encoder.safetensors"
ENCODER_PREFIX = ASSETS / "encoder_prefix.safetensors"        # optional, trained with --mask prefix:N
ENCODER_INBETWEEN = ASSETS / "encoder_inbetween.safetensors"  # optional, trained with --mask inbetween:N


def resolve_encoder(path: str | None = None, task: str = "none") -> Path:
    """``path``, else $MODI_ENCODER, else the shipped encoder for ``task`` (prefix / inbetween
    fall back to the plain encoder); a clear error when none exists."""
    if path or os.environ.get("MODI_ENCODER"):
        p = Path(path or os.environ["MODI_ENCODER"])
    else:
        special = {"prefix": ENCODER_PREFIX, "inbetween": ENCODER_INBETWEEN}.get(task)
        p = special if special is not None and special.is_file() else ENCODER
    if not p.is_file():
        raise CheckpointError(
            f"{p}: encoder not found. Pass --encoder PATH, set MODI_ENCODER, or train one with "
            "`modi train-encoder --gen GEN.safetensors --data data/bandai.npz --out runs/encoder` "
            "(the shipped encoder lives in assets/encoder.safetensors)")
    return p
