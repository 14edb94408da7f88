"""The only place that turns UI intents into State changes and Worker requests.

Widgets, keyboard shortcuts, test scripts and the headless CLI all call these methods; ``update(dt)``
(once per UI frame) collects worker results, advances playback and submits a new motion request
whenever the motion-relevant part of the state changed.  Pure logic: no GL, no window.
Camera, file, BVH-import and edit intents are objects of their own: ``ctl.camera``, ``ctl.files``,
``ctl.imports``, ``ctl.edits`` (see ``intents.py``); pinning for the compare view and the plot over
time are ``ctl.compare``.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from modi import ModiError

from . import mapgeo
from . import params as P
from .camera_intents import CameraIntents
from .compare_intents import CompareIntents
from .continuous import ContinuousPlayback
from .edit_intents import EditIntents
from .file_intents import FileIntents
from .import_intents import ImportIntents
from .latents import motion_spec
from .manipulation import PinIntents
from .previews import Previews
from .requests import LoadRequest, MapRequest, ModelInfo, MotionRequest, MotionResult
from .scene_build import FPS, Skeleton
from .selection_intents import SelectionIntents
from .state import ExplorerState, Latent, StateError, encode_w, validate
from .worker import Worker

if TYPE_CHECKING:
    from modi import MapData

N_LATENT = 14  # W+ slots assumed before a checkpoint is in


def describe_latent(lat: Latent | None, imported=None) -> str:
    """e.g. 'map sample 123 (cluster 4)', 'seed 5', 'the reconstruction of walk.bvh [0-63] (encoder)'."""
    if lat is None:
        return "nothing"
    if imported is not None and lat.w is not None and lat.w == imported.w:
        return f"the reconstruction of {imported.label}"
    if lat.map_index is not None:
        return f"map sample {lat.map_index}" + (f" (cluster {lat.cluster})" if lat.cluster is not None else "")
    return lat.label or (f"seed {lat.seed}" if lat.seed is not None else "a W")


def describe_shown(state: ExplorerState) -> str:
    """What the state's motion is, in words (what the status line says once it is shown); sliders
    that only move it (ψ, t, edit steps) leave the words alone."""
    it, im = state.interp, state.imported
    a, b = describe_latent(it.a, im), describe_latent(it.b, im)
    what = {"interp": f"the {it.method} interpolation from A ({a}) to B ({b})",
            "mix": f"a style mix: slots 0..{it.crossover - 1} from A ({a}), the rest from B ({b})",
            "psi_strip": f"a ψ strip of {describe_latent(state.latent, im)}",
            "compare": f"{describe_latent(state.latent, im)} beside {len(state.compare.pinned)} pinned"
            }.get(state.view)
    what = what or describe_latent(state.latent, im)
    if state.crowd.members and state.view == "single":
        what = f"a crowd of {len(state.crowd.members)} selected map samples"
    elif state.crowd.n > 1 and state.view not in ("psi_strip", "compare"):
        what += f" in a crowd of {state.crowd.n}"
    if any(state.edit.steps.values()):
        what += ", edited"
    return what


class Controller:
    """Every intent and the frame update (see the module docstring); camera, file, import and edit
    intents are ``camera``, ``files``, ``imports`` and ``edits``."""

    def __init__(self, state: ExplorerState | None = None, worker: Worker | None = None, want_map: bool = True):
        self.state = state or ExplorerState()
        self.worker = worker
        self.want_map = want_map  # False headless: no map, no response curves
        self.model_info: ModelInfo | None = None
        self.skeleton: Skeleton | None = None
        self.motion: MotionResult | None = None  # the shown motion
        self.stream = ContinuousPlayback(self)
        self.map: MapData | None = None
        self.map_stage = ""  # '', 'pca', 'clusters', 'final'
        self.map_from_cache = False
        self.errors: list[str] = []  # not yet shown in the error popup
        self.messages: list[str] = []  # status-bar history
        self.aspect = 16 / 9  # of the 3D view
        self.shown_what = ""  # what the shown motion is (the last "showing ..." note)
        self.last_click_latency: float | None = None  # seconds from a click to its motion
        self._spec: dict | None = None  # the motion spec last requested
        self._motion_version = self._shown_version = 0
        self._requested_what: dict[int, str] = {}  # motion version -> describe_shown() when requested
        self._map_version = 0
        self._map_request: MapRequest | None = None
        self._click_t: float | None = None
        self._phase = 0.0  # of the ping-pong autoplay
        self._geo = mapgeo.Projector()
        self.camera = CameraIntents(self)
        self.imports = ImportIntents(self)
        self.edits = EditIntents(self)
        self.files = FileIntents(self, self.imports, self.edits)
        self.compare = CompareIntents(self)
        self.selection = SelectionIntents(self)  # box / lasso selection, filters, crowd from selection
        self.previews = Previews(self)  # small looping motions of map samples (tooltip, gallery)
        self.pins = PinIntents(self)  # direct manipulation: joint pins, undo / redo (explorer.manipulation)

    # ------------------------------------------------------------------ messages
    def error(self, msg: str) -> None:
        self.errors.append(str(msg))
        self.messages.append("error: " + str(msg))

    def note(self, msg: str) -> None:
        self.messages.append(str(msg))

    @property
    def status(self) -> str:
        """The newest message; a newly shown motion adds "showing ..." (``describe_shown``)."""
        return self.messages[-1] if self.messages else ""

    @property
    def n_latent(self) -> int:
        """W+ slots of the loaded checkpoint."""
        return self.model_info.n_latent if self.model_info else N_LATENT

    # ------------------------------------------------------------------ lifecycle
    def load_checkpoint(self, path) -> None:
        path = str(path)
        if not Path(path).is_file():
            self.error(f"{path}: no such checkpoint")
            return
        self.state.checkpoint = path
        self.worker.submit_request(LoadRequest(path))
        self.note(f"loading {Path(path).name}")

    def update(self, dt: float = 0.0) -> None:
        """Once per UI frame: results in, playback forward, requests out."""
        if self.worker is not None:
            for r in self.worker.poll():
                self._on_result(r)
        self._advance(dt)
        self.stream.request()
        self.files.poll_video()
        self.imports.request_clip_info()
        self.request_motion()
        self.edits.request_curve()
        self.previews.request()

    def _on_result(self, r) -> None:
        if r.kind == "worker":  # the model process died and was started again (explorer.process_worker)
            self.error(r.error)
            return
        if r.kind == "load":
            if r.error:
                self.error(r.error)
                if self.model_info is not None:  # the previous model still runs: the state names it again
                    self.state.checkpoint, self.state.checkpoint_hash = self.model_info.path, self.model_info.hash
                return
            info = r.value
            old = self.state.checkpoint_hash
            self.model_info = info
            self.skeleton = Skeleton(info.names, info.parents, info.feet, info.rest)
            self.state.checkpoint, self.state.checkpoint_hash = info.path, info.hash
            if old and old != info.hash:
                self.note(f"note: the state was saved with checkpoint {old}, now showing {info.hash}")
            self.motion, self.map, self.map_stage, self._spec = None, None, "", None
            self.shown_what = ""  # the new checkpoint's first motion says what it shows
            self._geo.clear()
            self.previews.clear()
            self.note(f"loaded {Path(info.path).name} ({info.hash}, iteration {info.iteration})")
            self.edits.set_directions(info.directions, info.directions_note)
            self.imports.checkpoint_loaded(changed=bool(old and old != info.hash))
            self.request_map(force=True)
            if self.want_map:  # the window: the first pin should not pay for torch's optimiser imports
                self.pins.warm()
            return
        if self.model_info is not None and r.tag and r.tag != self.model_info.hash:
            return  # belongs to a previous checkpoint
        if r.kind == "motion":
            if r.error:
                if r.version >= self._motion_version:
                    self.error(r.error)
                    self._shown_version = max(self._shown_version, r.version)  # nothing newer is coming
            elif r.version > self._shown_version:
                self.motion, self._shown_version = r.value, r.version
                self.stream.reset(r.value)
                for n in r.value.notes:
                    self.note(n)
                self._note_shown(r.version)
                if self._click_t is not None:
                    self.last_click_latency = time.perf_counter() - self._click_t
                    self._click_t = None
        elif r.kind == "map" and r.version == self._map_version:
            if r.error:
                self.error(r.error)
                return
            self.map, self.map_stage, self.map_from_cache = r.value.data, r.value.stage, r.value.from_cache
            self._geo.set_map(self.map)
            self.previews.set_map(self.map)
            self._on_map_motion(r.value)
            if r.stage == "final":
                src = "from cache" if r.value.from_cache else "computed"
                self.note(f"map: {self.map.method} of {len(self.map.w)} latents {src} in {r.seconds:.1f} s")
        elif r.kind == "extend":
            self.stream.on_result(r)
        elif r.kind == "export":
            self.error(r.error) if r.error else self.note(f"exported {r.value}")
        elif r.kind == "import":
            self.imports.on_result(r)
        elif r.kind == "curve":
            self.edits.on_curve(r)
        elif r.kind == "directions":
            self.edits.on_directions(r)
        elif r.kind == "preview":
            self.previews.on_result(r)
        elif r.kind == "pin":
            self.pins.on_result(r)

    def request_motion(self, force: bool = False) -> None:
        if self.worker is None or self.model_info is None:
            return
        spec = motion_spec(self.state)
        if force or spec != self._spec:
            self._spec = spec
            self._motion_version = self.worker.submit_request(MotionRequest(spec))
            self._requested_what[self._motion_version] = describe_shown(self.state)

    def show_interim(self, motion: MotionResult) -> None:
        """Show ``motion`` now (made by another job: a pin's refit) and ask for the state's motion,
        which replaces it; motions requested before are dropped when they come."""
        self.motion = motion
        self.stream.reset(motion)
        self.request_motion(force=True)
        self._shown_version = max(self._shown_version, self._motion_version - 1)

    def _note_shown(self, version: int) -> None:
        """Say what the motion that just arrived shows, when that differs from what was shown."""
        what = self._requested_what.get(version, "")
        self._requested_what = {v: w for v, w in self._requested_what.items() if v > version}
        if what and what != self.shown_what:
            self.shown_what = what
            self.note(f"showing {what}")

    def refresh_motion(self) -> None:
        """The next update() asks for the motion again (e.g. edits may apply now)."""
        self._spec = None

    def request_map(self, force: bool = False) -> None:
        m = self.state.map
        req = MapRequest(m.n, m.method, m.k, m.space)
        if not self.want_map or self.worker is None or self.model_info is None or (
                req == self._map_request and not force):
            return
        self._map_request = req
        self._map_version = self.worker.submit_request(req)

    @property
    def click_time(self) -> float | None:
        """perf_counter() of the last latency-critical change (a map click, a new seed) whose
        motion has not arrived yet."""
        return self._click_t

    @property
    def motion_pending(self) -> bool:
        """A motion was requested and its result is not shown yet."""
        return self._shown_version < self._motion_version

    @property
    def busy(self) -> bool:
        return self.worker is not None and self.worker.busy()

    # ------------------------------------------------------------------ playback
    @property
    def n_frames(self) -> int:
        return self.motion.n_frames if self.motion is not None else 64

    def _advance(self, dt: float) -> None:
        p, it = self.state.playback, self.state.interp
        if it.pingpong and dt > 0:
            self._phase = (self._phase + dt / it.period_s) % 1.0
            it.t = round(1.0 - abs(1.0 - 2.0 * self._phase), 4)
            if self.state.view not in ("interp", "mix"):
                self.state.view = "interp"
        if not p.playing or dt <= 0:
            return
        n = self.n_frames
        f = p.frame + dt * FPS * p.speed
        if self.stream.active():
            p.frame = self.stream.hold_frame(f, dt)
            return
        if f >= n:
            if p.loop:
                f %= n
                self.next_in_cluster()
            else:
                f, p.playing = n - 1, False
        p.frame = float(f)

    def toggle_play(self) -> None:
        p = self.state.playback
        if not p.playing and not p.loop and p.frame >= self.n_frames - 1:
            p.frame = 0.0
        p.playing = not p.playing

    def step_frame(self, delta: int) -> None:
        p = self.state.playback
        p.playing = False
        f = int(np.floor(p.frame)) + int(delta)
        wrap = p.loop and not self.stream.active()
        p.frame = float(f % self.n_frames if wrap else P.FRAME.clamp(f, hi=self.n_frames - 1))

    def scrub(self, f: float) -> None:
        """Timeline drag: pause and show frame f."""
        self.state.playback.playing = False
        self.set_frame(f)

    def set_frame(self, f: float) -> None:
        self.state.playback.frame = P.FRAME.clamp(f, hi=self.n_frames - 1)

    def set_speed(self, s: float) -> None:
        self.state.playback.speed = P.SPEED.clamp(s)

    def set_loop(self, on: bool) -> None:
        self.state.playback.loop = bool(on)

    def set_continuous(self, on: bool) -> None:
        """Endless motion on or off; turned off, the motion loops (or stops) within its window."""
        p = self.state.playback
        p.continuous = bool(on)
        if self.motion is not None:
            self.motion.endless = False  # until the motion comes again: its window, a fresh stream
            self.refresh_motion()
            p.frame = float(min(p.frame, self.motion.n_frames - 1, 63))

    # ------------------------------------------------------------------ latents
    def mark_click(self) -> None:
        """Now is a latency-critical change (a map click, a new seed): see ``click_time``."""
        self._click_t = time.perf_counter()

    def _map_latent(self, i: int) -> Latent:
        m = self.map
        return Latent(seed=int(m.seeds[i]), w=encode_w(m.w[i]), map_index=int(i),
                      map_xy=[float(v) for v in m.coords[i]],
                      cluster=None if self.map_stage == "pca" else int(m.labels[i]),
                      label=f"map #{i} (seed {int(m.seeds[i])}, cluster {int(m.labels[i])})")

    def _apply(self, lat: Latent) -> None:
        """Put a latent where the map's click action says (current, A or B)."""
        action = self.state.map.click_action
        if action in ("A", "B"):
            self.set_endpoint(action, lat)
        else:
            self.state.latent = lat
            self.selection.clear_crowd()  # one sample again, not the selection's crowd
            if self.state.view not in ("single", "psi_strip", "compare"):
                self.state.view = "single"
        self.mark_click()

    def select_map_point(self, i: int, stop_cluster: bool = True) -> None:
        if self.map is None or not 0 <= int(i) < len(self.map.w):
            self.error(f"map point {i} does not exist")
            return
        self.state.map.selected = int(i)
        if stop_cluster:
            self.state.map.cluster = None
        self._apply(self._map_latent(int(i)))

    def click_map(self, xy, pick_radius: float = 0.0) -> None:
        """A click at map coordinates xy: on a point (within pick_radius) selects it, in empty
        space blends the W of the nearest samples (MapData.blend_at)."""
        if self.map is None:
            return
        xy = np.asarray(xy, np.float64).reshape(2)
        i = self.selection.pick(xy, pick_radius)  # filtered-out points are not pickable
        if i is not None:
            self.select_map_point(i)
            return
        w = self.map.blend_at(xy, k=8)
        self.state.map.selected, self.state.map.cluster = None, None
        self._apply(Latent(seed=None, w=encode_w(w), map_xy=[float(xy[0]), float(xy[1])],
                           label=f"blend at ({xy[0]:.2f}, {xy[1]:.2f})"))

    def hover_map(self, i: int | None) -> None:
        self.state.map.hovered = None if i is None else int(i)

    def set_seed(self, seed: int) -> None:
        seed = int(seed) % (P.SEED.hi + 1)
        self.state.latent = Latent(seed=seed, label=f"seed {seed}")
        self.state.map.selected = None
        self.mark_click()

    def set_w(self, w, label: str = "W") -> None:
        self.state.latent = Latent(seed=None, w=encode_w(np.asarray(w, np.float32)), label=label)
        self.mark_click()

    def set_psi(self, v: float) -> None:
        self.state.psi = P.PSI.clamp(v)

    def set_psi_strip(self, values) -> None:
        vals = [P.PSI.clamp(v) for v in values][:P.PSI_STRIP_COUNT.hi]
        if vals:
            self.state.psi_strip = vals

    def set_view(self, view: str) -> None:
        if view in ("interp", "mix") and (self.state.interp.a is None or self.state.interp.b is None):
            self.error("set both endpoints A and B first")
            return
        self.state.view = view

    def set_endpoint(self, which: str, value=None, *, seed: int | None = None, w=None,
                     map_index: int | None = None) -> None:
        """Endpoint 'A' or 'B' from a Latent, a seed, a W (D,) or a map index (None: the current
        latent)."""
        if which not in ("A", "B"):
            raise ModiError(f"endpoint must be 'A' or 'B', got {which!r}")
        if isinstance(value, Latent):
            lat = value
        elif map_index is not None:
            if self.map is None or not 0 <= map_index < len(self.map.w):
                self.error(f"map point {map_index} does not exist")
                return
            lat = self._map_latent(map_index)
        elif seed is not None:
            lat = Latent(seed=int(seed), label=f"seed {int(seed)}")
        elif w is not None:
            lat = Latent(seed=None, w=encode_w(np.asarray(w, np.float32)), label="W")
        else:
            lat = Latent(**vars(self.state.latent))
        setattr(self.state.interp, which.lower(), lat)

    def swap_endpoints(self) -> None:
        it = self.state.interp
        it.a, it.b = it.b, it.a

    def set_t(self, t: float) -> None:
        self.state.interp.t = P.INTERP_T.clamp(t)
        self.state.interp.pingpong = False

    def set_interp_method(self, method: str) -> None:
        if method not in ("lerp", "slerp"):
            raise ModiError(f"interpolation must be lerp or slerp, got {method!r}")
        self.state.interp.method = method

    def set_pingpong(self, on: bool) -> None:
        it = self.state.interp
        it.pingpong = bool(on)
        self._phase = it.t / 2.0

    def set_pingpong_period(self, seconds: float) -> None:
        self.state.interp.period_s = P.PERIOD_S.clamp(seconds)

    def set_crossover(self, k: int) -> None:
        self.state.interp.crossover = P.CROSSOVER.clamp(k, hi=self.n_latent)

    def set_crowd(self, **kw) -> None:
        if "n" in kw:
            self.selection.clear_crowd()  # a jittered crowd of that size instead of the selection's
        c = self.state.crowd
        for key, value in kw.items():
            if not hasattr(c, key):
                raise ModiError(f"crowd has no setting {key!r}")
            setattr(c, key, type(getattr(c, key))(value))
        c.n = P.CROWD_N.clamp(c.n)
        c.jitter = P.JITTER.clamp(c.jitter)
        c.spacing = P.SPACING.clamp(c.spacing)
        c.seed = P.CROWD_SEED.clamp(c.seed)

    def set_style(self, **kw) -> None:
        for key, value in kw.items():
            if not hasattr(self.state.style, key):
                raise ModiError(f"style has no setting {key!r}")
            if key == "follow":
                self.camera.set_follow(value)
            else:
                setattr(self.state.style, key, value)

    def accepts(self, trial: ExplorerState) -> bool:
        """Whether a changed copy of the state validates; its error is shown when it does not."""
        try:
            validate(trial)
        except StateError as exc:
            self.error(str(exc))
            return False
        return True

    def set_map_params(self, **kw) -> None:
        """n, method, k of the map (validated; a change requests a new map)."""
        trial = self.state.copy()
        for key, value in kw.items():
            if key not in ("n", "method", "k"):
                raise ModiError(f"map has no parameter {key!r}")
            setattr(trial.map, key, value)
        if not self.accepts(trial):
            return
        for key, value in kw.items():
            setattr(self.state.map, key, value)
        self.request_map()

    def set_click_action(self, action: str) -> None:
        """What a map click sets: 'current', 'A' or 'B'."""
        if action not in ("current", "A", "B"):
            raise ModiError(f"click action must be current, A or B, got {action!r}")
        self.state.map.click_action = action

    def stop_cluster(self) -> None:
        self.state.map.cluster = None

    def play_cluster(self, c: int) -> None:
        """Cycle through the members of cluster c, one per loop of the clip."""
        if self.map is None or len(self.map.members(c)) == 0:
            self.error(f"cluster {c} has no members")
            return
        self.state.map.cluster, self.state.map.cluster_pos = int(c), 0
        self.state.playback.loop = self.state.playback.playing = True
        self.state.playback.frame = 0.0
        self.select_map_point(int(self.map.members(c)[0]), stop_cluster=False)

    def next_in_cluster(self) -> None:
        """N: the next member of the cluster being played."""
        m = self.state.map
        if m.cluster is None or self.map is None:
            return
        members = self.map.members(m.cluster)
        if len(members):
            m.cluster_pos = (m.cluster_pos + 1) % len(members)
            self.select_map_point(int(members[m.cluster_pos]), stop_cluster=False)

    # ------------------------------------------------------------------ map colouring and space
    map_motion = None  # explorer.map_colours.MapMotion of the map's samples (None until measured)
    map_motion_pending = False  # the map job is synthesising and classifying them
    map_nmi: dict | None = None  # space -> NMI of its K-means clusters with the predicted actions
    _colouring = None  # (inputs, Colouring) of the last map_colouring()
    _colouring_version = 0  # +1 for every new Colouring

    def _on_map_motion(self, res) -> None:
        """Keep the samples' motion measurements while they still describe the shown map."""
        if res.motion is not None:
            self.map_motion = res.motion
        elif self.map_motion is not None and (self.map_motion.n != len(self.map.w) or self.model_info is None
                                              or self.map_motion.ckpt_hash != self.model_info.hash):
            self.map_motion = None
        self.map_motion_pending = bool(res.motion_pending)
        if res.nmi or res.motion is not None:
            self.map_nmi = dict(res.nmi)

    def set_map_colouring(self, mode: str, attribute: str | None = None) -> None:
        """Colour the map by 'cluster', 'attribute' (``attribute``: a score name) or 'action'; a pure
        recolour (no job)."""
        trial = self.state.copy()
        trial.map.colour = mode
        if attribute is not None:
            trial.map.colour_attribute = attribute
        if not self.accepts(trial):
            return
        self.state.map.colour, self.state.map.colour_attribute = trial.map.colour, trial.map.colour_attribute

    def set_map_space(self, space: str) -> None:
        """Build the map on 'w', 'classifier' (the classifier's features of the motions) or 'attributes'."""
        mm = self.map_motion
        if space == "classifier" and mm is not None and not mm.has_actions:
            self.error(f"no map of classifier features: {mm.note or 'no classifier'}")
            return
        trial = self.state.copy()
        trial.map.space = space
        if not self.accepts(trial):
            return
        self.state.map.space = space
        self.request_map()

    def map_colouring(self):
        """The shown map's Colouring (colours, legend, cluster labels) for the state's choice; cached."""
        from modi import ATTRIBUTE_ALIASES

        from .map_colours import colouring

        if self.map is None:
            return None
        m = self.state.map
        attr = ATTRIBUTE_ALIASES.get(m.colour_attribute, m.colour_attribute)
        inputs = (self.map, self.map_motion, self.map_stage != "pca", m.colour, attr)
        last = self._colouring
        if last is None or any(x is not y and x != y for x, y in zip(last[0], inputs)):
            self._colouring = (inputs, colouring(self.map, self.map_motion, m.colour, attr, inputs[2]))
            self._colouring_version += 1
        return self._colouring[1]

    def map_point_colours(self):
        """(colors (N, 3) or None, version): what the map texture draws and a number that changes with it."""
        col = self.map_colouring()
        return (None, None) if col is None else (col.colors, self._colouring_version)

    # ------------------------------------------------------------------ map geometry (markers)
    def map_markers(self) -> dict:
        """Map-space positions for the widget: current, a, b (x, y) and the A→B path (M, 2)."""
        return self._geo.markers(self.state, self.motion)
