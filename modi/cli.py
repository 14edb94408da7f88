"""``modi`` command line: thin parse -> call -> print. Project errors print without a traceback."""
from __future__ import annotations

import argparse
import json
import sys
import time

from .errors import ModiError


def cmd_info(args) -> int:
    from .bvh import read_bvh
    from .hierarchy import build_hierarchy, describe
    from .skeleton import Skeleton

    data = read_bvh(args.file)
    print(f"file:       {args.file}")
    print(f"joints:     {data.num_joints} ({', '.join(data.names)})")
    print(f"frames:     {data.num_frames}")
    print(f"frame rate: {data.fps:.3f} fps (frame time {data.frame_time:.8f} s)")
    print(f"duration:   {data.num_frames * data.frame_time:.3f} s")
    skel = Skeleton.from_bvh(data)
    folded = data.num_joints - skel.num_joints
    print(f"model skeleton: {skel.num_joints} joints (root {skel.names[0]!r}"
          + (f", {folded} static root joint(s) folded in" if folded else "") + f"), feet "
          f"{skel.names[skel.feet[0]]!r}/{skel.names[skel.feet[1]]!r}, units -> metres x{skel.unit_to_metre}")
    levels = build_hierarchy(skel.parents, skel.feet)
    print(f"hierarchy (coarse -> fine), E per level: {[lv.n_entities for lv in levels]}")
    for line in describe(levels, skel.names):
        print("  " + line)
    return 0


def cmd_data_prepare(args) -> int:
    from .data import load_dataset, prepare

    t0 = time.perf_counter()
    summary = prepare(args.sources, args.out, workers=args.workers, progress=not args.quiet)
    dt = time.perf_counter() - t0
    for line in summary.lines():
        print(line)
    t1 = time.perf_counter()
    load_dataset(args.out)
    print(f"wrote {args.out} in {dt:.1f} s (loads in {time.perf_counter() - t1:.2f} s)")
    return 0


def _add_info(sub):
    p = sub.add_parser("info", help="read a BVH file and print joints, frames, frame rate and hierarchy levels")
    p.add_argument("file", help="a .bvh file")
    p.set_defaults(func=cmd_info)


def _add_data(sub):
    p = sub.add_parser("data", help="dataset preparation")
    dsub = p.add_subparsers(dest="data_cmd", required=True)
    q = dsub.add_parser("prepare", help="folders / .bvh / .zip / .tar.* -> one windowed dataset file")
    q.add_argument("sources", nargs="+", help="folders, BVH files or archives (read without unpacking)")
    q.add_argument("--out", required=True, help="output .npz")
    q.add_argument("--workers", type=int, default=None, help="parallel worker processes (default: 2)")
    q.add_argument("--quiet", action="store_true", help="no progress bar")
    q.set_defaults(func=cmd_data_prepare)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="modi", description="MoDi: unconditional motion synthesis and its tools")
    sub = parser.add_subparsers(dest="cmd", required=True)
    _add_info(sub)
    _add_data(sub)
    from . import cli_eval, cli_model

    cli_model.register(sub)
    from . import cli_encoder; cli_encoder.register(sub)  # noqa: E702
    cli_eval.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ModiError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def print_json(obj) -> None:
    print(json.dumps(obj, indent=None, sort_keys=False))


if __name__ == "__main__":
    sys.exit(main())
