"""What every ``modi`` subcommand shares: the parser class (one-line errors, defaults in the help),
checked numeric types, and the options that mean the same thing everywhere (``--ckpt``,
``--encoder``, ``--data``, ``--threads`` ...)."""
from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from modi.errors import DataError

DEFAULT_DATA = Path("data") / "bandai.npz"
BANDAI = "../shared/data/bandai-namco"
PREPARE_HINT = (f"make it with `modi data prepare {BANDAI}/Bandai-Namco-Research-Motiondataset-1 "
                f"{BANDAI}/Bandai-Namco-Research-Motiondataset-2.tar.xz --out {DEFAULT_DATA}`")
TRUNCATION_RANGE = (0.0, 2.0)


class HelpFormatter(argparse.HelpFormatter):
    """Appends ``(default: X)`` to every option that has a meaningful default; numbers show as N
    (whole) or X (any)."""

    def _get_default_metavar_for_optional(self, action):
        kind = getattr(action.type, "__name__", "")
        return {"int": "N", "float": "X", "list": "LIST"}.get(kind) or super()._get_default_metavar_for_optional(action)

    def _get_help_string(self, action):
        text = action.help or ""
        if (action.default is not None and action.default is not False and action.default != argparse.SUPPRESS
                and "%(default)" not in text and "(default" not in text
                and action.option_strings and action.nargs != 0):
            text += " (default: %(default)s)"
        return text


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (naming the option) and exit with code 2."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", lambda prog: HelpFormatter(prog, max_help_position=30, width=100))
        super().__init__(*args, **kwargs)

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")

    def advanced(self):
        """The argument group listed last in --help: settings most runs leave alone."""
        return self.add_argument_group("advanced", "settings most runs leave at their defaults")


def _number(kind, text: str, lo=None, hi=None, lo_open: bool = False):
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {'a whole number' if kind is int else 'a number'}, "
                                         f"got {text!r}") from None
    if kind is float and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    if lo is not None and (value <= lo if lo_open else value < lo):
        raise argparse.ArgumentTypeError(f"must be {'>' if lo_open else '≥'} {lo:g}, got {text}")
    if hi is not None and value > hi:
        raise argparse.ArgumentTypeError(f"must be ≤ {hi:g}, got {text}")
    return value


def int_in(lo: int | None = None, hi: int | None = None):
    """argparse type: a whole number in [lo, hi] (either bound may be None)."""
    def check(text):
        return _number(int, text, lo, hi)
    check.__name__ = "int"
    return check


def float_in(lo: float | None = None, hi: float | None = None, lo_open: bool = False):
    """argparse type: a finite number in [lo, hi] ((lo, hi] with ``lo_open``)."""
    def check(text):
        return _number(float, text, lo, hi, lo_open)
    check.__name__ = "float"
    return check


positive_int = int_in(1)
count = int_in(0)
positive_float = float_in(0.0, lo_open=True)
fraction = float_in(0.0, 1.0)
seed = int_in(0, 2 ** 63 - 1)


def int_list(lo: int = 1):
    """argparse type: comma-separated whole numbers ≥ lo ('' for none) -> tuple."""
    def check(text):
        return tuple(_number(int, part.strip(), lo) for part in text.split(",") if part.strip())
    check.__name__ = "list"
    return check


def add_ckpt(p, what: str = "generator checkpoint", many: bool = False) -> None:
    """``--ckpt``: the generator; default the shipped one (or $MODI_CKPT)."""
    if many:
        p.add_argument("--ckpt", action="extend", nargs="+", default=None, metavar="CKPT",
                       help=f"{what}(s); list several (or repeat --ckpt) for a comparison table "
                            "(default: $MODI_CKPT, else the shipped generator)")
    else:
        p.add_argument("--ckpt", default=None, metavar="CKPT",
                       help=f"{what} (default: $MODI_CKPT, else the shipped generator)")


def add_encoder(p, default_text: str = "beside --ckpt, $MODI_ENCODER, else the shipped encoder") -> None:
    p.add_argument("--encoder", default=None, metavar="ENC", help=f"encoder checkpoint (default: {default_text})")


def add_data(p, what: str = "prepared dataset file", recorded: str = "") -> None:
    """--data; ``recorded`` names what records a dataset (as :func:`data_path` reads it)."""
    then = f"the dataset {recorded} recorded, else " if recorded else ""
    p.add_argument("--data", default=None, metavar="NPZ",
                   help=f"{what} (default: $MODI_DATA, else {then}{DEFAULT_DATA})")


def add_threads(p, default: int | None = None) -> None:
    p.add_argument("--threads", type=positive_int, default=default, metavar="N",
                   help="torch CPU threads" + ("" if default else " (default: torch's choice)"))


def add_seed(p, what: str = "random seed") -> None:
    p.add_argument("--seed", type=seed, default=0, help=what)


def add_truncation(p) -> None:
    lo, hi = TRUNCATION_RANGE
    p.add_argument("--truncation", type=float_in(lo, hi), default=1.0, metavar="PSI",
                   help=f"truncation ψ in [{lo:g}, {hi:g}]: 1 none, lower trades diversity for typical motions")


INTERVALS = {"ckpt": "checkpoints", "snapshot": "kept generator snapshots in RUN/snapshots, 0 for none",
             "eval": "test-split checks", "sample": "sample sheets", "log": "log lines"}


def add_intervals(group, defaults: dict[str, int], resumable: bool = False) -> None:
    """``--ckpt-every`` ... ``--log-every``; with ``resumable`` the default keeps a resumed run's
    setting and ``defaults`` are what a new run uses."""
    for key, default in defaults.items():
        text = f"iterations between {INTERVALS[key]}"
        if resumable:
            text += f" (default: the run's setting, {default} for a new one)"
        kind = count if key == "snapshot" else positive_int
        group.add_argument(f"--{key}-every", type=kind, default=None if resumable else default, help=text)


def add_json(p) -> None:
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")


def add_quiet(p) -> None:
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def recorded_dataset(ckpt) -> str | None:
    """The dataset path a training checkpoint recorded; None when the file or its metadata cannot be
    read (whoever loads the checkpoint next reports that properly)."""
    from modi.errors import CheckpointError
    from modi.io.checkpoint import read_meta

    try:
        data = read_meta(ckpt).get("data")
    except CheckpointError:
        return None
    return data if isinstance(data, str) else None


def data_path(given: str | None, recorded: str | None = None) -> str:
    """--data, else $MODI_DATA, else the dataset a checkpoint recorded (when it still exists), else
    data/bandai.npz; DataError saying how to make it when the file is missing."""
    path = given or os.environ.get("MODI_DATA") or (recorded if recorded and Path(recorded).is_file() else None) \
        or str(DEFAULT_DATA)
    if not Path(path).is_file():
        source = "--data" if given else "MODI_DATA" if os.environ.get("MODI_DATA") else "the default dataset"
        if recorded and not given and not os.environ.get("MODI_DATA"):
            source += f"; the checkpoint recorded {recorded}, not found from {Path.cwd()}: give --data"
        raise DataError(f"{path}: no such dataset file ({source}); {PREPARE_HINT}")
    return path


def set_threads(n: int | None) -> None:
    if n:
        import torch

        torch.set_num_threads(n)


def note(text: str) -> None:
    print(text, file=sys.stderr, flush=True)
