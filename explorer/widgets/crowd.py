"""Crowd: count, layout, spacing, latent jitter σ, per-agent time offsets, seed."""

from __future__ import annotations

import random

from imgui_bundle import imgui

from ..params import CROWD_N, CROWD_SEED, JITTER, SPACING
from ..state import LAYOUTS
from .common import UI, record, tip


def draw(ui: UI) -> None:
    ctl, c = ui.ctl, ui.ctl.state.crowd
    changed, n = imgui.slider_int("agents", c.n, *CROWD_N.slider)
    record(ui, "crowd_n")
    if changed:
        ctl.set_crowd(n=n)
    changed, i = imgui.combo("layout", LAYOUTS.index(c.layout), ["grid", "circle", "random (Poisson disc)"])
    if changed:
        ctl.set_crowd(layout=LAYOUTS[i])
    changed, s = imgui.slider_float("spacing m", c.spacing, *SPACING.slider, "%.2f")
    if changed:
        ctl.set_crowd(spacing=s)
    changed, j = imgui.slider_float("jitter σ", c.jitter, *JITTER.slider, "%.2f")
    tip("Agent i uses w + σ (map(z_i) - w_avg): latents near the shown one (agent 0 is the shown W).")
    if changed:
        ctl.set_crowd(jitter=j)
    changed, on = imgui.checkbox("random time offsets", c.time_offsets)
    if changed:
        ctl.set_crowd(time_offsets=on)
    imgui.set_next_item_width(ui.font_px * 6)
    changed, sd = imgui.input_int("crowd seed", c.seed, *CROWD_SEED.step)
    if changed:
        ctl.set_crowd(seed=sd)
    imgui.same_line()
    if imgui.small_button("new##crowdseed"):
        ctl.set_crowd(seed=random.randrange(1 << 20))
