"""Atomic file writes: write a temp file in the target's folder, fsync, then rename over the target.
A crash or an exception never leaves a half-written file under the real name."""
from __future__ import annotations

import contextlib
import os
import tempfile
import time
from pathlib import Path
from typing import Iterator

PAUSE_ENV = "MODI_TEST_PAUSE_BEFORE_RENAME"  # crash tests only: "NAME:SECONDS", see _test_pause


@contextlib.contextmanager
def atomic_path(path, suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temp path beside ``path``; on success it replaces ``path``, on failure it is removed.

    ``suffix`` lets libraries that pick a format by extension (matplotlib) see the right one.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.close(fd)
    os.chmod(tmp, _target_mode(path))  # mkstemp makes 0600; keep the file's mode or honour the umask
    try:
        yield Path(tmp)
        _test_pause(path)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _test_pause(path: Path) -> None:
    """With $MODI_TEST_PAUSE_BEFORE_RENAME=NAME:SECONDS, sleep between writing a temp file and renaming
    it onto a file called NAME: a test kills the process there, mid-write."""
    name, _, seconds = os.environ.get(PAUSE_ENV, "").rpartition(":")
    if name and name == path.name:
        time.sleep(float(seconds))


def _target_mode(path: Path) -> int:
    try:
        return path.stat().st_mode & 0o777
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def atomic_write_bytes(path, data: bytes) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def atomic_write_text(path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))
