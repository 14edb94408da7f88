"""Every tunable number of the explorer in one table: default, allowed [lo, hi], integer or not, the
slider span where a widget shows a narrower range, and an input field's (step, fast step).

State field defaults, ``state.validate``, the controller's and intents' clamps, the widgets'
ranges and the worker's request defaults all read these; no other module repeats a number here.

    PSI.default, PSI.clamp(2.0), PSI.slider  ->  0.7, 1.5, (0.0, 1.5)
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Param:
    default: float
    lo: float
    hi: float
    integer: bool = False
    ui: tuple | None = None  # (lo, hi) of the slider when narrower than [lo, hi]
    step: tuple | None = None  # (step, fast step) of an input field

    def clamp(self, v, lo=None, hi=None):
        """v inside [lo, hi] (an int for integer parameters); lo / hi narrow the range (e.g. to the
        loaded model's W+ slots)."""
        lo = self.lo if lo is None else max(self.lo, lo)
        hi = self.hi if hi is None else min(self.hi, hi)
        v = int(v) if self.integer else float(v)
        return min(max(v, lo), hi)

    @property
    def slider(self) -> tuple:
        """(lo, hi) a widget shows."""
        return self.ui or (self.lo, self.hi)


# ---------------------------------------------------------------------------------- state fields
PSI = Param(0.7, 0.0, 1.5)  # truncation ψ; also each ψ-strip value
PSI_PRESETS = (0.0, 0.5, PSI.default, 1.0)  # the quick buttons under the ψ slider
PSI_STRIP = (0.0, 0.35, 0.7, 1.0, 1.3)  # the default ψ strip
PSI_STRIP_COUNT = Param(len(PSI_STRIP), 1, 9, integer=True, ui=(2, 9))
INTERP_T = Param(0.5, 0.0, 1.0)
PERIOD_S = Param(4.0, 0.2, 120.0, ui=(0.5, 20.0))  # one 0 -> 1 -> 0 ping-pong cycle
CROSSOVER = Param(7, 0, 64, integer=True)  # style mixing: W+ slots [0, k) from A
CROWD_N = Param(1, 1, 256, integer=True)
SPACING = Param(1.5, 0.2, 20.0, ui=(0.5, 5.0))  # metres between neighbours
JITTER = Param(0.3, 0.1, 0.8)  # σ of the latent jitter around the shown W
CROWD_SEED = Param(0, 0, 2**31 - 1, integer=True, step=(1, 10))
FRAME = Param(0.0, 0.0, 1e6)
SPEED = Param(1.0, 0.05, 8.0, ui=(0.1, 3.0))
UI_SCALE = Param(1.0, 0.5, 3.0, ui=(0.75, 2.5))
MAP_N = Param(4096, 16, 20000, integer=True, step=(1024, 4096))
MAP_K = Param(8, 1, 64, integer=True, ui=(2, 24))
CLUSTER_POS = Param(0, 0, 2**31 - 1, integer=True)
SEED = Param(0, 0, 2**32 - 1, integer=True, step=(1, 10))  # a latent's seed (an endpoint's too)
CLUSTER = Param(0, 0, 64, integer=True)  # a latent's map cluster
WINDOW_START = Param(0, 0, 10**7, integer=True)  # an imported clip's first frame
EDIT_STEP = Param(0.0, -1000.0, 1000.0)  # a step along a direction (W units)
EDIT_SLOT = Param(0, 0, 64, integer=True)  # either end of the edited W+ slot range
COMPARE_PINS = Param(0, 0, 8, integer=True)  # latents pinned for the compare view
PINS = Param(0, 0, 32, integer=True)  # joint pins stacked on one latent (direct manipulation)
PIN_STEPS = Param(8, 0, 50, integer=True)  # most W+ refit steps of a pin (fewer when the budget needs it)
PIN_BUDGET_S = Param(1.5, 0.1, 60.0)  # a pin's release -> result on screen (explorer.pin_jobs.RefitPace)
PLOT_QUANTITIES = Param(1, 0, 4, integer=True)  # quantities the plot over time shows at once

# ---------------------------------------------------------------------------------- jobs and exports
DIRECTIONS_N = Param(2000, 64, 50000, integer=True, step=(500, 2000))  # latents to fit directions on
OPT_STEPS = Param(200, 1, 20000, integer=True, step=(50, 200))  # Adam steps of the inversion
CURVE_STEPS = Param(9, 2, 64, integer=True)  # points on a direction's response curve
MAP_MOTION_BATCH = Param(64, 1, 1024, integer=True)  # map samples synthesised + classified at a time
RECOLOUR_BUDGET_S = 0.2  # choosing a map colouring -> its texture (tests/explorer/test_map_colour.py)
VIDEO_FRAMES = Param(64, 1, 3000, integer=True, step=(16, 64))
VIDEO_SIZE = (1280, 720)  # the window's video export

# dotted ExplorerState field -> its parameter (a field of an optional part, e.g. ``imported``,
# counts when that part is present)
STATE_FIELDS = {
    "psi": PSI, "interp.t": INTERP_T, "interp.period_s": PERIOD_S, "interp.crossover": CROSSOVER,
    "crowd.n": CROWD_N, "crowd.spacing": SPACING, "crowd.jitter": JITTER, "crowd.seed": CROWD_SEED,
    "playback.frame": FRAME, "playback.speed": SPEED, "style.ui_scale": UI_SCALE,
    "map.n": MAP_N, "map.k": MAP_K, "map.cluster_pos": CLUSTER_POS, "latent.seed": SEED,
    "imported.window_start": WINDOW_START,
}
