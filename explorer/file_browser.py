"""Choosing a file without typing its path: the platform's native dialog where one exists, and a
built-in browser (drawn with imgui, logic here) everywhere else, e.g. a bare Linux box or Xvfb.

``FileBrowser`` is plain logic over the real file system (no GL, no imgui), so it is tested
directly; ``explorer/widgets/browser.py`` draws it.
"""
from __future__ import annotations

import os
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path


@dataclass(frozen=True)
class Entry:
    name: str
    path: Path
    is_dir: bool
    size: int  # bytes; 0 for folders


@dataclass
class FileBrowser:
    """One open/save dialog: ``purpose`` names what the chosen path is for (the caller's key).

    mode "open" picks an existing file with one of ``extensions`` (lower-case, with the dot; empty:
    any file); mode "save" picks a folder and types a name (``extensions[0]`` appended when the
    name has none of them).
    """

    purpose: str
    mode: str = "open"
    extensions: tuple = ()
    cwd: Path = field(default_factory=Path.cwd)
    filename: str = ""
    show_hidden: bool = False
    entries: list = field(default_factory=list)
    error: str | None = None
    replace: Path | None = None  # save mode: an existing file the user was warned about once

    def __post_init__(self):
        if self.mode not in ("open", "save"):
            raise ValueError(f"mode must be 'open' or 'save', got {self.mode!r}")
        self.extensions = tuple(e.lower() for e in self.extensions)
        start = Path(self.cwd).expanduser()
        if start.is_file():
            self.filename = self.filename or start.name
            start = start.parent
        while not start.is_dir() and start != start.parent:  # a typed path that no longer exists
            start = start.parent
        self.cwd = start.resolve()
        self.refresh()

    def matches(self, name: str) -> bool:
        return not self.extensions or name.lower().endswith(self.extensions)

    def refresh(self) -> None:
        """List ``cwd``: folders first, then files this dialog accepts, each sorted case-insensitively."""
        self.error = None
        dirs, files = [], []
        try:
            with os.scandir(self.cwd) as it:
                for de in it:
                    if de.name.startswith(".") and not self.show_hidden:
                        continue
                    try:
                        is_dir = de.is_dir()
                        if is_dir:
                            dirs.append(Entry(de.name, Path(de.path), True, 0))
                        elif self.matches(de.name):
                            files.append(Entry(de.name, Path(de.path), False, de.stat().st_size))
                    except OSError:  # a broken link or an entry removed while listing
                        continue
        except OSError as exc:
            self.error = f"cannot list {self.cwd}: {exc.strerror or exc}"
        key = lambda e: e.name.lower()  # noqa: E731
        self.entries = sorted(dirs, key=key) + sorted(files, key=key)

    def go(self, folder) -> None:
        folder = Path(folder).expanduser()
        if not folder.is_dir():
            self.error = f"not a folder: {folder}"
            return
        self.cwd = folder.resolve()
        self.refresh()

    def up(self) -> None:
        self.go(self.cwd.parent)

    def activate(self, entry: Entry) -> Path | None:
        """Double-click: enter a folder (None) or pick a file (its path; it also becomes the typed
        name, so in save mode the Save button then targets it)."""
        if entry.is_dir:
            self.go(entry.path)
            return None
        self.filename = entry.name
        return entry.path

    def confirm(self) -> Path | None:
        """The OK button: the chosen path, or None with ``error`` set."""
        name = self.filename.strip()
        if not name:
            self.error = "type a file name" if self.mode == "save" else "choose a file"
            return None
        path = (self.cwd / Path(name).expanduser()).resolve()
        if self.mode == "open":
            if not path.is_file():
                self.error = f"no such file: {path}"
                return None
            if not self.matches(path.name):
                self.error = f"{path.name}: expected {' or '.join(self.extensions)}"
                return None
            return path
        if self.extensions and not self.matches(path.name):
            path = path.with_name(path.name + self.extensions[0])
        if not path.parent.is_dir():
            self.error = f"no such folder: {path.parent}"
            return None
        if path.is_dir():
            self.error = f"{path} is a folder"
            return None
        if path.exists() and self.replace != path:  # nothing is lost without a second press
            self.replace = path
            self.error = f"{path.name} exists: press Save again to replace it"
            return None
        return path


def native_dialog_available() -> bool:
    """Whether portable-file-dialogs has a backend here (Windows, macOS, or zenity/kdialog on Linux)."""
    if os.environ.get("MODI_NO_NATIVE_DIALOG"):
        return False
    if sys.platform in ("win32", "darwin"):
        return True
    has_display = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return has_display and any(shutil.which(t) for t in ("zenity", "kdialog", "matedialog", "qarma"))


class NativeDialog:
    """A non-blocking native dialog (portable-file-dialogs runs it in a helper process); poll each frame."""

    def __init__(self, purpose: str, mode: str, extensions: tuple, start: Path, title: str):
        from imgui_bundle import portable_file_dialogs as pfd

        self.purpose, self.mode = purpose, mode
        pattern = " ".join(f"*{e}" for e in extensions) or "*"
        filters = [f"{title} ({pattern})", pattern, "All files", "*"]
        if mode == "open":
            self._dlg = pfd.open_file(title, str(start), filters)
        else:
            self._dlg = pfd.save_file(title, str(start), filters)

    def poll(self) -> tuple[bool, Path | None]:
        """(finished, chosen path or None when cancelled)."""
        if not self._dlg.ready(0):
            return False, None
        res = self._dlg.result()
        if isinstance(res, list):
            res = res[0] if res else ""
        return True, (Path(res) if res else None)
