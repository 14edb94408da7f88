"""The help overlay (H): every shortcut and mouse binding."""

from __future__ import annotations

from imgui_bundle import imgui

from .common import UI

SHORTCUTS = (
    ("Space", "play / pause"),
    ("Left / Right", "previous / next frame (Shift: 10 frames)"),
    ("Home / End", "first / last frame"),
    ("[ / ]", "slower / faster"),
    ("E", "endless playback on / off"),
    ("L", "loop on / off (endless off)"),
    ("F", "frame the character(s)"),
    ("C", "camera follows the character"),
    ("R", "reset the camera (auto-frame)"),
    ("1 2 3 4 5", "view: current / interpolate A->B / style mix / ψ strip / compare"),
    ("A / B", "set endpoint A / B to the current motion"),
    ("G", "random seed"),
    ("N", "next sample of the playing cluster"),
    ("P", "screenshot of the window"),
    ("Ctrl+S", "save the state (file name in Files)"),
    ("Ctrl+O", "import a BVH (file dialog)"),
    ("H / Esc", "show / hide this help"),
    ("Left drag", "orbit the camera"),
    ("Left drag a joint (highlighted)", "pin it there at this frame: the motion is refitted; Ctrl+Z / Ctrl+Y undo, redo"),
    ("Right drag, Shift+Left drag", "pan"),
    ("Wheel", "zoom"),
    ("Map: click a point", "play that sample"),
    ("Map: click empty space", "blend the nearest samples' W"),
    ("Map: right-click a point", "set it as A or B, play its cluster"),
    ("Map: hover a point", "its motion plays in the tooltip"),
    ("Map: Shift+drag / Ctrl+drag", "select the points in a box / a lasso: crowd or gallery of them"),
    ("Drop a .bvh onto the window", "import it: encode 64 frames, show beside the original"),
    ("Edit: right-click a slider", "step back to 0"),
    ("Compare & plot panel", "pin motions, compare them side by side, plot speeds or scores over time"),
    ("Plot: click or drag", "move the playhead to that frame"),
)


def draw(ui: UI) -> None:
    if not ui.show_help:
        return
    io = imgui.get_io()
    imgui.set_next_window_pos(imgui.ImVec2(io.display_size.x / 2, io.display_size.y / 2), imgui.Cond_.always,
                              imgui.ImVec2(0.5, 0.5))
    imgui.set_next_window_bg_alpha(0.94)
    flags = imgui.WindowFlags_.always_auto_resize | imgui.WindowFlags_.no_collapse | imgui.WindowFlags_.no_move
    _, keep = imgui.begin("Help (H)", True, flags)
    if imgui.begin_table("keys", 2, imgui.TableFlags_.row_bg | imgui.TableFlags_.borders_inner_v):
        for key, what in SHORTCUTS:
            imgui.table_next_row()
            imgui.table_next_column()
            imgui.text_colored(imgui.ImVec4(1.0, 0.85, 0.4, 1), key)
            imgui.table_next_column()
            imgui.text(what)
        imgui.end_table()
    imgui.end()
    if keep is False:
        ui.show_help = False
