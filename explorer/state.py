"""Everything on screen as one dataclass tree, with JSON load/save and validation.

The state is pure data (no model, no GL): widgets read it, the controller alone changes it, the
worker and the scene builder consume it.  Latents are stored self-contained: an integer seed and/or
a W vector (base64 of little-endian float32; D values = one W, L·D values = a W+, slot-major, e.g.
an imported BVH's encoding), so a saved file reproduces the same motion.  An imported BVH is kept as
its path + window start + view mode (the original is re-read from the file to be shown beside the
reconstruction); edits are direction name -> step along the direction, on a W+ slot range.

    s = ExplorerState()
    s.psi = 0.5
    save_state(s, "view.json")
    assert load_state("view.json") == s
"""

from __future__ import annotations

import base64
import json
import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from modi import ModiError, atomic_write_text

from . import params as P

STATE_VERSION = 2  # 2: imported BVH, edit; version-1 files load with neither
VIEWS = ("single", "interp", "mix", "psi_strip", "compare")
LAYOUTS = ("grid", "circle", "random")
SHAPES = ("stick", "skinned")
METHODS = ("umap", "tsne", "pca")
CLICK_ACTIONS = ("current", "A", "B")
INTERP_METHODS = ("lerp", "slerp")
IMPORT_VIEWS = ("side_by_side", "overlay", "hidden")  # how the imported original is shown


class StateError(ModiError):
    """A state file or value is malformed (the message names the field)."""


def encode_w(w) -> str:
    """(D,) float array -> base64 of float32 little-endian bytes."""
    a = np.ascontiguousarray(np.asarray(w, dtype="<f4").reshape(-1))
    return base64.b64encode(a.tobytes()).decode("ascii")


def decode_w(text: str, where: str = "w") -> np.ndarray:
    """Inverse of encode_w; raises StateError on bad input."""
    try:
        raw = base64.b64decode(text.encode("ascii"), validate=True)
    except Exception as exc:
        raise StateError(f"{where}: not valid base64 ({exc})") from exc
    if len(raw) == 0 or len(raw) % 4:
        raise StateError(f"{where}: {len(raw)} bytes is not a whole number of float32 values")
    w = np.frombuffer(raw, dtype="<f4").astype(np.float32)
    if not np.all(np.isfinite(w)):
        raise StateError(f"{where}: contains NaN or infinity")
    return w


@dataclass
class Latent:
    """One latent: W (base64) wins over seed when both are set; map_index/map_xy say where it
    came from on the map (for markers); label is a human description."""

    seed: int | None = P.SEED.default
    w: str | None = None
    map_index: int | None = None
    map_xy: list | None = None
    cluster: int | None = None  # the map cluster it belongs to (colours the character)
    label: str = f"seed {P.SEED.default}"
    pins: list | None = None  # joint pins {"frame", "joint" (name), "target" [x, y, z] m}: explorer.manipulation

    def has_value(self) -> bool:
        return self.w is not None or self.seed is not None


@dataclass
class Interp:
    a: Latent | None = None
    b: Latent | None = None
    t: float = P.INTERP_T.default
    method: str = "lerp"  # 'lerp' in W | 'slerp' in Z (both endpoints need seeds)
    pingpong: bool = False
    period_s: float = P.PERIOD_S.default  # one 0 -> 1 -> 0 cycle of the ping-pong autoplay
    crossover: int = P.CROSSOVER.default  # style mixing: W+ slots [0, crossover) from A, the rest from B


@dataclass
class Crowd:
    n: int = P.CROWD_N.default
    layout: str = "grid"
    spacing: float = P.SPACING.default  # metres between neighbours
    jitter: float = P.JITTER.default  # sigma of the latent jitter around the shown W
    time_offsets: bool = True
    seed: int = P.CROWD_SEED.default
    members: list | None = None  # 'crowd from selection': the map indices shown, one character each (no jitter)
    members_w: str | None = None  # their W (base64, len(members)·D float32, row-major): no map needed


@dataclass
class Playback:
    frame: float = P.FRAME.default
    playing: bool = True
    speed: float = P.SPEED.default
    loop: bool = True
    continuous: bool = True  # endless motion: characters go on past the window (loop applies when off)


