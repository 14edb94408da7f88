"""``modi-explorer``: the interactive latent-space explorer (glfw + moderngl + imgui-bundle).

    modi-explorer [--ckpt CKPT] [--state S.json] [--size 1280x720]
    modi-explorer --headless [--state S.json] --screenshot OUT.png [--size 1280x720]
    modi-explorer --headless [--state S.json] --video OUT.mp4 --frames 64

The checkpoint is --ckpt, else $MODI_CKPT, else assets/default.safetensors next to the repo.
One loop per frame: poll events -> imgui input -> controller.update -> map texture -> panels ->
camera input (only what imgui did not take) -> 3D view into a texture drawn behind the panels ->
imgui render -> swap.  ``App.frame()`` is public so tests can step frames and inject input.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from modi import ModiError, resolve_checkpoint

from .options import check_outputs, limit_threads, parse_size
from .params import VIDEO_FRAMES


class App:
    """One glfw window with the 3D view, the map and the panels (see the module docstring)."""

    def __init__(self, ckpt: str, state=None, size=(1280, 720), visible: bool = True, in_process: bool = False):
        import glfw  # before imgui_bundle, so the pip glfw library is the one in use
        import moderngl
        from imgui_bundle import imgui
        from imgui_bundle.python_backends.glfw_backend import GlfwRenderer

        from .controller import Controller
        from .jobs import Session, make_worker, worker_rest
        from .render.map_view import MapRenderer
        from .render.scene import SceneRenderer
        from .state import ExplorerState
        from .widgets.common import UI

        self.glfw, self.imgui = glfw, imgui
        if not glfw.init():
            raise ModiError("could not initialise GLFW (is there a display? try --headless)")
        glfw.window_hint(glfw.CONTEXT_VERSION_MAJOR, 3)
        glfw.window_hint(glfw.CONTEXT_VERSION_MINOR, 3)
        glfw.window_hint(glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE)
        glfw.window_hint(glfw.OPENGL_FORWARD_COMPAT, True)
        glfw.window_hint(glfw.RESIZABLE, True)
        glfw.window_hint(glfw.DEPTH_BITS, 24)
        glfw.window_hint(glfw.STENCIL_BITS, 0)  # same depth format as the scene's caches: blits work
        glfw.window_hint(glfw.VISIBLE, bool(visible))
        self.window = glfw.create_window(int(size[0]), int(size[1]), "MoDi Explorer", None, None)
        if not self.window:
            glfw.terminate()
            raise ModiError("could not open an OpenGL 3.3 core window")
        glfw.make_context_current(self.window)
        glfw.swap_interval(0)
        self.ctx = moderngl.create_context()
        imgui.create_context()
        from imgui_bundle import implot

        implot.create_context()  # the plot over time (widgets/compare.py)
        io = imgui.get_io()
        io.set_ini_filename("")  # a fixed layout; nothing written next to the user's files
        self.impl = GlfwRenderer(self.window)
        from .ui_render import PanelRenderer, back_buffer_preserved

        self.ui_renderer = PanelRenderer(self.impl, preserved=back_buffer_preserved(glfw, self.window, self.ctx))
        self._map_key = None
        self.content_scale = max(glfw.get_window_content_scale(self.window)[0], 1.0)
        font = Path(sys.modules["imgui_bundle"].__file__).parent / "assets" / "fonts" / "Roboto" / "Roboto-Regular.ttf"
        if font.is_file():
            io.fonts.add_font_from_file_ttf(str(font), 16.0)
        imgui.style_colors_dark()
        bg = imgui.get_style().color_(imgui.Col_.window_bg)
        imgui.get_style().set_color_(imgui.Col_.window_bg, imgui.ImVec4(bg.x, bg.y, bg.z, 1.0))  # opaque panels
        self._style_scale = 1.0

        # the model runs in a child process (the UI never waits on it); in_process: a thread here
        self.session = Session() if in_process else None
        if in_process:
            self.worker = make_worker(self.session, rest={"motion": 1.5})
        else:
            from .process_worker import ProcessWorker

            self.worker = ProcessWorker(rest=worker_rest({"motion": 1.5}))
        self.ctl = Controller(state or ExplorerState(), self.worker)
        self.ui = UI(self.ctl)
        self.scene = SceneRenderer(self.ctx)
        self.map_renderer = MapRenderer(self.ctx, (256, 256))
        self.view_size = (0, 0)
        from .present import ViewTarget

        self.view = ViewTarget(self.ctx)
        self._gl_errors: set = set()
        self._undrawable = None  # the motion the scene could not draw (its error shown once)
        self.t_start, self.t_start_epoch = time.perf_counter(), time.time()
        self._last = self.t_start
        self.frame_times: list[float] = []
        self.idle_wait = True  # sleep while nothing changes (test scripts turn this off)
        self._quiet = 0
        # While the model makes a motion, the window holds this frame rate and sleeps the rest of
        # each frame. A model thread in this process needs the GIL (40 fps halved the
        # click-to-motion time on a loaded 2-core machine). A child process only needs a core:
        # at 55 fps a ψ drag on 2 cores still shows about ten new motions a second; uncapped
        # (60-70 fps) it showed three to four (docs/results.md, window frame times).
        self.pace = 40.0 if in_process else 55.0
        self.hooks = []  # callables(app) run after input polling, before imgui.new_frame
        self.shot_path = None
        self.last_labels = []
        self.ctl.load_checkpoint(ckpt)
        self.layout = None
        glfw.set_drop_callback(self.window, self._on_drop)

    # ------------------------------------------------------------------ layout
    def _apply_scale(self) -> float:
        imgui = self.imgui
        want = self.content_scale * self.ctl.state.style.ui_scale
        style = imgui.get_style()
        if abs(want - self._style_scale) > 1e-3:
            style.scale_all_sizes(want / self._style_scale)
            self._style_scale = want
        style.font_size_base = round(16.0 * want)
        return style.font_size_base

    def _layout(self, font_px: float) -> dict:
        """The 3D view fills the left of the window from its bottom-left corner (the GL origin, so
        the scene's copy needs no offset); the map and the controls are columns on the right; the
        timeline floats over the bottom of the view; the open plot over time sits above the view."""
        from .widgets.compare import plot_height

        w, h = self.glfw.get_window_size(self.window)
        map_w = min(max(font_px * 21, 260), w * 0.3)
        ctl_w = min(max(font_px * 22, 270), w * 0.3)
        view_w = max(w - map_w - ctl_w, 16)
        self.ui.wide_timeline = view_w > font_px * 36
        timeline_h = font_px * (4.4 if self.ui.wide_timeline else 6.0)
        plot_h = plot_height(self.ctl.state.plot, font_px, h)
        return {"w": w, "h": h, "map_x": view_w, "map_w": map_w, "ctl_x": view_w + map_w, "ctl_w": ctl_w,
                "timeline_h": timeline_h, "map": int(max(64, map_w - font_px * 1.4)), "plot_h": plot_h,
                "view": (0.0, plot_h, float(view_w), float(h))}

    # ------------------------------------------------------------------ one frame
    def frame(self) -> float:
        glfw, imgui = self.glfw, self.imgui
        now = time.perf_counter()
        dt, self._last = now - self._last, now
        if self.idle_wait and self._quiet > 30:
            glfw.wait_events_timeout(0.1)  # nothing moves: sleep until input (or 10 Hz)
        else:
            glfw.poll_events()
        self.impl.process_inputs()
        for hook in list(self.hooks):
            hook(self)
        self.ctl.update(min(dt, 0.25))
        font_px = self._apply_scale()
        lay = self.layout = self._layout(font_px)
        ui = self.ui
        ui.font_px, ui.map_size = font_px, lay["map"]
        x0, y0, x1, y1 = lay["view"]
        self.ctl.aspect = (x1 - x0) / max(y1 - y0, 1)
        ui.map_texture = self._draw_map_texture(lay["map"])
        imgui.new_frame()
        self._panels(lay)
        self._input(lay)
        self.ctl.request_motion()  # submit what this frame's clicks changed right away
        self._wait_for_preview()
        from .widgets.figure import draw_late

        if self.ctl.state.map.hovered in draw_late(self.ui):
            self.ui.preview_drawn = self.ctl.state.map.hovered  # in the tooltip, this frame
        click = self.ctl.click_time
        if click is not None and self.ctl.motion_pending:
            # a map click / new seed: this frame is only worth drawing with the new motion, so
            # leave the CPU to the generator until it arrives (at most 150 ms), then show it
            self.worker.results_ready.wait(max(0.0, click + 0.15 - time.perf_counter()))
            self.ctl.update(0.0)
        self._viewport(lay)  # the scene goes into the window now; imgui draws over it
        imgui.render()
        self.ui_renderer.render(imgui.get_draw_data(), {"Latent map": self._map_key})
        if "screenshot" in ui.requests:
            ui.requests.discard("screenshot")
            path, self.shot_path = self.shot_path or ui.paths["screenshot"], None
            from .file_intents import write_problem

            why = write_problem(path)
            try:
                if why:
                    raise ModiError(f"{path}: {why}")
                self.screenshot(path)
            except (ModiError, OSError) as exc:  # an unwritable path: the window keeps running
                self.ctl.error(f"could not save the screenshot: {exc}")
        glfw.swap_buffers(self.window)
        if self.pace and (self.worker.busy("motion") or self.worker.busy("pin")):
            # leave the GIL to the generator's thread while a motion is being made (self.pace)
            time.sleep(max(0.0, 1.0 / self.pace - (time.perf_counter() - now)))
        io = imgui.get_io()
        moving = (self.ctl.state.playback.playing or self.ctl.state.interp.pingpong or self.ctl.busy
                  or io.mouse_delta.x or io.mouse_delta.y or io.mouse_wheel or imgui.is_any_mouse_down()
                  or imgui.is_any_item_active() or self.ctl.errors
                  or self.ctl.state.map.hovered is not None or self.ctl.state.map.gallery)  # previews play
        self._quiet = 0 if moving else self._quiet + 1
        ft = time.perf_counter() - now
        self.frame_times.append(ft)
        ui.frame_ms = ft * 1000
        ui.fps = 0.9 * ui.fps + 0.1 / max(dt, 1e-4) if ui.fps else 1 / max(dt, 1e-4)
        if "quit" in ui.requests:
            glfw.set_window_should_close(self.window, True)
        return ft

    def _on_drop(self, window, paths) -> None:
        """glfw drop callback (inside poll_events): import the first dropped .bvh."""
        paths = [str(p) for p in paths]
        bvh = [p for p in paths if p.lower().endswith(".bvh")]
        if not bvh:
            self.ctl.error(f"drop a .bvh file to import it (got {Path(paths[0]).name if paths else 'nothing'})")
            return
        self.ui.paths["import"] = bvh[0]
        self.ui.header_open["Imported BVH"] = True
        self.ctl.imports.import_bvh(bvh[0])

    def _panels(self, lay: dict) -> None:
        imgui = self.imgui
        from .widgets import (
            browser,
            compare,
            crowd,
            edit,
            files,
            gallery,
            help,
            imported,
            interpolation,
            map_panel,
            pins,
            playback,
            status,
            style,
            truncation,
        )

        fixed = imgui.WindowFlags_.no_move | imgui.WindowFlags_.no_resize | imgui.WindowFlags_.no_collapse
        h = lay["h"]
        imgui.set_next_window_pos(imgui.ImVec2(lay["ctl_x"], 0), imgui.Cond_.always)
        imgui.set_next_window_size(imgui.ImVec2(lay["ctl_w"], h), imgui.Cond_.always)
        imgui.begin("Controls", None, fixed)
        for title, widget, open_ in (("Truncation", truncation, True), ("Interpolation & mixing", interpolation, True),
                                     ("Imported BVH", imported, False), ("Edit (directions)", edit, False),
                                     ("Crowd", crowd, False), ("Pins (drag a joint)", pins, False),
                                     ("Compare & plot", compare, False),
                                     ("Look & camera", style, False),
                                     ("Files & export", files, False)):
            flags = imgui.TreeNodeFlags_.default_open if open_ else 0
            want = self.ui.header_open.pop(title, None)
            if want is not None:
                imgui.set_next_item_open(bool(want), imgui.Cond_.always)
            if imgui.collapsing_header(title, flags):
                imgui.push_id(title)
                widget.draw(self.ui)
                imgui.pop_id()
        imgui.end()
        imgui.set_next_window_pos(imgui.ImVec2(lay["map_x"], 0), imgui.Cond_.always)
        imgui.set_next_window_size(imgui.ImVec2(lay["map_w"], h), imgui.Cond_.always)
        imgui.begin("Latent map", None, fixed)
        map_panel.draw(self.ui)
        imgui.end()
        vw = lay["view"][2]
        imgui.set_next_window_pos(imgui.ImVec2(0, h - lay["timeline_h"]), imgui.Cond_.always)
        imgui.set_next_window_size(imgui.ImVec2(vw, lay["timeline_h"]), imgui.Cond_.always)
        imgui.set_next_window_bg_alpha(0.72)
        imgui.begin("Timeline", None, fixed | imgui.WindowFlags_.no_title_bar | imgui.WindowFlags_.no_scrollbar)
        playback.draw(self.ui)
        status.draw(self.ui)
        imgui.end()
        compare.draw_plot(self.ui, 0.0, 0.0, vw, lay["plot_h"])
        gallery.draw(self.ui)
        help.draw(self.ui)
        browser.draw(self.ui)

    def _wait_for_preview(self, budget: float = 0.15) -> None:
        """A newly hovered map point: ask for its preview now and give the worker up to ``budget`` s
        (from the request) for it, so that the next frame plays it in the tooltip."""
        ctl = self.ctl
        ctl.previews.request()
        i = ctl.state.map.hovered
        t0 = ctl.previews.requested_at.get(i)
        if i is None or i in ctl.previews or t0 is None:
            return
        while ctl.previews.pending and i not in ctl.previews and time.perf_counter() < t0 + budget:
            self.worker.results_ready.wait(max(0.0, t0 + budget - time.perf_counter()))
            self.ctl.update(0.0)

    def _draw_map_texture(self, side: int):
        import numpy as np

        ctl = self.ctl
        if ctl.map is None:
            self._map_key = None
            return None
        m = ctl.map
        colors, colour_key = ctl.map_point_colours()  # the chosen colouring (None: grey PCA preview)
        mk = ctl.map_markers()
        ms = ctl.state.map
        if ms.cluster is not None and colors is not None:  # playing a cluster: dim the others
            colors = colors.copy()
            colors[m.labels != ms.cluster] *= 0.3
        keep = ctl.selection.mask()  # filtered-out points are dimmed
        if keep is not None:
            from .map_select import dimmed

            colors = dimmed(colors, keep)
        sel = ctl.selection.indices()
        hl = [ms.hovered] if ms.hovered is not None else None
        size_px = float(max(2.0, min(6.0, 2.4 * side / max(len(m.w), 1) ** 0.5)))
        path = None if mk["path"] is None else np.asarray(mk["path"]).tobytes()
        key = (id(m), ctl.map_stage, colour_key, mk["current"], mk["a"], mk["b"], path, ms.cluster, ms.hovered, side,
               ctl.selection.version, id(keep))
        if key == self._map_key:
            return self.map_renderer.texture.glo  # unchanged: keep last frame's picture
        self._map_key = key
        tex = self.map_renderer.draw(m.coords, colors, size_px=size_px, current=mk["current"], a=mk["a"],
                                     b=mk["b"], path=mk["path"], highlight=hl, selected=sel, size=(side, side))
        return tex.glo

    # ------------------------------------------------------------------ input
    def _input(self, lay: dict) -> None:
        from .input import handle_camera, handle_keys
        from .widgets.pins import handle_mouse

        handle_keys(self)
        if not handle_mouse(self, lay["view"]):  # a joint under the mouse is dragged, not the camera
            handle_camera(self, lay["view"])

    # ------------------------------------------------------------------ 3D view
    def _viewport(self, lay: dict) -> None:
        """Draw the scene offscreen, copy it into the window's bottom-left rectangle (the view) and
        queue the text overlays on imgui's background list (over the scene, under the panels)."""
        from .overlay import draw_labels, draw_view_text
        from .scene_build import build_scene
        from .widgets.pins import draw_overlay, with_rough_ghost

        imgui, ctl = self.imgui, self.ctl
        x0, y0, x1, y1 = lay["view"]
        self.ui.rects["view"] = lay["view"]
        sx, sy = imgui.get_io().display_framebuffer_scale
        w, h = max(int((x1 - x0) * sx), 2), max(int((y1 - y0) * sy), 2)
        self.view_size = (w, h)
        self.view.use(w, h)
        labels = []
        drawn = False
        if ctl.motion is not None and ctl.skeleton is not None:
            try:
                frame, cam, labels = build_scene(ctl.state, ctl.motion, ctl.skeleton, aspect=w / h)
                self.scene.draw(with_rough_ghost(frame, ctl), cam, w, h)
                self.last_camera, self.last_labels, drawn = cam, labels, True
            except ModiError as exc:  # e.g. NaN joints from a damaged checkpoint: say so once, keep running
                labels = []
                if self._undrawable is not ctl.motion:
                    self._undrawable = ctl.motion
                    name = Path(ctl.model_info.path).name if ctl.model_info else "the checkpoint"
                    ctl.error(f"cannot draw the motion of {name}: {exc}")
        if not drawn:
            self.ctx.clear(0.55, 0.62, 0.72, 1.0)
        err = self.ctx.error  # also clears the flag, which PyOpenGL (imgui) would raise on
        if err != "GL_NO_ERROR" and err not in self._gl_errors:
            self._gl_errors.add(err)
            print(f"modi-explorer: note: the scene pass left {err} (first seen; cleared)", file=sys.stderr)
        self.view.present()  # into the window's bottom-left corner; the panels' pixels stay
        dl = imgui.get_background_draw_list()
        if labels:
            draw_labels(dl, labels, self.last_camera, (x0, y0, x1, y1))
        if drawn:
            draw_overlay(self, dl, (x0, y0, x1, y1))
        draw_view_text(self, dl, (x0, y0, x1, y1))

    # ------------------------------------------------------------------ misc
    def screenshot(self, path) -> Path:
        """The whole window (default framebuffer) as PNG."""
        import numpy as np

        from .render.headless import save_png

        fbw, fbh = self.glfw.get_framebuffer_size(self.window)
        data = self.ctx.screen.read(viewport=(0, 0, fbw, fbh), components=3, alignment=1)
        _ = self.ctx.error  # reading the default framebuffer leaves GL error 1282 behind
        img = np.frombuffer(data, np.uint8).reshape(fbh, fbw, 3)[::-1]
        out = save_png(img, path)
        self.ctl.note(f"screenshot {out}")
        return out

    def should_close(self) -> bool:
        return bool(self.glfw.window_should_close(self.window))

    def run(self) -> None:
        while not self.should_close():
            self.frame()

    def close(self) -> None:
        self.worker.close()
        if self.session is not None:
            self.session.close()
        self.impl.shutdown()
        self.glfw.destroy_window(self.window)
        self.glfw.terminate()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="modi-explorer", description="Explore a MoDi model's latent space.")
    p.add_argument("--ckpt", help="checkpoint (.safetensors); default $MODI_CKPT or assets/default.safetensors")
    p.add_argument("--state", help="explorer state JSON to start from / to render")
    p.add_argument("--size", default="1280x720", help="window or image size WxH (default 1280x720)")
    p.add_argument("--headless", action="store_true", help="render offscreen (EGL) instead of opening a window")
    p.add_argument("--screenshot", help="headless: write the 3D view as PNG")
    p.add_argument("--video", help="headless: record an mp4 (even sizes)")
    p.add_argument("--frames", type=int, default=VIDEO_FRAMES.default,
                   help=f"headless video: number of frames (default {VIDEO_FRAMES.default})")
    p.add_argument("--bench-ui", action="store_true",
                   help="measure frame times of the window while the model works (dragging ψ, a crowd, endless "
                        "playback, a map build) and exit; see explorer.bench_ui")
    p.add_argument("--json", action="store_true", help="with --bench-ui: print one JSON object")
    p.add_argument("--in-process", action="store_true",
                   help="run the model in a thread of the window's process instead of a child process")
    p.add_argument("--test-script", help=argparse.SUPPRESS)
    p.add_argument("--test-report", help=argparse.SUPPRESS)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        size = parse_size(args.size)
        ckpt = str(resolve_checkpoint(args.ckpt))
        if args.headless:  # cheap checks first: errors must not wait for torch to import
            from .state import load_state

            check_outputs(args.screenshot, args.video, args.frames, size)
            if args.state:
                load_state(args.state)
            limit_threads()
            from .headless import run

            for path in run(ckpt, args.state, args.screenshot, args.video, args.frames, size):
                print(f"wrote {path}")
            return 0
        if args.screenshot or args.video:
            raise ModiError("--screenshot and --video need --headless")
        limit_threads()
        sys.setswitchinterval(0.0005)  # the worker's many small torch ops re-take the GIL quickly
        from .state import load_state

        state = load_state(args.state) if args.state else None
        app = App(ckpt, state, size, in_process=args.in_process)
        try:
            if args.test_script:
                from .testing import run_script

                run_script(app, args.test_script, args.test_report)
            elif args.bench_ui:
                from .bench_ui import run_bench

                return run_bench(app, args.json)
            else:
                app.run()
        finally:
            app.close()
        return 0
    except ModiError as exc:
        print(f"modi-explorer: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
