"""Scripted UI runs for tests and measurements (``modi-explorer --test-script S.json``).

Input goes through imgui's event queue (``io.add_mouse_pos_event`` in one frame, the button down
in the next, up in the one after), exactly like a user.  A script is a JSON list of steps:

    {"wait": "motion" | "map" | "map_final", "timeout": 60}   frames until the condition holds
    {"frames": 10}                                            just run frames
    {"seconds": 10}                                           run frames for 10 s of wall time
    {"click_map_point": 12}                                   click map sample 12
    {"click_map_xy": [0.5, 0.5]}                              click a map position
    {"drag": "psi_slider", "from": 0.1, "to": 0.9, "frames": 40}   drag across a recorded widget
    {"key": "space"}                                          press and release a key
    {"screenshot": "out.png"}                                 the whole window
    {"save_state": "s.json"}
    {"ctl": "set_crowd", "kwargs": {"n": 16}}                   call a controller intent
    {"ctl": "imports.import_bvh", "args": ["walk.bvh"]}         ... or one of an intent object
    {"help": true}                                            show / hide the help overlay
    {"drop": ["walk.bvh"]}                                    files dropped onto the window
    {"mouse": [x, y]}                                         move the mouse (e.g. off a tooltip)
    {"click": "browse_import"}                                click the centre of a recorded widget
    {"click": "plot_0", "at": [0.75, 0.5]}                    ... or that point of it (fractions of its box)
    {"open": "Edit (directions)", "close": ["Truncation"]}    open / close control panels
    {"wait": "import" | "idle", "timeout": 60}                 until the import / every job is done
    {"delete": "walk.bvh"}                                    a file vanishes from under the app

Map steps (hover, box / lasso selection, a click until its motion, the gallery): ``testing_map``;
dragging a joint to pin it, Ctrl+Z / Ctrl+Y: ``testing_pins``.

The report (JSON) has timings, the final selection/state and per-step measurements.
"""

from __future__ import annotations

import json
import os
import time

import numpy as np
from imgui_bundle import imgui

from . import testing_map, testing_pins


def intent(ctl, name: str):
    """The controller method ``name`` ('set_crowd'), or a dotted intent ('imports.import_bvh')."""
    obj = ctl
    for part in name.split("."):
        if not part or part.startswith("_") or not hasattr(obj, part):
            raise KeyError(f"no intent {name!r} on the controller")
        obj = getattr(obj, part)
    if not callable(obj):
        raise KeyError(f"{name!r} is not an intent (not callable)")
    return obj


