"""What the controller sends the worker and what the jobs send back: one frozen request type per job
kind and the results. Plain data only (strings, numbers, dicts, numpy arrays; no model, no torch
tensors), so every one pickles and a worker in another process could take them unchanged.

    kind        request              result
    load        LoadRequest          ModelInfo
    motion      MotionRequest        MotionResult
    map         MapRequest           MapResult (also posted at the 'pca' and 'clusters' stages)
    export      ExportRequest        str: the file written
    import      ImportRequest        ImportResult
    curve       CurveRequest         CurveResult
    directions  DirectionsRequest    DirectionSet
    extend      ExtendRequest        ExtendResult (continuous playback: the next frames)
    preview     PreviewRequest       PreviewResult (small looping figures: map tooltip, gallery)
    pin         PinRequest           PinJobResult (direct manipulation: the W+ refitted to joint pins)

    worker.submit_request(LoadRequest("model.safetensors"))  # = worker.submit("load", ...)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from modi import ModiError

from . import params as P

if TYPE_CHECKING:
    from modi import MapData, MotionBatch

IMPORT_METHODS = ("auto", "encoder", "optimisation")  # auto: the encoder when one fits, else optimisation
IMPORT_WINDOW = 64  # frames (30 fps) of an imported clip encoded into one W+


# ---------------------------------------------------------------------------------- requests
@dataclass(frozen=True)
class LoadRequest:
    kind: ClassVar[str] = "load"
    path: str


@dataclass(frozen=True)
class MotionRequest:
    kind: ClassVar[str] = "motion"
    spec: dict  # explorer.latents.motion_spec(state)


@dataclass(frozen=True)
class MapRequest:
    kind: ClassVar[str] = "map"
    n: int
    method: str
    k: int
    space: str = "w"  # what is embedded and clustered: 'w', 'classifier' (features) or 'attributes'
    classifier: str = ""  # the evaluation classifier file ('' = the shipped one)


@dataclass(frozen=True)
class ImportRequest:
    kind: ClassVar[str] = "import"
    path: str
    start: int = 0
    method: str = IMPORT_METHODS[0]
    encoder: str = ""  # '' = look for one (explorer.imports.find_encoder)
    steps: int = P.OPT_STEPS.default
    encode: bool = True  # False: only read the clip's length


@dataclass(frozen=True)
class ExportRequest:
    kind: ClassVar[str] = "export"
    path: str
    index: int = 0  # the character
    batch: MotionBatch | None = None  # None: the last motion the worker made
    raw: np.ndarray | None = field(default=None, repr=False)  # (B, E, 4, T): a continued motion, exported whole
    clean_feet: bool = False  # the BVH gets modi's foot clean-up (pins at each contact run's mean)


@dataclass(frozen=True)
class CurveRequest:
    kind: ClassVar[str] = "curve"
    name: str  # the direction
    spec: dict  # the motion spec the curve is computed around (the direction's own step removed)
    radius: float  # the curve spans steps in [-radius, radius]
    steps: int = P.CURVE_STEPS.default
    key: str = ""  # handed back in the result


@dataclass(frozen=True)
class DirectionsRequest:
    kind: ClassVar[str] = "directions"
    n: int = P.DIRECTIONS_N.default


@dataclass(frozen=True)
class ExtendRequest:
    """The next frames of every character of a motion: ``tail`` (B, E, 4, C) its un-normalised
    representation up to frame ``start`` (exclusive), ``root_xz`` (B, 2) the summed root velocity
    before ``start`` (BVH units: where the trajectory has got to), ``anchor`` (B, L, D) the W+ each
    character started from, ``target_speed`` (B,) the joint speed to hold (None: the first request
    measures it on ``tail`` and hands it back), ``feet`` (B, 2, S) where the foot planting of the
    frames before ``start`` left off (None: the feet are shown as generated)."""

    kind: ClassVar[str] = "extend"
    spec: dict
    start: int
    tail: np.ndarray = field(repr=False)
    root_xz: np.ndarray = field(repr=False)
    anchor: np.ndarray = field(repr=False)
    target_speed: np.ndarray | None = field(default=None, repr=False)
    feet: np.ndarray | None = field(default=None, repr=False)


@dataclass(frozen=True)
class PreviewRequest:
    """The motions of map samples for small previews: ``ws`` (N, D) W or (N, L, D) W+ as given (no
    truncation), ``keys`` (N,) the map indices they belong to (handed back), ``n_frames`` kept."""

    kind: ClassVar[str] = "preview"
    ws: np.ndarray = field(repr=False)
    keys: tuple = ()
    n_frames: int = 64


@dataclass(frozen=True)
class PinRequest:
    """Refit the shown main character's W+ ``w_plus`` (L, D) (after ψ and edits) so that it meets every
    pin of ``pins`` (dicts {frame, joint name, target [x, y, z] metres}, earlier pins included) with
    ``steps`` Adam steps; ``spec`` (motion_spec) says how the W+ was made from the latent (ψ, edits)."""

    kind: ClassVar[str] = "pin"
    w_plus: np.ndarray = field(repr=False)
    pins: tuple = ()
    steps: int = P.PIN_STEPS.default
    spec: dict = field(default_factory=dict)


REQUEST_TYPES = {c.kind: c for c in (LoadRequest, MotionRequest, MapRequest, ImportRequest, ExportRequest,
                                     CurveRequest, DirectionsRequest, ExtendRequest, PreviewRequest, PinRequest)}


def expect(kind: str, payload):
    """payload when it is job ``kind``'s request type, else a ModiError naming both."""
    want = REQUEST_TYPES[kind]
    if not isinstance(payload, want):
        raise ModiError(f"worker: a {kind!r} job takes a {want.__name__}, got {type(payload).__name__}")
    return payload