@dataclass
class Style:
    shape: str = "stick"
    clean_feet: bool = True  # feet planted while their contact is on (modi.apps.footplant)
    show_trail: bool = True
    show_contacts: bool = True
    show_ghosts: bool = True  # interpolation view: A and B as ghosts beside the blend
    follow: bool = True  # the camera moves along with the main character
    ui_scale: float = P.UI_SCALE.default


MAP_SPACES = ("w", "classifier", "attributes")  # what the map embeds: W, classifier features, attribute scores
MAP_COLOURS = ("cluster", "attribute", "action")  # what the points' colours show


@dataclass
class MapParams:
    n: int = P.MAP_N.default
    method: str = "umap"
    k: int = P.MAP_K.default
    space: str = "w"  # one of MAP_SPACES
    colour: str = "cluster"  # one of MAP_COLOURS
    colour_attribute: str = "root_speed"  # the attribute score shown when colour == 'attribute'
    selected: int | None = None
    hovered: int | None = None
    click_action: str = "current"  # what a map click sets: the current latent, A or B
    cluster: int | None = None  # 'play cluster': the cluster being cycled
    cluster_pos: int = P.CLUSTER_POS.default
    selection: list | None = None  # map indices selected with the box or the lasso
    filter_actions: list | None = None  # predicted-action names kept (None: every action)
    filter_attribute: str | None = None  # the attribute score filter_range applies to
    filter_range: list | None = None  # [lo, hi]: points whose score lies outside are filtered out
    gallery: bool = False  # the gallery window of the selection's motions is open


@dataclass
class Imported:
    """A BVH brought in by the user: 64 frames (30 fps) from window_start, encoded to W+ (``w``,
    base64 L·D floats, the same value as the current latent had when it was imported)."""

    path: str = ""  # absolute path of the BVH
    window_start: int = P.WINDOW_START.default  # first frame (at 30 fps) of the 64-frame window
    view_mode: str = "side_by_side"  # the original beside the reconstruction, overlaid as a ghost, or hidden
    w: str | None = None  # the window's W+
    method: str = ""  # 'encoder' | 'optimisation'
    label: str = ""


@dataclass
class Edit:
    """Semantic edits: W+ slots [slots[0], slots[1]] (inclusive; None = all) of every shown
    character move by sum(step · n) after truncation (n: the direction's vector, (D,) in W or one per
    W+ slot)."""

    steps: dict = field(default_factory=dict)  # direction name -> step (W units)
    slots: list | None = None
    selected: str | None = None  # the direction whose response curve is shown


@dataclass
class Compare:
    """View 'compare': the current latent beside the ``pinned`` Latents, all on one timeline."""

    pinned: list = field(default_factory=list)  # Latent, at most P.COMPARE_PINS.hi


@dataclass
class Plot:
    """The plot over time: is it open, which quantities (``explorer.curves_over_time.is_quantity``),
    and the joint whose speed is plotted (a joint name; '' = the right hand, else the last joint)."""

    open: bool = False
    quantities: list = field(default_factory=lambda: ["joint_speed"])
    joint: str = ""


@dataclass
class ExplorerState:
    version: int = STATE_VERSION
    checkpoint: str = ""
    checkpoint_hash: str = ""
    view: str = "single"
    latent: Latent = field(default_factory=Latent)
    psi: float = P.PSI.default
    psi_strip: list = field(default_factory=lambda: list(P.PSI_STRIP))
    interp: Interp = field(default_factory=Interp)
    crowd: Crowd = field(default_factory=Crowd)
    camera: dict | None = None  # OrbitCamera.to_dict(); None = frame the motion automatically
    playback: Playback = field(default_factory=Playback)
    style: Style = field(default_factory=Style)
    map: MapParams = field(default_factory=MapParams)
    imported: Imported | None = None
    edit: Edit = field(default_factory=Edit)
    compare: Compare = field(default_factory=Compare)
    plot: Plot = field(default_factory=Plot)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d) -> "ExplorerState":
        if not isinstance(d, dict):
            raise StateError(f"state must be a JSON object, got {type(d).__name__}")
        if "version" not in d:
            raise StateError("state has no 'version' field (is this an explorer state file?)")
        v = d["version"]
        if not isinstance(v, int) or v < 1:
            raise StateError(f"version: expected a positive integer, got {v!r}")
        if v > STATE_VERSION:
            raise StateError(f"version {v} was written by a newer explorer (this one reads {STATE_VERSION})")
        s = _build(cls, d, "state")
        s.version = STATE_VERSION  # older versions lack only fields that have defaults
        validate(s)
        return s

    def copy(self) -> "ExplorerState":
        return ExplorerState.from_dict(json.loads(json.dumps(self.to_dict())))


