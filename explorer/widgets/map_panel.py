"""The latent map: points coloured by cluster, hover tooltip, click = play that sample, click in
empty space = blended W, right-click = set A/B, markers for the current W and A/B, the A→B path,
and 'play cluster' buttons."""

from __future__ import annotations

import numpy as np
from imgui_bundle import imgui

from ..params import MAP_K, MAP_N
from ..scene_build import cluster_colors
from ..state import CLICK_ACTIONS, METHODS
from .common import UI, dim, record, rgb, tip

PICK_PX = 7.0


def _stage_text(ctl) -> str:
    if ctl.map is None:
        return "no map yet"
    n, stage = len(ctl.map.w), ctl.map_stage
    if stage == "final":
        return f"{ctl.map.method.upper()} · {n} latents" + (" (cached)" if ctl.map_from_cache else "")
    return f"PCA preview · {n} latents · {ctl.state.map.method.upper()} computing"


def _controls(ui: UI) -> None:
    ctl, m = ui.ctl, ui.ctl.state.map
    imgui.set_next_item_width(ui.font_px * 5)
    changed, i = imgui.combo("##method", METHODS.index(m.method), [x.upper() for x in METHODS])
    if changed:
        ctl.set_map_params(method=METHODS[i])
    imgui.same_line()
    imgui.set_next_item_width(ui.font_px * 6)
    edits = ui.map_edit  # local buffers while typing / dragging; applied on release
    changed, n = imgui.input_int("N", edits.get("n", m.n), *MAP_N.step)
    if changed:
        edits["n"] = MAP_N.clamp(n)
    if imgui.is_item_deactivated_after_edit() and "n" in edits:
        ctl.set_map_params(n=edits.pop("n"))
    imgui.same_line()
    imgui.set_next_item_width(ui.font_px * 4)
    changed, k = imgui.slider_int("k", edits.get("k", m.k), *MAP_K.slider)
    if changed:
        edits["k"] = k
    if imgui.is_item_deactivated_after_edit() and "k" in edits:
        ctl.set_map_params(k=edits.pop("k"))
    tip("number of latents (N) and of K-means clusters (k); applied when you let go")
    imgui.text("click sets:")
    for a in CLICK_ACTIONS:
        imgui.same_line()
        if imgui.radio_button(a + "##click", m.click_action == a):
            ctl.set_click_action(a)


def _image(ui: UI) -> None:
    ctl, m = ui.ctl, ui.ctl.state.map
    s = ui.map_size
    if ui.map_texture is None or ctl.map is None:
        imgui.dummy(imgui.ImVec2(s, s))
        record(ui, "map_image")
        return
    imgui.image(imgui.ImTextureRef(ui.map_texture), imgui.ImVec2(s, s), imgui.ImVec2(0, 1), imgui.ImVec2(1, 0))
    record(ui, "map_image")
    x0, y0 = imgui.get_item_rect_min().x, imgui.get_item_rect_min().y
    mp = imgui.get_io().mouse_pos
    xy = np.array([(mp.x - x0) / s, 1.0 - (mp.y - y0) / s])
    hovered = imgui.is_item_hovered()
    hit = None
    if hovered:
        i, d = ctl.map.nearest(xy, 1)
        hit = int(i[0]) if d[0] * s <= PICK_PX else None
        ctl.hover_map(hit)
        if hit is not None:
            lab = "…" if ctl.map_stage == "pca" else str(int(ctl.map.labels[hit]))
            imgui.set_tooltip(f"#{hit} · seed {int(ctl.map.seeds[hit])} · cluster {lab}\n"
                              "click: play · right-click: set A/B")
        else:
            imgui.set_tooltip(f"({xy[0]:.2f}, {xy[1]:.2f}) click: blend the nearest samples' W")
    elif m.hovered is not None:
        ctl.hover_map(None)
    if hovered and imgui.is_mouse_clicked(imgui.MouseButton_.left):
        ctl.click_map(xy, pick_radius=PICK_PX / s)
    if hovered and hit is not None and imgui.is_mouse_clicked(imgui.MouseButton_.right):
        ui.context_point = hit
        imgui.open_popup("map_point_menu")
    if imgui.begin_popup("map_point_menu"):
        i = getattr(ui, "context_point", None)
        if i is not None:
            imgui.text(f"map #{i}")
            if imgui.selectable("play", False)[0]:
                ctl.select_map_point(i)
            if imgui.selectable("set as A", False)[0]:
                ctl.set_endpoint("A", map_index=i)
            if imgui.selectable("set as B", False)[0]:
                ctl.set_endpoint("B", map_index=i)
            if ctl.map_stage != "pca" and imgui.selectable("play its cluster", False)[0]:
                ctl.play_cluster(int(ctl.map.labels[i]))
        imgui.end_popup()


def _clusters(ui: UI) -> None:
    ctl, m = ui.ctl, ui.ctl.state.map
    if ctl.map is None or ctl.map_stage == "pca":
        return
    k = int(ctl.map.labels.max()) + 1
    cols = cluster_colors(k)
    imgui.text("play cluster:")
    bw, gap = ui.font_px * 2.6, imgui.get_style().item_spacing.x
    per_row = max(1, int((imgui.get_content_region_avail().x + gap) // (bw + gap)))
    for c in range(k):
        if c % per_row:
            imgui.same_line()
        active = m.cluster == c
        imgui.push_style_color(imgui.Col_.button, rgb(cols[c], 1.0 if active else 0.55))
        imgui.push_style_color(imgui.Col_.button_hovered, rgb(cols[c], 0.9))
        if imgui.button(f"{c}##cl", imgui.ImVec2(bw, 0)):
            ctl.play_cluster(c) if not active else ctl.stop_cluster()
        imgui.pop_style_color(2)
        tip(f"cluster {c}: {len(ctl.map.members(c))} samples; cycles one per loop")
    if m.cluster is not None:
        n = len(ctl.map.members(m.cluster))
        dim(f"cluster {m.cluster}: sample {m.cluster_pos + 1}/{n} (N: next)")


def draw(ui: UI) -> None:
    ctl = ui.ctl
    imgui.text(_stage_text(ctl))
    prog = ctl.worker.progress.get("map") if ctl.worker is not None else None
    if prog is not None:
        imgui.progress_bar(prog[0], imgui.ImVec2(-1, 0), prog[1][:60])
    _controls(ui)
    _image(ui)
    mk = ctl.map_markers()
    imgui.text_colored(imgui.ImVec4(1, 1, 1, 1), "ring: current")
    imgui.same_line()
    imgui.text_colored(imgui.ImVec4(1.0, 0.55, 0.1, 1), "A" if mk["a"] else "A unset")
    imgui.same_line()
    imgui.text_colored(imgui.ImVec4(0.2, 0.8, 1.0, 1), "B" if mk["b"] else "B unset")
    imgui.same_line()
    dim(f"· {ctl.state.latent.label}" if ctl.state.view == "single" else f"· {ctl.state.view}")
    _clusters(ui)
