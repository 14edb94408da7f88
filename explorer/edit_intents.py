"""Edit intents (``ctl.edits``): a step per semantic direction on a W+ slot range, the selected
direction's response curve (worker job 'curve'), directions fitted in the background (job
'directions') when the checkpoint has none."""

from __future__ import annotations

import hashlib
import json

from .edits import DEFAULT_RADIUS
from .intents import Host
from .latents import motion_spec
from .params import DIRECTIONS_N, EDIT_SLOT, EDIT_STEP
from .requests import CurveRequest, CurveResult, DirectionSet, DirectionsRequest


class EditIntents:
    def __init__(self, host: Host):
        self.host = host
        self.directions: DirectionSet | None = None
        self.directions_note = ""  # why there are none
        self.directions_n: int = DIRECTIONS_N.default  # latents to fit directions on
        self.curve: CurveResult | None = None  # of the selected direction
        self._curve_key: str | None = None  # what the shown / pending curve was computed for
        self._curve_version = 0
        self._dir_version = 0

    @property
    def directions_pending(self) -> bool:
        w = self.host.worker
        return w is not None and w.busy("directions")

    def set_directions(self, dset: DirectionSet | None, note: str = "") -> None:
        """The directions of a newly loaded checkpoint (or freshly fitted ones)."""
        self.directions, self.directions_note = dset, note
        self.curve, self._curve_key = None, None
        ed = self.host.state.edit
        if dset is not None and (ed.selected is None or ed.selected not in dset.names):
            ed.selected = next((n for n in dset.names if n in ed.steps), dset.names[0])
        if dset is not None and dset.note:
            self.host.note(f"directions: {dset.note}")
        self.host.refresh_motion()  # edits may now apply: synthesise again

    def direction_radius(self, name: str) -> float:
        d = self.directions
        return float(d.radius.get(name, DEFAULT_RADIUS)) if d is not None else DEFAULT_RADIUS

    def set_step(self, name: str, step: float) -> None:
        """Step along direction ``name`` (0 removes it)."""
        ed = self.host.state.edit
        step = EDIT_STEP.clamp(step)
        steps = dict(ed.steps)
        if step == 0.0:
            steps.pop(name, None)
        else:
            steps[str(name)] = step
        ed.steps = steps
        if ed.selected is None:
            ed.selected = str(name)

    def reset_steps(self) -> None:
        self.host.state.edit.steps = {}

    def set_slots(self, lo: int, hi: int) -> None:
        """Edit W+ slots lo..hi (inclusive); the whole range is stored as null (= all)."""
        last = self.host.n_latent - 1
        lo = EDIT_SLOT.clamp(lo, hi=last)
        hi = EDIT_SLOT.clamp(hi, lo=lo, hi=last)
        self.host.state.edit.slots = None if (lo, hi) == (0, last) else [lo, hi]

    def select_direction(self, name: str | None) -> None:
        """The direction whose response curve is shown."""
        self.host.state.edit.selected = None if name is None else str(name)

    def compute_directions(self, n: int | None = None) -> None:
        """Fit directions for the loaded checkpoint in the background (written beside it)."""
        h = self.host
        if h.model_info is None:
            h.error("load a checkpoint first")
            return
        if self.directions_pending:
            h.error("directions are already being computed")
            return
        n = DIRECTIONS_N.clamp(n or self.directions_n)
        self._dir_version = h.worker.submit_request(DirectionsRequest(n))
        h.note(f"computing directions from {n} samples ...")

    def curve_spec(self) -> dict | None:
        """The motion spec the selected direction's response curve is computed around (its own
        step removed), or None when there is nothing to compute."""
        st = self.host.state
        name = st.edit.selected
        if self.directions is None or name not in self.directions.names or self.host.model_info is None:
            return None
        spec = motion_spec(st)
        spec["edit"]["steps"].pop(name, None)
        slots = st.edit.slots
        spec["edit"]["slots"] = None if slots is None else list(slots)  # the curve's slots too
        spec.pop("original", None)
        return spec

    def request_curve(self, force: bool = False) -> None:
        h = self.host
        spec = self.curve_spec()
        if spec is None or h.worker is None or not h.want_map:
            return  # (want_map is off headless: no panel shows a curve there)
        name = h.state.edit.selected
        key = hashlib.sha1(json.dumps([name, spec], sort_keys=True).encode()).hexdigest()
        if key == self._curve_key and not force:
            return
        self._curve_key = key
        self._curve_version = h.worker.submit_request(
            CurveRequest(name, spec, self.direction_radius(name), key=key))

    def live_score(self, name: str) -> float | None:
        """The shown motion's score of the attribute behind direction ``name``."""
        motion = self.host.motion
        if motion is None or self.directions is None:
            return None
        return motion.scores.get(self.directions.attrs.get(name, name))

    # ------------------------------------------------------------------ controller hooks
    def state_loaded(self) -> None:
        """A state file replaced the state: drop the curve, keep the selection on a loaded direction."""
        self.curve, self._curve_key = None, None
        ed, d = self.host.state.edit, self.directions
        if d is not None and ed.selected not in d.names:
            ed.selected = next((n for n in d.names if n in ed.steps), d.names[0])

    @staticmethod
    def _answer(r, version: int, report, what: str):
        """The result's value when it answers the newest request and holds no error, else None
        (an error goes to ``report``)."""
        if r.version != version:
            return None
        if r.error:
            report(f"{what}: {r.error}")
            return None
        return r.value

    def on_curve(self, r) -> None:
        curve = self._answer(r, self._curve_version, self.host.note, "response curve")
        if curve is not None:
            self.curve = curve

    def on_directions(self, r) -> None:
        d = self._answer(r, self._dir_version, self.host.error, "directions")
        if d is None:
            return
        self.set_directions(d)
        self.host.note(f"directions: {len(d.names)} fitted in {d.seconds:.0f} s, saved to {d.path}")