_NESTED = {"latent": Latent, "a": Latent, "b": Latent, "interp": Interp, "crowd": Crowd,
           "playback": Playback, "style": Style, "map": MapParams,
           "imported": Imported, "edit": Edit, "compare": Compare, "plot": Plot}
_LATENT_LISTS = ("pinned",)  # fields holding a list of Latent objects


def _build(cls, d: dict, where: str):
    if not isinstance(d, dict):
        raise StateError(f"{where}: expected an object, got {type(d).__name__}")
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise StateError(f"{where}: unknown field(s) {', '.join(unknown)}")
    kw = {}
    for name, value in d.items():
        sub = _NESTED.get(name)
        if sub is not None and value is not None:
            value = _build(sub, value, f"{where}.{name}")
        elif name in _LATENT_LISTS and isinstance(value, list):
            value = [_build(Latent, x, f"{where}.{name}[{i}]") for i, x in enumerate(value)]
        kw[name] = value
    return cls(**kw)


# ---------------------------------------------------------------------------------- validation
def _num(where: str, v, lo: float, hi: float, integer: bool = False):
    ok_type = isinstance(v, int) if integer else isinstance(v, (int, float))
    if isinstance(v, bool) or not ok_type or (isinstance(v, float) and not math.isfinite(v)):
        raise StateError(f"{where}: expected {'an integer' if integer else 'a number'}, got {v!r}")
    if not lo <= v <= hi:
        raise StateError(f"{where}: {v!r} is outside [{lo}, {hi}]")


def _param(where: str, v, p: P.Param, optional: bool = False) -> None:
    """v is a value of parameter p (or None when optional)."""
    if not (optional and v is None):
        _num(where, v, p.lo, p.hi, p.integer)


def _choice(where: str, v, options) -> None:
    if v not in options:
        raise StateError(f"{where}: {v!r} is not one of {', '.join(options)}")


def _flag(where: str, v) -> None:
    if not isinstance(v, bool):
        raise StateError(f"{where}: expected true/false, got {v!r}")


def _opt_int(where: str, v, lo=0, hi=2**63 - 1) -> None:
    if v is not None:
        _num(where, v, lo, hi, integer=True)


def _latent(where: str, lat: Latent | None, required: bool) -> None:
    if lat is None:
        if required:
            raise StateError(f"{where}: missing")
        return
    _param(f"{where}.seed", lat.seed, P.SEED, optional=True)
    if lat.w is not None:
        if not isinstance(lat.w, str):
            raise StateError(f"{where}.w: expected a base64 string, got {type(lat.w).__name__}")
        decode_w(lat.w, f"{where}.w")
    if not lat.has_value():
        raise StateError(f"{where}: needs a seed or a w")
    _opt_int(f"{where}.map_index", lat.map_index)
    _param(f"{where}.cluster", lat.cluster, P.CLUSTER, optional=True)
    if lat.map_xy is not None and (not isinstance(lat.map_xy, (list, tuple)) or len(lat.map_xy) != 2):
        raise StateError(f"{where}.map_xy: expected [x, y], got {lat.map_xy!r}")
    if not isinstance(lat.label, str):
        raise StateError(f"{where}.label: expected a string")
    _pins(f"{where}.pins", lat.pins)


