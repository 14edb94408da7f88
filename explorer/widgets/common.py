"""What every widget gets (``UI``) and small imgui helpers."""

from __future__ import annotations

from dataclasses import dataclass, field

from imgui_bundle import imgui

from ..params import PSI_STRIP, VIDEO_FRAMES


@dataclass
class UI:
    ctl: object  # explorer.controller.Controller
    font_px: float = 16.0
    map_texture: int | None = None  # GL texture id of the rendered map
    map_size: int = 256  # side of the square map image, pixels
    fps: float = 0.0
    frame_ms: float = 0.0
    show_help: bool = False
    requests: set = field(default_factory=set)  # app-level: 'screenshot', 'quit'
    rects: dict = field(default_factory=dict)  # item name -> (x0, y0, x1, y1), for tests
    paths: dict = field(default_factory=lambda: {
        "state": "explorer_state.json", "bvh": "motion.bvh", "video": "motion.mp4",
        "screenshot": "explorer.png", "ckpt": "", "import": ""})
    video_frames: int = VIDEO_FRAMES.default
    seed_a: int = 1
    seed_b: int = 2
    seed_entry: int = 0
    map_edit: dict = field(default_factory=dict)
    pending_scale: float | None = None
    wide_timeline: bool = True
    strip: list = field(default_factory=lambda: [len(PSI_STRIP), PSI_STRIP[0], PSI_STRIP[-1]])  # count, from, to
    import_start: int | None = None  # the window-start slider while it is dragged
    header_open: dict = field(default_factory=dict)  # panel title -> open/close it on the next frame
    browser: object | None = None  # explorer.file_browser.FileBrowser while the built-in chooser is open
    browser_just_opened: bool = False
    native_dialog: object | None = None  # explorer.file_browser.NativeDialog while one is pending
    map_drag: object | None = None  # explorer.widgets.map_panel.MapDrag while a box / lasso is drawn
    show_filter: bool = False  # the map's filter controls are shown
    preview_drawn: int | None = None  # the map index whose tooltip animation was drawn this frame
    gallery_drawn: int = 0  # gallery cells drawn with their animation this frame
    late_figures: list = field(default_factory=list)  # (map index, x, y, size) of figure boxes still empty
    plot_scrub: bool = False  # a click on the plot over time is being dragged (it moves the playhead)


def record(ui: UI, name: str) -> None:
    """Remember the screen rectangle of the last item (tests click and drag on it)."""
    a, b = imgui.get_item_rect_min(), imgui.get_item_rect_max()
    ui.rects[name] = (a.x, a.y, b.x, b.y)


def tip(text: str) -> None:
    imgui.set_item_tooltip(text)


def rgb(c, a: float = 1.0) -> imgui.ImVec4:
    return imgui.ImVec4(float(c[0]), float(c[1]), float(c[2]), a)


def u32(c, a: float = 1.0) -> int:
    return imgui.color_convert_float4_to_u32(rgb(c, a))


def dim(text: str) -> None:
    imgui.text_disabled(text)


def dim_wrapped(text: str) -> None:
    imgui.push_text_wrap_pos(0.0)
    imgui.text_disabled(text)
    imgui.pop_text_wrap_pos()


def same_line_if_fits(next_label: str, extra: float = 0.0) -> None:
    """same_line() when an item with this label still fits on the current row (rows wrap)."""
    st = imgui.get_style()
    need = imgui.calc_text_size(next_label).x + imgui.get_frame_height() + st.item_inner_spacing.x + extra
    end = imgui.get_item_rect_max().x + st.item_spacing.x + need
    imgui.same_line()
    if imgui.get_cursor_screen_pos().x + imgui.get_content_region_avail().x < end:
        imgui.new_line()