class Runner:
    def __init__(self, app):
        self.app = app
        app.idle_wait = False
        self.report: dict = {"steps": [], "errors": []}
        self._t0 = app.t_start
        self._marks: dict = {}
        self._errors_seen: list = []  # every error shown, also those the user dismissed since
        app.hooks.append(self._watch)

    def _watch(self, app) -> None:  # runs every frame
        ctl, now = app.ctl, time.perf_counter() - self._t0
        if ctl.model_info is not None:
            self._marks.setdefault("model_loaded_s", now)
        if ctl.map is not None:
            self._marks.setdefault("map_first_s", now)
            if ctl.map_stage == "final":
                self._marks.setdefault("map_final_s", now)
        if ctl.motion is not None:
            self._marks.setdefault("first_motion_s", now)
        for e in ctl.errors:
            if not any(e is seen for seen in self._errors_seen):
                self._errors_seen.append(e)

    def frames(self, n: int) -> list[float]:
        return [self.app.frame() for _ in range(int(n))]

    def run_for(self, seconds: float) -> dict:
        """Frames for ``seconds`` of wall time: frame-time statistics and what playback did."""
        ctl = self.app.ctl
        f0, n0, stall0 = ctl.state.playback.frame, ctl.n_frames, ctl.stream.longest_stall_s
        ctl.stream.longest_stall_s = 0.0
        t0, times = time.perf_counter(), []
        while time.perf_counter() - t0 < seconds:
            times.append(self.app.frame())
        ms = np.asarray(times) * 1000
        out = {"frames": len(ms), "fps": len(ms) / (time.perf_counter() - t0), "mean_ms": float(ms.mean()),
               "p99_ms": float(np.percentile(ms, 99)), "max_ms": float(ms.max()),
               "playhead_from": f0, "playhead_to": ctl.state.playback.frame, "n_frames_from": n0,
               "n_frames_to": ctl.n_frames, "longest_stall_ms": ctl.stream.longest_stall_s * 1000,
               "endless": bool(ctl.motion is not None and ctl.motion.endless),
               "continuation_s": [round(x, 3) for x in ctl.stream.seconds[-50:]]}
        ctl.stream.longest_stall_s = max(stall0, ctl.stream.longest_stall_s)
        return out

    def wait(self, what: str, timeout: float) -> float:
        ctl, t0 = self.app.ctl, time.perf_counter()
        self.app.frame()  # let the controller submit what the last step changed
        cond = {"motion": lambda: ctl.motion is not None and not ctl.motion_pending,
                "map": lambda: ctl.map is not None,
                "map_final": lambda: ctl.map_stage == "final",
                "import": lambda: not ctl.imports.pending and not ctl.motion_pending,
                "idle": lambda: not ctl.busy and not ctl.motion_pending,
                "gallery": lambda: testing_map.gallery_ready(self.app)}[what]
        while not cond():
            if time.perf_counter() - t0 > timeout:
                raise TimeoutError(f"waited {timeout} s for {what}")
            self.app.frame()
            time.sleep(0.005)
        self.frames(2)
        return time.perf_counter() - t0

    def _click(self, x: float, y: float, button: int = 0) -> dict:
        io = imgui.get_io()
        io.add_mouse_pos_event(x, y)
        self.app.frame()
        v0 = self.app.ctl._shown_version
        io.add_mouse_button_event(button, True)
        t_down = time.perf_counter()
        self.app.frame()
        ctl = self.app.ctl
        shown = time.perf_counter() if ctl._shown_version != v0 else None  # drawn in the click's frame
        while ctl._shown_version == v0 and time.perf_counter() - t_down < 5.0:
            self.app.frame()
            shown = time.perf_counter()
        io.add_mouse_button_event(button, False)
        self.app.frame()
        return {"click_to_motion_ms": (shown - t_down) * 1000,
                "worker_latency_ms": (ctl.last_click_latency or 0) * 1000}

    def map_point_screen(self, xy) -> tuple[float, float]:
        x0, y0, x1, y1 = self.app.ui.rects["map_image"]
        return x0 + float(xy[0]) * (x1 - x0), y0 + (1 - float(xy[1])) * (y1 - y0)

    def drag(self, name: str, a: float, b: float, n: int) -> dict:
        io = imgui.get_io()
        x0, y0, x1, y1 = self.app.ui.rects[name]
        y = (y0 + y1) / 2
        xs = x0 + (x1 - x0) * np.linspace(a, b, int(n))
        io.add_mouse_pos_event(float(xs[0]), y)
        self.app.frame()
        io.add_mouse_button_event(0, True)
        self.app.frame()
        times, versions = [], set()
        for x in xs[1:]:
            io.add_mouse_pos_event(float(x), y)
            times.append(self.app.frame())
            versions.add(self.app.ctl._shown_version)
        io.add_mouse_button_event(0, False)
        self.app.frame()
        t = np.asarray(times)
        return {"frames": len(t), "mean_ms": float(t.mean() * 1000), "p95_ms": float(np.percentile(t, 95) * 1000),
                "p99_ms": float(np.percentile(t, 99) * 1000), "max_ms": float(t.max() * 1000),
                "fps_mean": float(1 / t.mean()), "motions_shown_during_drag": len(versions)}

    def click_widget(self, name: str, at=(0.5, 0.5)) -> None:
        """Press and release the left button on a widget recorded this frame, at fractions ``at`` of
        its box (default the centre)."""
        io = imgui.get_io()
        if name not in self.app.ui.rects:
            raise KeyError(f"no widget {name!r} on screen (recorded: {sorted(self.app.ui.rects)})")
        x0, y0, x1, y1 = self.app.ui.rects[name]
        io.add_mouse_pos_event(x0 + float(at[0]) * (x1 - x0), y0 + float(at[1]) * (y1 - y0))
        self.app.frame()
        io.add_mouse_button_event(0, True)
        self.app.frame()
        io.add_mouse_button_event(0, False)
        self.frames(2)

    def key(self, name: str) -> None:
        io, k = imgui.get_io(), getattr(imgui.Key, name)
        io.add_key_event(k, True)
        self.app.frame()
        io.add_key_event(k, False)
        self.app.frame()

    def step(self, s: dict) -> dict:
        out: dict = {"step": s}
        if "wait" in s:
            out["seconds"] = self.wait(s["wait"], float(s.get("timeout", 60)))
            if s["wait"] == "gallery":
                out["rect"] = list(self.app.ui.rects["gallery_window"])
        elif "click_map_point" in s:
            i = s["click_map_point"]
            if i == "isolated":  # the sample farthest from its neighbours: unambiguous to click
                m = self.app.ctl.map
                _, d = m.nearest(m.coords, 2)
                i = int(np.argmax(d[:, 1]))
            i = int(i)
            out["index"] = i
            out.update(self._click(*self.map_point_screen(self.app.ctl.map.coords[i])))
        elif "click_map_xy" in s:
            out.update(self._click(*self.map_point_screen(s["click_map_xy"])))
        elif "drag" in s:
            out.update(self.drag(s["drag"], float(s.get("from", 0.1)), float(s.get("to", 0.9)),
                                 int(s.get("frames", 30))))
            out["frame"] = self.app.ctl.state.playback.frame
        elif "key" in s:
            self.key(s["key"])
        elif "frames" in s:
            t = self.frames(s["frames"])
            out["mean_ms"] = float(np.mean(t) * 1000)
        elif "seconds" in s:
            out.update(self.run_for(float(s["seconds"])))
        elif "screenshot" in s:
            self.app.shot_path = s["screenshot"]
            self.app.ui.requests.add("screenshot")
            self.app.frame()
        elif "ctl" in s:
            intent(self.app.ctl, s["ctl"])(*s.get("args", []), **s.get("kwargs", {}))
        elif any(k in s for k in testing_map.STEPS):
            out.update(testing_map.run_step(self, s))
        elif any(k in s for k in testing_pins.STEPS):
            out.update(testing_pins.run_step(self, s))
        elif "click" in s and s.get("until") == "motion":
            out.update(testing_map.click_until_motion(self, s["click"], float(s.get("timeout", 10))))
        elif "click" in s:
            self.click_widget(s["click"], s.get("at", (0.5, 0.5)))
            out["frame"] = self.app.ctl.state.playback.frame
        elif "mouse" in s:
            imgui.get_io().add_mouse_pos_event(float(s["mouse"][0]), float(s["mouse"][1]))
            self.app.frame()
        elif "drop" in s:
            self.app._on_drop(self.app.window, list(s["drop"]))
            self.app.frame()
        elif "open" in s or "close" in s:
            for title in ([s["open"]] if isinstance(s.get("open"), str) else s.get("open", [])):
                self.app.ui.header_open[title] = True
            for title in ([s["close"]] if isinstance(s.get("close"), str) else s.get("close", [])):
                self.app.ui.header_open[title] = False
            self.app.frame()
        elif "help" in s:
            self.app.ui.show_help = bool(s["help"])
        elif "delete" in s:
            os.remove(s["delete"])
        elif "save_state" in s:
            self.app.ctl.files.save_state(s["save_state"])
        return out

    def finish(self) -> dict:
        ctl = self.app.ctl
        r = self.report
        r.update(self._marks)
        r["t_start_epoch"] = self.app.t_start_epoch
        r["selected"] = ctl.state.map.selected
        r["latent_label"] = ctl.state.latent.label
        r["psi"] = ctl.state.psi
        r["view"] = ctl.state.view
        r["map_selection"] = testing_map.summary(ctl)
        r["map_stage"], r["map_method"] = ctl.map_stage, ctl.map.method if ctl.map is not None else None
        r["map_from_cache"] = ctl.map_from_cache
        r["roles"] = list(ctl.motion.roles) if ctl.motion is not None else []
        r["errors"] += self._errors_seen
        r["messages"] = ctl.messages[-20:]
        r["window_size"] = list(self.app.glfw.get_window_size(self.app.window))
        r["rects"] = {k: list(v) for k, v in self.app.ui.rects.items()}
        ft = np.asarray(self.app.frame_times[5:] or [0])
        r["frame_ms_median"] = float(np.median(ft) * 1000)
        return r


def run_script(app, script_path: str, report_path: str | None) -> dict:
    report = run_script_steps(app, json.loads(open(script_path).read()))
    if report_path:
        with open(report_path, "w") as f:
            json.dump(report, f, indent=1, default=str)
    return report


def run_script_steps(app, steps: list[dict]) -> dict:
    """Run the steps; the report (errors of the run included, never raised)."""
    runner = Runner(app)
    try:
        for s in steps:
            runner.report["steps"].append(runner.step(s))
    except Exception as exc:  # reported, and the test fails on it
        runner.report["errors"].append(f"{type(exc).__name__}: {exc}")
    return runner.finish()
