"""The latent map: points coloured by cluster, attribute score or predicted action (with a legend),
each cluster labelled with its majority predicted action and purity, the space it is built on (W
or what the motions do) with each space's NMI, hover tooltip (the sample's motion playing in it),
click = play that sample, click in empty space = blended W, right-click = set A/B, Shift / Ctrl +
drag = box / lasso selection (``widgets.selection``: crowd, gallery, filters), markers for the
current W and A/B, the A→B path, and 'play cluster' buttons."""

from __future__ import annotations

import numpy as np
from imgui_bundle import imgui

from ..map_colours import SPACE_NAMES, spread_labels
from ..params import MAP_K, MAP_N
from ..scene_build import cluster_colors
from ..state import CLICK_ACTIONS, MAP_COLOURS, MAP_SPACES, METHODS
from . import selection
from .common import UI, dim, dim_wrapped, record, rgb, tip, u32

PICK_PX = 7.0


def _stage_text(ctl) -> str:
    if ctl.map is None:
        return "no map yet"
    n, stage = len(ctl.map.w), ctl.map_stage
    of = "" if ctl.map.space == "w" else f" of {SPACE_NAMES.get(ctl.map.space, ctl.map.space)}"
    if stage == "final":
        return f"{ctl.map.method.upper()}{of} · {n} latents" + (" (cached)" if ctl.map_from_cache else "")
    return f"PCA preview{of} · {n} latents · {ctl.state.map.method.upper()} computing"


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
    _space_and_colour(ui)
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
    dragging = selection.track_drag(ui, xy, hovered)  # Shift / Ctrl + drag: box / lasso
    hit = None
    if hovered and not dragging:
        hit = ctl.selection.pick(xy, PICK_PX / s)  # filtered-out points are not pickable
        ctl.hover_map(hit)
        if hit is not None:
            lab = "…" if ctl.map_stage == "pca" else str(int(ctl.map.labels[hit]))
            selection.point_tooltip(ui, hit, f"#{hit} · seed {int(ctl.map.seeds[hit])} · cluster {lab}"
                                    f"{_point_facts(ctl, hit)}\nclick: play · right-click: set A/B")
        else:
            imgui.set_tooltip(f"({xy[0]:.2f}, {xy[1]:.2f}) click: blend the nearest samples' W\n{selection.HINT}")
    elif m.hovered is not None:
        ctl.hover_map(None)
    _cluster_labels(ui, x0, y0, s)
    selection.draw_drag(ui, x0, y0, s)
    if hovered and not dragging and imgui.is_mouse_clicked(imgui.MouseButton_.left):
        ctl.click_map(xy, pick_radius=PICK_PX / s)
    if hovered and not dragging and hit is not None and imgui.is_mouse_clicked(imgui.MouseButton_.right):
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
    col = ctl.map_colouring()
    labels = {lb.cluster: f"mostly {lb.action} ({lb.purity:.0%})" for lb in (col.labels if col else [])}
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
        what = labels.get(c)
        tip(f"cluster {c}: {len(ctl.map.members(c))} samples" + (f", {what}" if what else "") + "; cycles one per loop")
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
    selection.selection_bar(ui)
    _legend(ui)
    selection.filters(ui)
    _nmi_line(ui)
    mk = ctl.map_markers()
    imgui.text_colored(imgui.ImVec4(1, 1, 1, 1), "ring: current")
    imgui.same_line()
    imgui.text_colored(imgui.ImVec4(1.0, 0.55, 0.1, 1), "A" if mk["a"] else "A unset")
    imgui.same_line()
    imgui.text_colored(imgui.ImVec4(0.2, 0.8, 1.0, 1), "B" if mk["b"] else "B unset")
    imgui.same_line()
    dim(f"· {ctl.state.latent.label}" if ctl.state.view == "single" else f"· {ctl.state.view}")
    _clusters(ui)


# ----------------------------------------------------------------------------------- colouring, space
_COLOUR_NAMES = {"cluster": "K-means cluster", "attribute": "attribute score", "action": "predicted action"}


def _combo(label: str, width: float, names: dict, options, current: str, disabled: str | None) -> str | None:
    """A combo of ``options`` shown by ``names``, ``disabled`` greyed out; the option picked this frame."""
    picked = None
    imgui.set_next_item_width(width)
    if imgui.begin_combo(label, names[current]):
        for opt in options:
            flags = imgui.SelectableFlags_.disabled if opt == disabled else 0
            if imgui.selectable(names[opt], opt == current, flags)[0]:
                picked = opt
        imgui.end_combo()
    return picked


def _space_and_colour(ui: UI) -> None:
    """'map of' (the space) and 'colour' (mode, attribute) choices."""
    ctl, m = ui.ctl, ui.ctl.state.map
    mm = ctl.map_motion
    no_clf = mm is not None and not mm.has_actions
    imgui.text("map of")
    imgui.same_line()
    pick = _combo("##space", ui.font_px * 9, SPACE_NAMES, MAP_SPACES, m.space, "classifier" if no_clf else None)
    if pick is not None:
        ctl.set_map_space(pick)
    tip("what is embedded and clustered: the latents W, or what the motions do (the evaluation classifier's "
        "features of each sample's motion, or its attribute scores)" + (f"\n{mm.note}" if no_clf else ""))
    imgui.text("colour")
    imgui.same_line()
    pick = _combo("##colour", ui.font_px * 8, _COLOUR_NAMES, MAP_COLOURS, m.colour, "action" if no_clf else None)
    if pick is not None:
        ctl.set_map_colouring(pick)
    if m.colour == "attribute":
        from modi import ATTRIBUTES

        names = list(mm.scores) if mm is not None and mm.scores else list(ATTRIBUTES)
        imgui.same_line()
        if imgui.get_content_region_avail().x < ui.font_px * 8:
            imgui.new_line()
        imgui.set_next_item_width(min(ui.font_px * 11, imgui.get_content_region_avail().x))
        if imgui.begin_combo("##attr", m.colour_attribute):
            for a in names:
                if imgui.selectable(a, a == m.colour_attribute)[0]:
                    ctl.set_map_colouring("attribute", a)
            imgui.end_combo()