# ---------------------------------------------------------------------------------- results
@dataclass
class DirectionSet:
    """What the UI shows of a directions file (pure numpy; the normals stay in the worker too)."""

    path: str
    names: list
    attrs: dict  # name -> attribute scored for it (ortho variants score their base attribute)
    radius: dict  # name -> edit radius (slider / curve range)
    val_accuracy: dict
    remaining_accuracy: dict
    n_train: dict
    cosine: np.ndarray  # (K, K) in the order of names
    normals: dict = field(repr=False, default_factory=dict)  # name -> (D,) float32
    suggested_slots: dict = field(default_factory=dict)  # name -> inclusive [lo, hi] from `modi directions --check`
    kinds: dict = field(default_factory=dict)  # name -> 'svm' | 'gradient' | 'path' | 'ortho' (direction_kind)
    note: str = ""  # e.g. fitted for another checkpoint hash
    seconds: float = 0.0


@dataclass
class ModelInfo:
    path: str
    hash: str
    names: list
    parents: np.ndarray
    feet: tuple
    n_latent: int
    latent_dim: int
    iteration: int | None
    rest: np.ndarray  # (J, 3) metres: the skeleton's rest pose (zero rotations)
    directions: DirectionSet | None = None  # the directions beside the checkpoint
    directions_note: str = ""  # why there are none
    offsets: np.ndarray | None = None  # (J, 3) bone offsets, skeleton units (the UI's IK preview of a pin)
    unit_to_metre: float = 0.01


@dataclass
class MotionResult:
    """What the scene needs: joints (B, T, J, 3) metres, contacts (B, T, 2), placement (B, 2) XZ
    metres, frame offsets (B,), roles (B,) ('main', 'agent', 'ghost A', 'psi=0.70'...), the W+ used
    (B, L, D) and the pre-truncation main W+ (L, D)."""

    spec: dict
    joints: np.ndarray
    contacts: np.ndarray
    positions: np.ndarray
    offsets: np.ndarray
    roles: list
    w_plus: np.ndarray
    main_w: np.ndarray
    batch: MotionBatch | None = None  # for BVH export
    seconds: float = 0.0
    notes: list = field(default_factory=list)
    version: int = 0
    scores: dict = field(default_factory=dict)  # attribute -> live score of the main character
    endless: bool = False  # continuous playback extends it (explorer.continuous); frames never wrap
    feet: np.ndarray | None = None  # (B, 2, S) foot planting's state at frame MotionStream.KEPT (clean feet on)

    @property
    def n_frames(self) -> int:
        return int(self.joints.shape[1])


@dataclass
class ExtendResult:
    """Frames [start, start + n) of the motion ``spec``: raw (B, E, 4, n), joints (B, n, J, 3)
    metres on the trajectory so far, contacts (B, n, 2), ``feet`` the foot planting's state after
    them (None when the request had none)."""

    spec: dict
    start: int
    raw: np.ndarray = field(repr=False)
    joints: np.ndarray = field(repr=False)
    contacts: np.ndarray = field(repr=False)
    target_speed: np.ndarray = field(repr=False)
    seconds: float = 0.0
    feet: np.ndarray | None = field(default=None, repr=False)


@dataclass
class PreviewResult:
    """Joint positions (N, T, J, 3) float32 metres of the request's motions (``keys`` in its order),
    the skeleton's ``parents`` (J,) and the job's seconds."""

    keys: tuple
    joints: np.ndarray = field(repr=False)
    parents: np.ndarray = field(repr=False)
    seconds: float = 0.0


@dataclass
class PinJobResult:
    """A pin's refit: ``w`` the latent's new W+ (base64 like ``Latent.w``: before ψ and edits), ``pins``
    as requested, ``joints`` (T, J, 3) metres the main character as the motion job will show it,
    per-pin errors (cm) after the touch-up and of the generator alone, the other joints' mean change."""

    w: str
    pins: tuple
    joints: np.ndarray = field(repr=False)
    errors_cm: list = field(default_factory=list)
    generator_errors_cm: list = field(default_factory=list)
    other_change_cm: float = 0.0
    steps: int = 0
    seconds: float = 0.0
    w_plus: np.ndarray | None = field(default=None, repr=False)  # (L, D) the shown W+ (after ψ and edits)


@dataclass
class MapResult:
    data: MapData
    stage: str  # 'pca' (labels may be pending), 'clusters', 'final'
    clustered: bool
    from_cache: bool = False
    cache_path: str = ""
    motion: object = None  # explorer.map_colours.MapMotion of the same samples, once known
    motion_pending: bool = False  # the samples' motions are being synthesised and classified
    nmi: dict = field(default_factory=dict)  # space -> NMI of its K-means clusters with predicted actions


@dataclass
class ClipInfo:
    path: str
    name: str
    n_frames: int  # at 30 fps (after resampling)
    source_frames: int
    source_fps: float

    @property
    def max_start(self) -> int:
        return max(self.n_frames - IMPORT_WINDOW, 0)


@dataclass
class ImportResult:
    info: ClipInfo
    start: int
    w_plus: np.ndarray | None  # (L, D) float32; None when only the clip was read
    method: str = ""  # 'encoder' | 'optimisation'
    encoder: str = ""  # the encoder file used
    note: str = ""  # why the fallback was taken, etc.
    seconds: float = 0.0
    fit: dict | None = None  # how closely G(W+) matches the window (explorer.imports.fit_errors)


@dataclass
class CurveResult:
    """A direction's response curve: the score of attribute ``attr`` at each step in ``alphas``."""

    name: str
    attr: str
    alphas: np.ndarray
    scores: np.ndarray
    slots: list  # the W+ slots edited, inclusive [lo, hi]
    key: str = ""  # the request's key