def _pins(where: str, pins) -> None:
    """None or a list of at most P.PINS.hi pins {"frame": int, "joint": name, "target": [x, y, z]}."""
    if pins is None:
        return
    if not isinstance(pins, list) or len(pins) > P.PINS.hi:
        raise StateError(f"{where}: expected a list of at most {P.PINS.hi} pins or null, got {pins!r}")
    for i, pin in enumerate(pins):
        at = f"{where}[{i}]"
        if not isinstance(pin, dict) or set(pin) != {"frame", "joint", "target"}:
            raise StateError(f"{at}: expected {{frame, joint, target}}, got {pin!r}")
        _num(f"{at}.frame", pin["frame"], 0, P.FRAME.hi, integer=True)
        if not isinstance(pin["joint"], str) or not pin["joint"]:
            raise StateError(f"{at}.joint: expected a joint name, got {pin['joint']!r}")
        t = pin["target"]
        if not isinstance(t, list) or len(t) != 3:
            raise StateError(f"{at}.target: expected [x, y, z] metres, got {t!r}")
        for k, v in enumerate(t):
            _num(f"{at}.target[{k}]", v, -1e4, 1e4)


def _map_colouring(m: MapParams) -> None:
    """map.space, map.colour and map.colour_attribute (a name of modi.ATTRIBUTES or an alias)."""
    from modi import ATTRIBUTE_ALIASES, ATTRIBUTES

    _choice("map.space", m.space, MAP_SPACES)
    _choice("map.colour", m.colour, MAP_COLOURS)
    if not isinstance(m.colour_attribute, str) or (m.colour_attribute not in ATTRIBUTES
                                                   and m.colour_attribute not in ATTRIBUTE_ALIASES):
        raise StateError(f"map.colour_attribute: {m.colour_attribute!r} is not an attribute; known: "
                         f"{', '.join(ATTRIBUTES)}")