def _point_facts(ctl, i: int) -> str:
    """' · walk · root_speed 1.23' for a map sample's tooltip (what is known of its motion)."""
    mm, m = ctl.map_motion, ctl.state.map
    if mm is None or mm.n != len(ctl.map.w):
        return ""
    out = f" · {mm.actions[int(mm.pred[i])]}" if mm.has_actions else ""
    s = mm.scores.get(m.colour_attribute)
    return out + (f" · {m.colour_attribute} {float(s[i]):.3g}" if m.colour == "attribute" and s is not None else "")


def _cluster_labels(ui: UI, x0: float, y0: float, s: float) -> None:
    """Each cluster's 'action purity%' at its centre, on a dark plate (clipped to the map)."""
    col = ui.ctl.map_colouring()
    if col is None or not col.labels:
        return
    dl = imgui.get_window_draw_list()
    dl.push_clip_rect(imgui.ImVec2(x0, y0), imgui.ImVec2(x0 + s, y0 + s), True)
    sizes = [imgui.calc_text_size(lb.text) for lb in col.labels]
    centres = spread_labels([(x0 + lb.xy[0] * s, y0 + (1.0 - lb.xy[1]) * s) for lb in col.labels],
                            [(z.x + 6, z.y + 2) for z in sizes], x_range=(x0, x0 + s))
    for lb, size, (mx, my) in zip(col.labels, sizes, centres):
        cx, cy = mx - size.x / 2, my - size.y / 2
        dl.add_rect_filled(imgui.ImVec2(cx - 3, cy - 1), imgui.ImVec2(cx + size.x + 3, cy + size.y + 1),
                           u32((0.0, 0.0, 0.0), 0.6), 3.0)
        dl.add_text(imgui.ImVec2(cx, cy), 0xFFFFFFFF, lb.text)
    dl.pop_clip_rect()


def _legend(ui: UI) -> None:
    """The colour bar with its ends (attribute) or the action swatches; cluster colours are the
    'play cluster' buttons below."""
    col = ui.ctl.map_colouring()
    if col is None:
        return
    leg = col.legend
    if leg.note:
        dim_wrapped(leg.note)
    if leg.mode == "attribute" and leg.bar is not None:
        imgui.text(leg.title)
        w, h = imgui.get_content_region_avail().x, ui.font_px * 0.8
        p = imgui.get_cursor_screen_pos()
        dl = imgui.get_window_draw_list()
        seg = w / len(leg.bar)
        for i, c in enumerate(leg.bar):
            dl.add_rect_filled(imgui.ImVec2(p.x + i * seg, p.y), imgui.ImVec2(p.x + (i + 1) * seg + 0.5, p.y + h), u32(c))
        imgui.dummy(imgui.ImVec2(w, h))
        record(ui, "map_colour_bar")
        tip(f"1st to 99th percentile of the {len(ui.ctl.map.w)} samples' scores; "
            f"min {leg.data_min:.3g}, max {leg.data_max:.3g}")
        lo, hi = f"{leg.vmin:.3g}", f"{leg.vmax:.3g}"
        imgui.text(lo)
        imgui.same_line(max(w - imgui.calc_text_size(hi).x, imgui.calc_text_size(lo).x + ui.font_px))
        imgui.text(hi)
    elif leg.mode == "action":
        dl, sq = imgui.get_window_draw_list(), ui.font_px * 0.7
        right = imgui.get_cursor_screen_pos().x + imgui.get_content_region_avail().x
        for i, (name, c, count) in enumerate(leg.entries):
            label = f"{name} ({count})"
            need = sq + 4 + imgui.calc_text_size(label).x
            if i:
                imgui.same_line()
                if imgui.get_cursor_screen_pos().x + need > right:
                    imgui.new_line()
            p = imgui.get_cursor_screen_pos()
            dl.add_rect_filled(imgui.ImVec2(p.x, p.y + (ui.font_px - sq) / 2), imgui.ImVec2(p.x + sq, p.y + (ui.font_px + sq) / 2),
                               u32(c))
            imgui.dummy(imgui.ImVec2(sq, ui.font_px))
            imgui.same_line(0, 4)
            imgui.text(label)


def _nmi_line(ui: UI) -> None:
    """How well each space's K-means clusters agree with the predicted actions (NMI, 0..1)."""
    ctl = ui.ctl
    if ctl.map is None:
        return
    if ctl.map_motion_pending:
        dim("clusters vs actions: the motions are being classified")
        return
    if not ctl.map_nmi:
        return
    parts = [f"{'[' if sp == ctl.map.space else ''}{SPACE_NAMES[sp]} {v:.2f}{']' if sp == ctl.map.space else ''}"
             for sp, v in sorted(ctl.map_nmi.items(), key=lambda kv: MAP_SPACES.index(kv[0]))]
    dim_wrapped("NMI of clusters with predicted actions: " + " · ".join(parts))
    tip("normalised mutual information of each space's K-means clusters (this k) with the evaluation "
        "classifier's predicted actions: 0 = unrelated, 1 = the clusters are the actions")
