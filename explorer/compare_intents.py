"""Compare and plot intents (``ctl.compare``): pin latents for the compare view, and the plot over
time's choices and curves.

The compare view (``state.view == 'compare'``) shows the current latent beside the pinned ones
(``state.compare.pinned``) on one timeline; ``explorer.latents`` synthesises them.  The plot's
curves (``series``) are computed from the shown motion with ``explorer.curves_over_time`` and cached
until the motion, its length, the plotted span or the choice changes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from modi import ModiError

from . import curves_over_time as C
from . import params as P
from .intents import Host
from .latents import bare_latent
from .scene_build import character_colors
from .state import Latent


@dataclass
class Series:
    """One quantity's curves over frames [lo, hi): x (T,) frame numbers, y (C, T, K) values of the C
    plotted characters (K = 2 for the two feet), colors (C, 3), names (C,) for the legend."""

    quantity: str
    title: str
    unit: str
    lo: int
    hi: int
    x: np.ndarray
    y: np.ndarray
    colors: np.ndarray
    names: list = field(default_factory=list)
    note: str = ""  # why there are no curves


def legend_names(roles) -> list[str]:
    """A short legend entry per character: 'current', 'pin 2', 'ψ 0.70', 'agent 3'... (the 3D view's
    labels and the panel's list say what each pinned motion is)."""
    out = []
    for i, r in enumerate(roles):
        if r == "main":
            out.append("current")
        elif r.startswith("psi="):
            out.append(f"ψ {r[4:]}")
        else:
            out.append(f"{r} {i}" if r == "agent" else r)
    return out


class CompareIntents:
    """Pinning (pin, pin_current, pin_endpoints, unpin, clear, show) and the plot (set_plot_open,
    set_quantities, toggle_quantity, set_joint, series)."""

    def __init__(self, host: Host):
        self.host = host
        self._cache: dict = {}  # (quantity, joint, motion identity, span) -> (y, note)

    # ------------------------------------------------------------------ pinning
    @property
    def pinned(self) -> list:
        return self.host.state.compare.pinned

    def is_pinned(self, lat: Latent) -> bool:
        key = bare_latent(vars(lat))
        return any(bare_latent(vars(p)) == key for p in self.pinned)

    def pin(self, lat: Latent | None = None) -> bool:
        """Pin a copy of ``lat`` (default the current latent); False when it is pinned already or the
        list is full (an error then)."""
        lat = self.host.state.latent if lat is None else lat
        if self.is_pinned(lat):
            self.host.note(f"{lat.label} is pinned already")
            return False
        if len(self.pinned) >= P.COMPARE_PINS.hi:
            self.host.error(f"at most {P.COMPARE_PINS.hi} motions can be pinned for compare: remove one first")
            return False
        self.pinned.append(Latent(**vars(lat)))
        self.host.note(f"pinned {lat.label} for compare ({len(self.pinned)})")
        return True

    def pin_current(self) -> bool:
        return self.pin(None)

    def pin_endpoints(self) -> int:
        """Pin interpolation endpoints A and B (those set and not pinned yet); how many were added."""
        it = self.host.state.interp
        ends = [lat for lat in (it.a, it.b) if lat is not None]
        if not ends:
            self.host.error("set endpoint A or B first")
            return 0
        return sum(self.pin(lat) for lat in ends)

    def unpin(self, i: int) -> None:
        """Remove pinned latent i (0-based)."""
        if not 0 <= int(i) < len(self.pinned):
            self.host.error(f"no pinned motion {i}")
            return
        del self.pinned[int(i)]

    def clear(self) -> None:
        self.pinned.clear()

    def show(self) -> None:
        """Switch to the compare view (the current latent beside the pinned ones)."""
        self.host.state.view = "compare"

    # ------------------------------------------------------------------ the plot
    def set_plot_open(self, on: bool) -> None:
        self.host.state.plot.open = bool(on)

    def set_quantities(self, names) -> None:
        names = [str(q) for q in names]
        bad = [q for q in names if not C.is_quantity(q)]
        if bad:
            self.host.error(f"{bad[0]!r} is not a plot quantity; known: {', '.join(C.quantity_names())}")
            return
        names = list(dict.fromkeys(names))
        if len(names) > P.PLOT_QUANTITIES.hi:
            self.host.error(f"the plot shows at most {P.PLOT_QUANTITIES.hi} quantities at once")
            return
        self.host.state.plot.quantities = names

    def toggle_quantity(self, name: str) -> None:
        qs = list(self.host.state.plot.quantities)
        self.set_quantities([q for q in qs if q != name] if name in qs else qs + [name])

    def set_joint(self, name: str) -> None:
        """The joint whose speed is plotted (a name of the loaded skeleton, or '' for the default)."""
        info = self.host.model_info
        if name and info is not None and name not in info.names:
            self.host.error(f"no joint {name!r} in this skeleton")
            return
        self.host.state.plot.joint = str(name)

    def joint_name(self) -> str:
        """The joint actually plotted (the default resolved), '' before a checkpoint is in."""
        info = self.host.model_info
        if info is None:
            return ""
        try:
            return info.names[C.resolve_joint(info.names, self.host.state.plot.joint)]
        except ModiError:
            return ""

    def span(self) -> tuple[int, int]:
        """[lo, hi) frames of the shown motion the plot covers."""
        m = self.host.motion
        return C.span(m.n_frames if m is not None else 0, self.host.state.playback.frame)

    def series(self, q: str) -> Series | None:
        """The curves of quantity q for the shown motion (None before there is one)."""
        h, m = self.host, self.host.motion
        if m is None or h.model_info is None:
            return None
        lo, hi = self.span()
        who = C.plotted(m.roles)
        joint = h.state.plot.joint
        key = (q, joint, id(m), m.version, m.n_frames, lo, hi, tuple(who))
        if key not in self._cache:
            self._cache = {k: v for k, v in self._cache.items() if k[2:5] == key[2:5]}  # this motion only
            self._cache[key] = self._compute(q, m, who, lo, hi)
        y, note = self._cache[key]
        title, unit = C.describe(q, self.joint_name() if q == "joint_speed" else "")
        return Series(q, title, unit, lo, hi, np.arange(lo, hi, dtype=np.float64), y,
                      character_colors(h.state, m)[who], [legend_names(m.roles)[i] for i in who], note)

    def _compute(self, q, m, who, lo, hi) -> tuple[np.ndarray, str]:
        info, joint = self.host.model_info, self.host.state.plot.joint
        try:
            y = C.curves(q, m.joints[who, lo:hi], m.contacts[who, lo:hi], info.names, info.feet, joint)
            return y, ""
        except ModiError as exc:
            return np.zeros((len(who), 0, 1)), str(exc)
