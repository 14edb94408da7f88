"""A/B endpoints, interpolation t (lerp in W / slerp in Z), ping-pong, style-mixing crossover."""

from __future__ import annotations

from imgui_bundle import imgui

from ..params import INTERP_T, PERIOD_S, SEED
from .common import UI, dim, record, same_line_if_fits, tip

VIEWS = (("single", "Current"), ("interp", "Interpolate A->B"), ("mix", "Style mix"))


def _endpoint(ui: UI, which: str) -> None:
    ctl, it = ui.ctl, ui.ctl.state.interp
    lat = getattr(it, which.lower())
    imgui.text(f"{which}:")
    imgui.same_line()
    imgui.text_colored(imgui.ImVec4(1.0, 0.6, 0.2, 1) if which == "A" else imgui.ImVec4(0.3, 0.8, 1.0, 1),
                       lat.label if lat else "(not set)")
    if imgui.small_button(f"= current##{which}"):
        ctl.set_endpoint(which)
    tip(f"Set {which} to the motion shown now (or click the map with 'click sets {which}').")
    imgui.same_line()
    imgui.set_next_item_width(ui.font_px * 5)
    attr = "seed_a" if which == "A" else "seed_b"
    _, v = imgui.input_int(f"##seed{which}", getattr(ui, attr), *SEED.step)
    setattr(ui, attr, SEED.clamp(v))
    imgui.same_line()
    if imgui.small_button(f"= seed##{which}"):
        ctl.set_endpoint(which, seed=getattr(ui, attr))


def draw(ui: UI) -> None:
    ctl, st = ui.ctl, ui.ctl.state
    it = st.interp
    _endpoint(ui, "A")
    _endpoint(ui, "B")
    if imgui.small_button("swap A/B"):
        ctl.swap_endpoints()
    have = it.a is not None and it.b is not None
    imgui.begin_disabled(not have)
    for i, (view, name) in enumerate(VIEWS):
        if i:
            same_line_if_fits(name)
        if imgui.radio_button(name, st.view == view):
            ctl.set_view(view)
    changed, t = imgui.slider_float("t", it.t, *INTERP_T.slider, "%.3f")
    record(ui, "interp_t")
    if changed:
        ctl.set_t(t)
        if st.view != "interp":
            ctl.set_view("interp")
    seeds = have and it.a.seed is not None and it.b.seed is not None and it.a.w is None and it.b.w is None
    if imgui.radio_button("lerp (W)", it.method == "lerp"):
        ctl.set_interp_method("lerp")
    imgui.same_line()
    imgui.begin_disabled(not seeds)
    if imgui.radio_button("slerp (Z)", it.method == "slerp"):
        ctl.set_interp_method("slerp")
    imgui.end_disabled()
    tip("Spherical interpolation of the seeds' z, then the mapping network (both endpoints must be seeds).")
    changed, on = imgui.checkbox("ping-pong", it.pingpong)
    if changed:
        ctl.set_pingpong(on)
    imgui.same_line()
    imgui.set_next_item_width(ui.font_px * 6)
    changed, period = imgui.slider_float("period s", it.period_s, *PERIOD_S.slider, "%.1f")
    if changed:
        ctl.set_pingpong_period(period)
    n = ctl.n_latent
    changed, k = imgui.slider_int("crossover", it.crossover, 0, n)
    record(ui, "crossover")
    tip("Style mixing: W+ slots [0, k) (coarse: trajectory, tempo) from A, the rest (fine: style) from B.")
    if changed:
        ctl.set_crossover(k)
        if st.view != "mix":
            ctl.set_view("mix")
    imgui.end_disabled()
    if not have:
        dim("Set A and B to interpolate or mix.")