def validate(s: ExplorerState) -> ExplorerState:
    """Raise StateError naming the first bad field; returns s."""
    if s.version != STATE_VERSION:
        raise StateError(f"version: expected {STATE_VERSION}, got {s.version!r}")
    for name, part in (("interp", Interp), ("crowd", Crowd), ("playback", Playback), ("style", Style),
                       ("map", MapParams), ("edit", Edit), ("compare", Compare), ("plot", Plot)):
        if not isinstance(getattr(s, name), part):
            raise StateError(f"{name}: expected an object, got {type(getattr(s, name)).__name__}")
    for name in ("checkpoint", "checkpoint_hash"):
        if not isinstance(getattr(s, name), str):
            raise StateError(f"{name}: expected a string")
    _choice("view", s.view, VIEWS)
    _latent("latent", s.latent, True)
    _param("psi", s.psi, P.PSI)
    count = P.PSI_STRIP_COUNT
    if not isinstance(s.psi_strip, list) or not count.lo <= len(s.psi_strip) <= count.hi:
        raise StateError(f"psi_strip: expected a list of {count.lo}-{count.hi} values, got {s.psi_strip!r}")
    for i, p in enumerate(s.psi_strip):
        _param(f"psi_strip[{i}]", p, P.PSI)
    it = s.interp
    _latent("interp.a", it.a, False)
    _latent("interp.b", it.b, False)
    _param("interp.t", it.t, P.INTERP_T)
    _choice("interp.method", it.method, INTERP_METHODS)
    _flag("interp.pingpong", it.pingpong)
    _param("interp.period_s", it.period_s, P.PERIOD_S)
    _param("interp.crossover", it.crossover, P.CROSSOVER)
    c = s.crowd
    _param("crowd.n", c.n, P.CROWD_N)
    _choice("crowd.layout", c.layout, LAYOUTS)
    _param("crowd.spacing", c.spacing, P.SPACING)
    _param("crowd.jitter", c.jitter, P.JITTER)
    _flag("crowd.time_offsets", c.time_offsets)
    _param("crowd.seed", c.seed, P.CROWD_SEED)
    _crowd_members(c)
    if s.camera is not None:
        if not isinstance(s.camera, dict):
            raise StateError("camera: expected an object or null")
        tgt = s.camera.get("target", [0, 0, 0])
        if not isinstance(tgt, (list, tuple)) or len(tgt) != 3:
            raise StateError(f"camera.target: expected [x, y, z], got {tgt!r}")
        for k, v in s.camera.items():
            for x in (v if k == "target" else [v]):
                _num(f"camera.{k}", x, -1e6, 1e6)
    p = s.playback
    _param("playback.frame", p.frame, P.FRAME)
    _flag("playback.playing", p.playing)
    _param("playback.speed", p.speed, P.SPEED)
    _flag("playback.loop", p.loop)
    _flag("playback.continuous", p.continuous)
    st = s.style
    _choice("style.shape", st.shape, SHAPES)
    for name in ("clean_feet", "show_trail", "show_contacts", "show_ghosts", "follow"):
        _flag(f"style.{name}", getattr(st, name))
    _param("style.ui_scale", st.ui_scale, P.UI_SCALE)
    m = s.map
    _param("map.n", m.n, P.MAP_N)
    _choice("map.method", m.method, METHODS)
    _param("map.k", m.k, P.MAP_K)
    _opt_int("map.selected", m.selected)
    _opt_int("map.hovered", m.hovered)
    _choice("map.click_action", m.click_action, CLICK_ACTIONS)
    _opt_int("map.cluster", m.cluster)
    _param("map.cluster_pos", m.cluster_pos, P.CLUSTER_POS)
    _map_colouring(m)
    _map_selection(m)
    im = s.imported
    if im is not None:
        if not isinstance(im.path, str) or not im.path:
            raise StateError("imported.path: expected a file name")
        _param("imported.window_start", im.window_start, P.WINDOW_START)
        _choice("imported.view_mode", im.view_mode, IMPORT_VIEWS)
        if im.w is not None:
            if not isinstance(im.w, str):
                raise StateError("imported.w: expected a base64 string")
            decode_w(im.w, "imported.w")
        for name in ("method", "label"):
            if not isinstance(getattr(im, name), str):
                raise StateError(f"imported.{name}: expected a string")
    e = s.edit
    if not isinstance(e.steps, dict):
        raise StateError("edit.steps: expected an object {direction: step}")
    for k, v in e.steps.items():
        if not isinstance(k, str) or not k:
            raise StateError(f"edit.steps: direction names must be strings, got {k!r}")
        _param(f"edit.steps.{k}", v, P.EDIT_STEP)
    if e.slots is not None:
        if not isinstance(e.slots, (list, tuple)) or len(e.slots) != 2:
            raise StateError(f"edit.slots: expected [from, to] or null, got {e.slots!r}")
        _param("edit.slots[0]", e.slots[0], P.EDIT_SLOT)
        _param("edit.slots[1]", e.slots[1], P.EDIT_SLOT)
        if e.slots[0] > e.slots[1]:
            raise StateError(f"edit.slots: from {e.slots[0]} is after to {e.slots[1]}")
    if e.selected is not None and not isinstance(e.selected, str):
        raise StateError("edit.selected: expected a direction name or null")
    _compare(s.compare)
    _plot(s.plot)
    return s


def _compare(c: Compare) -> None:
    """compare.pinned: a list of at most P.COMPARE_PINS.hi valid latents."""
    n = P.COMPARE_PINS.hi
    if not isinstance(c.pinned, list) or len(c.pinned) > n:
        raise StateError(f"compare.pinned: expected a list of at most {n} latents, got {c.pinned!r}")
    for i, lat in enumerate(c.pinned):
        if not isinstance(lat, Latent):
            raise StateError(f"compare.pinned[{i}]: expected a latent object")
        _latent(f"compare.pinned[{i}]", lat, True)


def _plot(p: Plot) -> None:
    """plot.open, plot.quantities (distinct known names, at most P.PLOT_QUANTITIES.hi), plot.joint."""
    from .curves_over_time import is_quantity, quantity_names

    _flag("plot.open", p.open)
    n = P.PLOT_QUANTITIES.hi
    if not isinstance(p.quantities, list) or len(p.quantities) > n or len(set(map(str, p.quantities))) < len(
            p.quantities):
        raise StateError(f"plot.quantities: expected a list of at most {n} different names, got {p.quantities!r}")
    for i, q in enumerate(p.quantities):
        if not isinstance(q, str) or not is_quantity(q):
            raise StateError(f"plot.quantities[{i}]: {q!r} is not one of {', '.join(quantity_names())}")
    if not isinstance(p.joint, str):
        raise StateError(f"plot.joint: expected a joint name, got {p.joint!r}")


