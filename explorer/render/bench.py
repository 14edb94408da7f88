"""Render-only benchmark on the synthetic walk (offscreen EGL).

Every timed frame advances the animation, recomputes the pose arrays, uploads them and draws; each
case ends with a pixel read-back so queued GL work is counted.

    python -m explorer.render.bench [--json] [--seconds 3] [--size 1280x720]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

from . import synthetic as S
from .camera import OrbitCamera
from .context import OffscreenTarget, create_offscreen_context, gl_renderer_string
from .scene import SceneFrame, SceneRenderer

WINDOW_S = 1.0
CASES = (
    ("fps_skinned_1", "skinned", 1),
    ("fps_stick_1", "stick", 1),
    ("fps_stick_crowd_64", "stick", 64),
    ("fps_skinned_crowd_64", "skinned", 64),
)


def _time_case(ctx, renderer, target, walk, style: str, n: int, seconds: float, width: int, height: int) -> tuple[float, float, float]:
    cam = OrbitCamera(yaw_deg=30.0, pitch_deg=25.0 if n > 1 else 12.0)
    first = S.crowd_frames(walk, n, 0)
    cam.frame(first.reshape(-1, 3), aspect=width / height)
    target.use()

    def one(frame_index: int) -> None:
        joints = S.crowd_frames(walk, n, frame_index)
        contacts = S.foot_contacts(joints)
        renderer.draw(SceneFrame(joints, S.PARENTS, style, contacts=contacts, foot_joints=S.FOOT_JOINTS,
                                 joint_names=S.JOINT_NAMES), cam, width, height)  # fmt: skip

    for i in range(3):  # warm-up: shader JIT, buffer allocation
        one(i)
    target.read()
    frames, windows, best = 0, max(1, round(seconds / WINDOW_S)), 0.0
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(windows):  # each window ends with a read-back, so no queued work escapes the clock
        w0, start = time.perf_counter(), frames
        while True:
            one(frames)
            frames += 1
            if (frames - start) % 4 == 0 and time.perf_counter() - w0 >= seconds / windows:
                break
        ctx.finish()
        target.fbo.read(viewport=(0, 0, 1, 1))
        best = max(best, (frames - start) / (time.perf_counter() - w0))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return frames / wall, best, 1000.0 * cpu / frames


def run_render_bench(width: int = 1280, height: int = 720, seconds_per_case: float = 3.0, ctx=None) -> dict:
    """Frames per second of each case in ``CASES`` plus the GL renderer string.

    ``fps_*`` is the mean over the case; ``best_fps_*`` the best one-second window; ``cpu_ms_*`` the
    process CPU time per frame (all llvmpipe threads). The last two are less sensitive to other
    processes on the machine (1000 / cpu_ms bounds the fps of an otherwise idle machine from below)."""
    ctx = ctx or create_offscreen_context()
    renderer = SceneRenderer(ctx)
    target = OffscreenTarget(ctx, width, height)
    walk = S.synthetic_walk(64)
    out = {"gl_renderer": gl_renderer_string(ctx), "width": width, "height": height}
    try:
        for key, style, n in CASES:
            mean_fps, best_fps, cpu_ms = _time_case(ctx, renderer, target, walk, style, n, seconds_per_case,
                                                    width, height)  # fmt: skip
            out[key] = round(mean_fps, 1)
            out["best_" + key] = round(best_fps, 1)  # best 1-second window (other processes interfere less)
            out["cpu_ms_" + key[4:]] = round(cpu_ms, 2)  # process CPU time per frame, all threads
    finally:
        target.release()
        renderer.release()
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--seconds", type=float, default=3.0, help="seconds per case")
    ap.add_argument("--size", default="1280x720", help="WxH")
    args = ap.parse_args(argv)
    w, h = (int(v) for v in args.size.lower().split("x"))
    res = run_render_bench(w, h, args.seconds)
    if args.json:
        print(json.dumps(res))
        return 0
    print(f"renderer: {res['gl_renderer']}  ({w}x{h}, render only)")
    print(f"{'case':<24}{'fps':>8}{'best 1 s':>10}{'cpu ms/frame':>14}")
    for key, _, _ in CASES:
        print(f"{key:<24}{res[key]:>8.1f}{res['best_' + key]:>10.1f}{res['cpu_ms_' + key[4:]]:>14.2f}")
    try:
        print(f"(load average while measuring: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores)")
    except OSError:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
