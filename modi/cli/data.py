"""``modi info`` and ``modi data prepare``: reading BVH and building the dataset file."""
from __future__ import annotations

import time

from modi.cli.options import DEFAULT_DATA, add_quiet, positive_int


def cmd_info(args) -> int:
    from modi.io.bvh import read_bvh
    from modi.motion.hierarchy import build_hierarchy, describe
    from modi.motion.skeleton import Skeleton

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
    from modi.data.dataset import load_dataset, prepare_dataset

    t0 = time.perf_counter()
    summary = prepare_dataset(args.sources, args.out, workers=args.workers, progress=not args.quiet)
    dt = time.perf_counter() - t0
    for line in summary.lines():
        print(line)
    t1 = time.perf_counter()
    load_dataset(args.out)
    print(f"wrote {args.out} in {dt:.1f} s (loads in {time.perf_counter() - t1:.2f} s)")
    return 0


def register(sub) -> None:
    p = sub.add_parser("info", help="print a BVH file's joints, frames, frame rate and hierarchy levels",
                       description="Read a BVH file and print what the model would make of it.")
    p.add_argument("file", help="a .bvh file")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("data", help="prepare the training data: BVH folders/archives -> one dataset file")
    dsub = p.add_subparsers(dest="data_cmd", required=True, metavar="{prepare}")
    q = dsub.add_parser("prepare", help="folders / .bvh / .zip / .tar.* -> one windowed dataset file",
                        description="Read BVH folders, files and archives (without unpacking) into one file of "
                                    "64-frame windows that every training and evaluation command reads.")
    q.add_argument("sources", nargs="+", help="folders, BVH files or archives")
    q.add_argument("--out", default=str(DEFAULT_DATA), help="output .npz")
    q.add_argument("--workers", type=positive_int, default=2, help="parallel worker processes")
    add_quiet(q)
    q.set_defaults(func=cmd_data_prepare)
