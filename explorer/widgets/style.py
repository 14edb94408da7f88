"""Look: stick/skinned, contacts, trail, ghosts, foot clean-up, camera follow, UI scale."""

from __future__ import annotations

from imgui_bundle import imgui

from ..params import UI_SCALE
from .common import UI, tip


def draw(ui: UI) -> None:
    ctl, s = ui.ctl, ui.ctl.state.style
    for shape in ("stick", "skinned"):
        if imgui.radio_button(shape, s.shape == shape):
            ctl.set_style(shape=shape)
        imgui.same_line()
    imgui.new_line()
    for name, label in (("show_contacts", "foot contacts"), ("show_trail", "root trail"),
                        ("show_ghosts", "A/B ghosts"), ("follow", "camera follows (C)")):
        changed, v = imgui.checkbox(label, getattr(s, name))
        if changed:
            ctl.set_style(**{name: v})
    changed, v = imgui.checkbox("clean feet (IK)", s.clean_feet)
    tip("Plant each foot while its contact label is on: the ankle where it lands, the toe once the "
        "heel lifts, frame by frame so endless motion keeps its pins across hand-overs "
        "(modi.apps.footplant). A BVH export gets modi's clean-up (modi.apps.footik).")
    if changed:
        ctl.set_style(clean_feet=v)
    if ui.pending_scale is None:
        ui.pending_scale = s.ui_scale
    _, ui.pending_scale = imgui.slider_float("UI scale", ui.pending_scale, *UI_SCALE.slider, "%.2f")
    if imgui.is_item_deactivated_after_edit():  # apply on release: fonts change size
        ctl.set_style(ui_scale=round(ui.pending_scale, 2))
        ui.pending_scale = None