def _index_list(where: str, v, max_len: int) -> None:
    """v is None or a list of at most max_len distinct non-negative integers."""
    if v is None:
        return
    if not isinstance(v, list) or len(v) > max_len:
        raise StateError(f"{where}: expected a list of at most {max_len} map indices or null")
    for i, x in enumerate(v):
        _opt_int(f"{where}[{i}]", x)
    if len(set(v)) < len(v):
        raise StateError(f"{where}: map indices repeat")


def _crowd_members(c: Crowd) -> None:
    """crowd.members (1..CROWD_N.hi map indices, as many as crowd.n) and their W crowd.members_w."""
    _index_list("crowd.members", c.members, P.CROWD_N.hi)
    if (c.members is None) != (c.members_w is None):
        raise StateError("crowd.members and crowd.members_w: set both or neither")
    if c.members is None:
        return
    if not c.members or len(c.members) != c.n:
        raise StateError(f"crowd.members: {len(c.members)} members for a crowd of {c.n}")
    if not isinstance(c.members_w, str):
        raise StateError("crowd.members_w: expected a base64 string")
    if len(decode_w(c.members_w, "crowd.members_w")) % len(c.members):
        raise StateError(f"crowd.members_w: not one W per member ({len(c.members)})")


def _map_selection(m: MapParams) -> None:
    """map.selection, map.gallery and the filters (action names, an attribute range [lo, hi])."""
    from modi import ATTRIBUTE_ALIASES, ATTRIBUTES

    _index_list("map.selection", m.selection, P.MAP_N.hi)
    _flag("map.gallery", m.gallery)
    if m.filter_actions is not None and (not isinstance(m.filter_actions, list)
                                         or not all(isinstance(a, str) for a in m.filter_actions)):
        raise StateError(f"map.filter_actions: expected a list of action names or null, got {m.filter_actions!r}")
    a = m.filter_attribute
    if a is not None and (not isinstance(a, str) or (a not in ATTRIBUTES and a not in ATTRIBUTE_ALIASES)):
        raise StateError(f"map.filter_attribute: {a!r} is not an attribute; known: {', '.join(ATTRIBUTES)}")
    r = m.filter_range
    if r is None:
        return
    if a is None:
        raise StateError("map.filter_range: needs map.filter_attribute")
    if not isinstance(r, list) or len(r) != 2:
        raise StateError(f"map.filter_range: expected [lo, hi], got {r!r}")
    for i, x in enumerate(r):
        _num(f"map.filter_range[{i}]", x, -1e12, 1e12)
    if r[0] > r[1]:
        raise StateError(f"map.filter_range: lo {r[0]} is above hi {r[1]}")


# ---------------------------------------------------------------------------------- files
def save_state(state: ExplorerState, path) -> Path:
    """Validate and write state as JSON atomically (temp file in the same folder + os.replace)."""
    validate(state)
    path = Path(path)
    atomic_write_text(path, json.dumps(state.to_dict(), indent=1) + "\n")
    return path


def load_state(path) -> ExplorerState:
    """Read and validate a state file; StateError names the file and the bad field."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise StateError(f"{path}: no such state file") from None
    except OSError as exc:
        raise StateError(f"{path}: cannot read ({exc})") from exc
    except UnicodeDecodeError as exc:
        raise StateError(f"{path}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise StateError(f"{path}: not valid JSON (line {exc.lineno}: {exc.msg})") from exc
    except RecursionError:
        raise StateError(f"{path}: not a state file (JSON nested too deeply)") from None
    except ValueError as exc:  # e.g. an integer of more digits than Python converts
        raise StateError(f"{path}: not valid JSON ({exc})") from exc
    try:
        return ExplorerState.from_dict(data)
    except StateError as exc:
        raise StateError(f"{path}: {exc}") from exc
    except TypeError as exc:
        raise StateError(f"{path}: {exc}") from exc
