"""Truncation ψ: live slider, quick values, and the ψ strip (several ψ side by side)."""

from __future__ import annotations

import numpy as np
from imgui_bundle import imgui

from ..params import PSI, PSI_PRESETS, PSI_STRIP_COUNT
from .common import UI, dim, record, tip


def draw(ui: UI) -> None:
    ctl, st = ui.ctl, ui.ctl.state
    changed, psi = imgui.slider_float("psi (ψ)", st.psi, *PSI.slider, "%.2f")
    record(ui, "psi_slider")
    tip("Truncation: w' = w_avg + ψ (w - w_avg). 0 = the average motion, 1 = untouched.")
    if changed:
        ctl.set_psi(psi)
    for v in PSI_PRESETS:
        if imgui.small_button(f"{v:g}##psi"):
            ctl.set_psi(v)
        imgui.same_line()
    imgui.new_line()
    on = st.view == "psi_strip"
    changed, on = imgui.checkbox("ψ strip (side by side)", on)
    record(ui, "psi_strip")
    if changed:
        ctl.set_view("psi_strip" if on else "single")
    if on:
        k, lo, hi = ui.strip
        c1, k = imgui.slider_int("count", int(k), *PSI_STRIP_COUNT.slider)
        c2, lo, hi = imgui.drag_float_range2("ψ range", lo, hi, 0.01, *PSI.slider, "%.2f")
        if c1 or c2:
            ui.strip = [k, lo, hi]
            ctl.set_psi_strip(np.linspace(lo, hi, int(k)).round(3).tolist())
        dim("  " + "  ".join(f"{p:.2f}" for p in st.psi_strip))
