"""``modi retarget``: a BVH on any skeleton -> the same motion on the model's skeleton."""
from __future__ import annotations

from modi.cli.options import add_ckpt


def cmd_retarget(args) -> int:
    from pathlib import Path

    from modi.errors import BVHError
    from modi.io.assets import resolve_checkpoint
    from modi.io.bvh import read_bvh, write_bvh
    from modi.io.checkpoint import load_checkpoint
    from modi.model import generator_settings
    from modi.motion.representation import bvh_to_clip, clip_to_bvh
    from modi.motion.retarget import map_joints, read_joint_map

    path = resolve_checkpoint(args.ckpt)
    _, meta = load_checkpoint(path)
    skeleton = generator_settings(meta, path)[1]
    data = read_bvh(args.input)
    overrides = read_joint_map(args.map) if args.map else None
    jm = map_joints(data, skeleton, overrides, where=str(args.map))
    for line in jm.describe():
        print(line)
    clip = bvh_to_clip(data, skeleton, jm)
    try:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BVHError(f"{args.out}: cannot write: {exc.strerror or exc}") from None
    write_bvh(args.out, clip_to_bvh(clip, skeleton))
    print(f"wrote {args.out}: {clip.num_frames} frames at {clip.fps:g} fps on the model's {skeleton.num_joints} joints")
    return 0


def register(sub) -> None:
    p = sub.add_parser("retarget", help="put a BVH on another skeleton (CMU, Mixamo, A-pose ...) onto the model's",
                       description="Map the file's joints onto the model's skeleton (its own names, a name preset "
                                   "for CMU / MotionBuilder / Mixamo, else the hierarchy and rest pose), align the "
                                   "rest poses bone by bone, scale the root by the leg lengths, keep the feet on the "
                                   "floor, resample to 30 fps and write the result. Prints the mapping used.")
    p.add_argument("input", help="input .bvh on any humanoid skeleton")
    p.add_argument("--out", required=True, help="output .bvh on the model's skeleton")
    p.add_argument("--map", default=None, metavar="JSON",
                   help='mapping file for joints the names do not give: a JSON object {"model joint": "file joint", '
                        '...}; null leaves a model joint at its rest pose')
    add_ckpt(p, "generator checkpoint whose skeleton to retarget onto")
    p.set_defaults(func=cmd_retarget)
