"""Text drawn over the 3D view (imgui background draw list): labels at world positions and the
view's status (what is shown, loading...)."""

from __future__ import annotations

import numpy as np
from imgui_bundle import imgui


def to_screen(cam, points: np.ndarray, rect) -> np.ndarray:
    """World points (N, 3) -> (N, 3): screen x, y and clip w (w <= 0: behind the camera)."""
    x0, y0, x1, y1 = rect
    vp = cam.view_projection((x1 - x0) / max(y1 - y0, 1))
    p = np.c_[np.asarray(points, np.float64), np.ones(len(points))] @ vp.T.astype(np.float64)
    w = p[:, 3:4]
    ndc = p[:, :2] / np.where(np.abs(w) < 1e-9, 1e-9, w)
    sx = x0 + (ndc[:, 0] + 1) / 2 * (x1 - x0)
    sy = y0 + (1 - ndc[:, 1]) / 2 * (y1 - y0)
    return np.c_[sx, sy, w[:, 0]]


def draw_labels(dl, labels, cam, rect) -> None:
    pts = to_screen(cam, np.array([p for p, _ in labels]), rect)
    for (x, y, w), (_, text) in zip(pts, labels):
        if w > 0 and rect[0] <= x < rect[2] and rect[1] <= y < rect[3]:
            size = imgui.calc_text_size(text)
            pos = imgui.ImVec2(x - size.x / 2, y - size.y)
            dl.add_rect_filled(imgui.ImVec2(pos.x - 4, pos.y - 2), imgui.ImVec2(pos.x + size.x + 4, pos.y + size.y + 2),
                               imgui.color_convert_float4_to_u32(imgui.ImVec4(0, 0, 0, 0.55)), 4.0)
            dl.add_text(pos, 0xFFFFFFFF, text)


def draw_view_text(app, dl, rect) -> None:
    ctl = app.ctl
    x0, y0 = rect[0] + 10, rect[1] + 8
    st = ctl.state
    if ctl.model_info is None:
        text = "loading checkpoint..." if not ctl.errors else "no checkpoint loaded (Files & export)"
    else:
        what = {"single": st.latent.label, "interp": f"A->B t={st.interp.t:.2f} ({st.interp.method})",
                "mix": f"style mix: slots 0..{st.interp.crossover - 1} from A, rest from B",
                "psi_strip": "ψ strip", "compare": f"compare: current + {len(st.compare.pinned)} pinned"}[st.view]
        crowd = f" · crowd {st.crowd.n}" if st.crowd.n > 1 and st.view not in ("psi_strip", "compare") else ""
        text = f"{what} · ψ={st.psi:.2f}{crowd}" + (" · follow" if st.style.follow else "")
        n_edit = sum(1 for v in st.edit.steps.values() if v)
        if n_edit:
            text += f" · {n_edit} edit{'s' if n_edit > 1 else ''}"
        im = st.imported
        if im is not None and im.view_mode != "hidden":
            text += " · original " + ("beside" if im.view_mode == "side_by_side" else "overlaid (cyan)")
        if ctl.imports.pending:
            text += " · importing..."
        if ctl.motion is None:
            text += " · generating..."
    size = imgui.calc_text_size(text)
    dl.add_rect_filled(imgui.ImVec2(x0 - 6, y0 - 3), imgui.ImVec2(x0 + size.x + 6, y0 + size.y + 3),
                       imgui.color_convert_float4_to_u32(imgui.ImVec4(0, 0, 0, 0.45)), 4.0)
    dl.add_text(imgui.ImVec2(x0, y0), 0xFFFFFFFF, text)
