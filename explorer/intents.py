"""Intent objects: the controller's camera, file, BVH-import and edit intents, each a small object
with declared fields, reached as ``ctl.camera``, ``ctl.files``, ``ctl.imports`` and ``ctl.edits``
(``camera_intents``, ``file_intents``, ``import_intents``, ``edit_intents``).

Each holds its ``Host``: the part of ``explorer.controller.Controller`` it uses (the state, the
worker, the shown motion, messages), declared here so the intents need not import the controller.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

from .requests import ModelInfo, MotionResult
from .state import ExplorerState, Latent
from .worker import Worker

if TYPE_CHECKING:
    from .continuous import ContinuousPlayback


class Host(Protocol):
    """What an intent object uses of the controller."""

    state: ExplorerState
    worker: Worker | None
    model_info: ModelInfo | None
    motion: MotionResult | None
    aspect: float  # of the 3D view
    want_map: bool  # False headless: no map, no response curves
    stream: ContinuousPlayback  # the shown motion's continuation (endless playback)

    @property
    def n_latent(self) -> int: ...

    def note(self, msg: str) -> None: ...

    def error(self, msg: str) -> None: ...

    def accepts(self, trial: ExplorerState) -> bool: ...

    def load_checkpoint(self, path) -> None: ...

    def request_map(self, force: bool = False) -> None: ...

    def set_endpoint(self, which: str, value: Latent | None = None) -> None: ...

    def mark_click(self) -> None: ...

    def refresh_motion(self) -> None: ...
