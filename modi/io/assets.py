"""Where the shipped assets live and how a missing one is reported.

``assets/`` is installed as the package ``modi.assets`` (``pyproject.toml`` maps it), so the same
code finds it in a checkout, an editable install and a wheel.
"""
from __future__ import annotations

import os
from importlib.resources import files
from pathlib import Path

from modi.errors import CheckpointError


def asset_dir() -> Path:
    """The folder holding the shipped weights and caches."""
    return Path(str(files("modi.assets")))


ASSETS = asset_dir()
DEFAULT_CKPT = ASSETS / "default.safetensors"
CLASSIFIER = ASSETS / "classifier.safetensors"
ENCODER = ASSETS / "encoder.safetensors"
ENCODER_PREFIX = ASSETS / "encoder_prefix.safetensors"        # optional, trained with --mask prefix:N
ENCODER_INBETWEEN = ASSETS / "encoder_inbetween.safetensors"  # optional, trained with --mask inbetween:N


def resolve_checkpoint(path: str | None = None, default: Path | None = None) -> Path:
    """``path``, else $MODI_CKPT, else the shipped default; CheckpointError naming where it looked.

    ``default`` replaces the shipped generator (tests point it at a temporary file)."""
    default = DEFAULT_CKPT if default is None else Path(default)
    for source, value in (("--ckpt", path), ("MODI_CKPT", os.environ.get("MODI_CKPT"))):
        if value:
            if not Path(value).is_file():
                raise CheckpointError(f"{source}: {value}: no such checkpoint file")
            return Path(value).resolve()
    if default.is_file():
        return default
    raise CheckpointError(
        f"{default}: no shipped checkpoint. Pass --ckpt PATH, set MODI_CKPT=PATH, or train one: "
        "`modi data prepare SOURCES --out data/bandai.npz`, `modi train --data data/bandai.npz --out RUN`, "
        "then `modi export --ckpt RUN/checkpoint.safetensors --out model.safetensors`")


def encoder_candidates(ckpt=None, task: str = "none") -> list[Path]:
    """Where an encoder for the generator at ``ckpt`` is looked for, in order: $MODI_ENCODER,
    ``<ckpt stem>.encoder.safetensors`` and ``encoder.safetensors`` beside ``ckpt``, then the shipped
    encoder for ``task`` (the prefix / inbetween ones when shipped, else the plain one)."""
    out = [Path(os.environ["MODI_ENCODER"])] if os.environ.get("MODI_ENCODER") else []
    if ckpt:
        ck = Path(ckpt)
        out += [ck.with_name(ck.stem + ".encoder.safetensors"), ck.with_name("encoder.safetensors")]
    special = {"prefix": ENCODER_PREFIX, "inbetween": ENCODER_INBETWEEN}.get(task)
    out += [special, ENCODER] if special is not None else [ENCODER]
    unique: dict[str, Path] = {}
    for p in out:
        unique.setdefault(str(p.resolve()) if p.exists() else str(p), p)
    return list(unique.values())


def resolve_encoder(path: str | None = None, task: str = "none", ckpt=None) -> Path:
    """``path``, else the first of :func:`encoder_candidates` that exists; a clear error when none does."""
    if path:
        if not Path(path).is_file():
            raise CheckpointError(f"--encoder: {path}: no such encoder file")
        return Path(path)
    for p in encoder_candidates(ckpt, task):
        if p.is_file():
            return p
    raise CheckpointError(
        f"no encoder found (looked at {', '.join(map(str, encoder_candidates(ckpt, task)))}). Pass --encoder PATH, "
        "set MODI_ENCODER, or train one with `modi train-encoder --out RUN`")
