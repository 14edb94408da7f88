"""Encoder subcommands: train-encoder, eval-encoder, eval-clips and the BVH applications (invert,
complete, inbetween, fuse, denoise, edit-spatial). Registered into ``modi`` by ``register(sub)``."""
from __future__ import annotations

import functools
import json
import sys

from modi.cli.options import (
    add_ckpt,
    add_data,
    add_encoder,
    add_intervals,
    add_json,
    add_quiet,
    add_seed,
    add_threads,
    count,
    data_path,
    float_in,
    fraction,
    int_in,
    int_list,
    positive_float,
    positive_int,
    set_threads,
)
from modi.errors import ModiError

TASK_MASK = {"complete": "prefix", "inbetween": "inbetween"}
# shown in --help (modi.apps.clips.RECON_CLIP_STEPS, RECON_ONE_WINDOW_STEPS, RECON_STRIDE)
INVERT_STEPS, INVERT_ONE_WINDOW_STEPS, INVERT_STRIDE = 6, 2, 32


def _clean_errors(fn):
    """Bad argument values (ValueError from the library) print as errors, not tracebacks."""
    @functools.wraps(fn)
    def run(args):
        try:
            return fn(args)
        except ValueError as exc:
            raise ModiError(str(exc)) from None
    return run


def _load(args, task: str = "none"):
    from modi.io.assets import resolve_encoder
    from modi.model import load_model
    from modi.nn.encoder import load_encoder, parse_mask

    model = load_model(args.ckpt)
    enc = load_encoder(resolve_encoder(args.encoder, TASK_MASK.get(task, "none"), ckpt=model.path), model)
    want = TASK_MASK.get(task)
    if want and parse_mask(enc.cfg.mask)[0] != want:
        how = ("it reads each window both masked and with the unknown frames filled, and keeps the smoother "
               "join" if parse_mask(enc.cfg.mask)[0] == "none" else "expect a poorer result")
        print(f"note: this encoder was trained with mask {enc.cfg.mask!r}, not {want}:N; {how} (one trained "
              f"with `modi train-encoder --mask {want}:N` predicts the unknown frames better)", file=sys.stderr)
    return model, enc


def _finish(args, model, out, inp=None, inp_path=None) -> int:
    from modi.apps.clips import save_clip

    save_clip(out, model, args.out)
    msg = f"wrote {args.out} ({out.num_frames} frames at 30 fps)"
    if inp is not None and inp_path:
        save_clip(inp, model, inp_path)
        msg += f"; input as used: {inp_path}"
    if args.png:
        import numpy as np

        from modi.io.plots import contact_sheet
        from modi.motion.representation import clip_fk

        sk = model.skeleton
        ref = inp if inp is not None else getattr(args, "_input_clip", None)
        clips = [c for c in (ref, out) if c is not None]
        t = min(c.num_frames for c in clips)
        joints = np.stack([clip_fk(c.quats[:t], c.root_pos[:t], sk).numpy() * sk.unit_to_metre for c in clips])
        contact_sheet(joints, sk.parents, np.stack([c.contacts[:t] for c in clips]), sk.feet, args.png,
                      titles=(["input"] if len(clips) == 2 else []) + [f"{args.cmd} output"])
        msg += f"; sheet: {args.png}"
    print(msg)
    return 0


@_clean_errors
def cmd_train_encoder(args) -> int:
    from modi.nn.encoder import EncoderConfig
    from modi.train.encoder import EncoderTrainConfig, EncoderTrainer

    set_threads(args.threads)
    widths = {k: v for k, v in (("reduce", args.reduce), ("hidden", args.hidden), ("fine", args.fine)) if v is not None}
    ecfg = EncoderConfig(level=args.level, mask=args.mask, unmasked=args.unmasked, **widths)
    tcfg = EncoderTrainConfig(batch=args.batch, iters=args.iters, lr=args.lr, minutes=args.minutes or None,
                              seed=args.seed,
                              device=args.device, ckpt_every=args.ckpt_every, eval_every=args.eval_every,
                              sample_every=args.sample_every, log_every=args.log_every)
    from modi.io.assets import resolve_checkpoint
    from modi.train.runs import run_path

    tr = EncoderTrainer(str(resolve_checkpoint(args.ckpt)), data_path(args.data), run_path(args.out), ecfg, tcfg,
                        resume=args.resume, progress=not args.quiet, init=args.init)
    n = sum(p.numel() for p in tr.enc.parameters()) / 1e6
    print(f"training the encoder on {tr.device}: {len(tr.train)} train windows, {n:.2f} M params, mask "
          f"{tr.ecfg.mask}{f' ({tr.ecfg.unmasked:.0%} of windows whole)' if tr.ecfg.unmasked else ''}, generator {tr.model.path} (hash {tr.model.hash}), from iteration {tr.iteration}")
    if tr.init_report and tr.init_report["fresh"]:
        fresh = sorted({k.split(".")[0] for k in tr.init_report["fresh"]})
        print(f"from {args.init}: {len(tr.init_report['copied'])} tensors copied; freshly initialised "
              f"(absent there or of another shape): {', '.join(fresh)}")
    tr.run()
    print(f"encoder: {tr.out / 'encoder.safetensors'} (iteration {tr.iteration}, test MPJPE "
          f"{tr.final_eval['test_mpjpe_cm']:.2f} cm)")
    return 0


@_clean_errors
def cmd_eval_encoder(args) -> int:
    from modi.data.dataset import load_dataset
    from modi.evaluation.encoder_eval import eval_encoder

    set_threads(args.threads)
    model, enc = _load(args)
    res = eval_encoder(model, enc, load_dataset(data_path(args.data)), n=args.n, steps=args.steps, batch=args.batch,
                       refine=args.refine, continuity=not args.no_continuity, progress=not args.json,
                       official_steps=args.official_steps)
    if args.json:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(f"{k:32s} {v}")
    return 0


@_clean_errors
def cmd_eval_clips(args) -> int:
    from modi.evaluation.clip_eval import data_jump_p99, load_clips, summarize, whole_clip_errors

    set_threads(args.threads)
    model, enc = _load(args)
    clips = load_clips(args.input, model)
    p99 = None
    if not args.no_data:
        from modi.data.dataset import load_dataset

        p99 = data_jump_p99(model, load_dataset(data_path(args.data)))
    out = []
    for method in args.method or ["default"]:
        rows = whole_clip_errors(model, enc, clips, method, p99)
        out.append({"method": method, "summary": summarize(rows), "clips": rows})
    if args.json:
        print(json.dumps(out))
        return 0
    for res in out:
        print(f"method {res['method']}: " + ", ".join(f"{k} {v}" for k, v in res["summary"].items()))
        for r in res["clips"]:
            print(f"  {r['clip'][:44]:44s} {r['frames']:5d} fr  {r['err_cm']:6.2f} cm (world {r['world_cm']:6.2f})  "
                  f"seam jump {r['seam_jump_max']:5.2f} (input {r['input_jump_at_seams']:5.2f}, p99 {r['p99']:.2f}, "
                  f"{r['seams_visible']}/{r['seams']} visible)  {r['s_per_10s']:.2f} s / 10 s "
                  f"(cpu {r['cpu_s_per_10s']:.2f})")
    return 0


@_clean_errors
def cmd_app(args) -> int:
    from modi.apps import clips as apps

    set_threads(args.threads)
    model, enc = _load(args, args.cmd)
    clip = apps.load_clip(args.input, model)
    args._input_clip = clip
    extra = None
    if args.cmd == "invert" and args.optimize:
        out = apps.invert_clip(model, enc, clip, optimize=args.optimize, from_encoder=args.from_encoder)
    elif args.cmd == "invert":
        rec = apps.reconstruct_clip(model, enc, clip, steps=args.steps, stride=args.stride, root=args.root)
        out = rec.clip
        print(f"fit: {rec.frame_error_cm.mean():.2f} cm mean joint error per frame (root-relative), worst frame "
              f"{rec.frame_error_cm.max():.2f} cm; {len(rec.starts)} windows")
    elif args.cmd == "complete":
        out = apps.complete(model, enc, clip, args.prefix, args.frames)
    elif args.cmd == "inbetween":
        out = apps.inbetween(model, enc, clip, args.keep)
    elif args.cmd == "fuse":
        out, extra = apps.fuse(model, enc, clip, apps.load_clip(args.second, model), args.cut, args.b_from,
                               align=not args.no_align, regenerate=args.regenerate)
    elif args.cmd == "denoise":
        out, extra = apps.denoise(model, enc, clip, args.sigma, args.seed)
    else:
        frames = tuple(int(x) for x in args.frames.split(":")) if args.frames else None
        out, extra = apps.edit_spatial(model, enc, clip, args.joint, args.angle, args.axis, frames)
    return _finish(args, model, out, extra, args.input_out)


def _common(p, enc_default: str | None = None) -> None:
    add_ckpt(p)
    add_encoder(p, enc_default or "beside --ckpt, $MODI_ENCODER, else the shipped encoder")
    add_threads(p)


def _app(sub, name, help_text, description, enc_default=None):
    p = sub.add_parser(name, help=help_text, description=description)
    p.add_argument("input", help="input .bvh (joints matched by name; any frame rate, resampled to 30 fps)")
    p.add_argument("--out", required=True, help="output .bvh")
    p.add_argument("--png", default=None, help="also write an input/output contact sheet PNG")
    _common(p, enc_default)
    p.set_defaults(func=cmd_app, input_out=None)
    return p


def register(sub) -> None:
    p = sub.add_parser("train-encoder", help="train the encoder (motion -> W+) against a frozen generator",
                       description="Train an encoder into W+ for the generator --ckpt on the dataset's train "
                                   "split. The run folder holds checkpoint.safetensors (exact resume), "
                                   "encoder.safetensors, log.jsonl and samples/.")
    p.add_argument("--out", required=True, metavar="RUN",
                   help="run folder; a bare name is a run in $MODI_RUNS (default ~/.cache/modi/runs)")
    add_ckpt(p, "generator the encoder inverts")
    add_data(p, "the generator's dataset file")
    p.add_argument("--minutes", type=float_in(0.0), default=30.0,
                   help="wall-time budget across resumes; the learning-rate schedule follows it (0: iterations "
                        "only, exactly reproducible)")
    p.add_argument("--iters", type=positive_int, default=100_000, help="iteration limit")
    p.add_argument("--resume", action="store_true", help="continue exactly from RUN/checkpoint.safetensors")
    p.add_argument("--init", default=None, metavar="ENC",
                   help="start from this encoder's weights (every tensor that fits is copied)")
    p.add_argument("--mask", default="none",
                   help="none | prefix:N | inbetween:N (N frames kept; N may be a range A-B drawn per sample)")
    p.add_argument("--batch", type=positive_int, default=16, help="windows per iteration")
    add_threads(p)
    add_quiet(p)
    adv = p.advanced()
    adv.add_argument("--unmasked", type=fraction, default=0.0,
                     help="with --mask: share of windows shown whole, so one encoder also inverts whole windows")
    adv.add_argument("--lr", type=positive_float, default=0.002, help="peak Adam learning rate")
    adv.add_argument("--level", type=count, default=1, help="backbone level feeding the head (0 = coarsest)")
    adv.add_argument("--reduce", type=positive_int, default=None,
                     help="channels per entity after the 1x1 reduction (default: 48)")
    adv.add_argument("--hidden", type=positive_int, default=None,
                     help="width of the shared trunk before the per-slot heads (default: 512)")
    adv.add_argument("--fine", type=count, default=None,
                     help="finer backbone levels that also feed the trunk; they start at zero, so --init keeps "
                          "the encoder's function (default: 0)")
    add_seed(adv)
    adv.add_argument("--device", default="auto", help="auto (CUDA when present), cpu, cuda ...")
    add_intervals(adv, {"ckpt": 250, "eval": 250, "sample": 500, "log": 10})
    p.set_defaults(func=cmd_train_encoder)

    p = sub.add_parser("eval-encoder", help="encoder vs optimisation on test windows: joint error, time, seams",
                       description="Mean joint position error (cm, root-aligned and global), rotation error and "
                                   "time per clip of the encoder against Adam on W+, on evenly spaced test "
                                   "windows, and the prediction-from-prefix seam check.")
    _common(p)
    add_data(p, "dataset file (its test split is used)")
    p.add_argument("--n", type=positive_int, default=32, help="test windows (optimisation is slow: keep it modest)")
    add_json(p)
    adv = p.advanced()
    adv.add_argument("--steps", type=int_list(), default="100,1000", metavar="LIST",
                     help="optimisation step counts to compare, comma-separated")
    adv.add_argument("--batch", type=positive_int, default=32, help="clips optimised together")
    adv.add_argument("--refine", type=int_list(), default="10", metavar="LIST",
                     help="also the encoder + this many Adam steps (comma-separated, '' for none)")
    adv.add_argument("--official-steps", type=int_list(), default="100", metavar="LIST",
                     help="also the official code's optimisation (random start, constant lr 0.1) at these step "
                          "counts ('' for none)")
    adv.add_argument("--no-continuity", action="store_true", help="skip the prediction-from-prefix seam check")
    p.set_defaults(func=cmd_eval_encoder)

    p = sub.add_parser("eval-clips", help="whole-clip reconstruction of BVH clips: joint error, seams, time",
                       description="Reconstruct each BVH through the generator and report the mean per-frame joint "
                                   "error (cm, root-relative), the velocity jump at window seams against the data's "
                                   "99th percentile and seconds per 10 s of motion (wall and CPU).")
    p.add_argument("input", nargs="+", help="input .bvh files")
    p.add_argument("--method", action="append", default=None, metavar="SPEC",
                   help="repeatable: default | windows | windows+N | key=value,... with keys steps, stride, root, "
                        "lr, min_error, ref_error, trim (see modi.evaluation.clip_eval)")
    _common(p)
    add_data(p, "dataset file (the 99th percentile of its test windows' velocity jumps)")
    p.add_argument("--no-data", action="store_true", help="take the 99th percentile from the clips themselves")
    add_json(p)
    p.set_defaults(func=cmd_eval_clips)

    p = _app(sub, "invert", "project a BVH into W+ and decode it: G(I(m))",
             "Reconstruct a BVH clip with the generator: windows encoded into W+, refined together for a few "
             "Adam steps and blended across seams; the input's root trajectory is kept (--root model: the "
             "generator's).")
    p.add_argument("--steps", type=count, default=None,
                   help=f"Adam steps refining all windows together (0: the encoder alone; default: "
                        f"{INVERT_ONE_WINDOW_STEPS} for a clip of up to 64 frames, else {INVERT_STEPS})")
    p.add_argument("--stride", type=int_in(1, 64), default=None,
                   help=f"frames between window starts (default: {INVERT_STRIDE})")
    p.add_argument("--root", choices=["input", "model"], default="input",
                   help="root trajectory (ground velocity, height) from the input or from the generator")
    p.add_argument("--optimize", type=count, default=0, metavar="STEPS",
                   help="instead, the per-window path: Adam steps on each window's W+ from w̄ (the root from the "
                        "generator)")
    p.add_argument("--from-encoder", action="store_true",
                   help="with --optimize: start the steps from the encoder's W+ (the world-space path is fitted too)")
    p = _app(sub, "complete", "prediction from a prefix: keep the first N frames, generate the rest",
             "Keep the first --prefix frames exactly and let the generator continue the motion.",
             "the shipped prefix encoder, else the shipped encoder")
    p.add_argument("--prefix", type=positive_int, required=True, help="frames kept exactly")
    p.add_argument("--frames", type=positive_int, default=None, help="output length (default: the input's)")
    p = _app(sub, "inbetween", "keep the first and last N frames, generate the frames between them",
             "Keep --keep frames at each end exactly and generate a natural motion between them.",
             "the shipped in-between encoder, else the shipped encoder")
    p.add_argument("--keep", type=positive_int, required=True, help="frames kept exactly at each end")
    p = _app(sub, "fuse", "A's frames before the cut, then B's: a natural transition",
             "Join two clips: A up to --cut, then B, with the generator making the transition natural.")
    p.add_argument("second", help="second .bvh (B)")
    p.add_argument("--cut", type=positive_int, required=True, help="frames taken from A")
    p.add_argument("--b-from", type=count, default=None, help="B's first frame used (default: the cut)")
    p.add_argument("--no-align", action="store_true", help="do not turn B to A's heading at the cut")
    p.add_argument("--regenerate", type=positive_int, default=None, metavar="K",
                   help="regenerate only ±K frames around the cut (default: the whole motion, as the paper)")
    p.add_argument("--input-out", default=None, help="also write the naive splice")
    p = _app(sub, "denoise", "a natural, smooth version of a noisy motion",
             "Project a noisy clip through the generator, which keeps only natural motion.")
    p.add_argument("--sigma", type=float_in(0.0), default=0.0,
                   help="first add this much noise (normalised units; for a demo)")
    add_seed(p, "seed of the added noise")
    p.add_argument("--input-out", default=None, help="also write the noisy input used")
    p = _app(sub, "edit-spatial", "make a roughly edited motion natural (optionally apply the rough edit)",
             "Project a roughly edited clip through the generator; --joint applies a rough rotation first.")
    p.add_argument("--joint", default=None, help="apply a rough edit to this joint first (e.g. UpperArm_R)")
    p.add_argument("--angle", type=float_in(-360.0, 360.0), default=110.0, help="degrees added by the rough edit")
    p.add_argument("--axis", default="y", choices=["x", "y", "z"], help="local axis of the rough edit")
    p.add_argument("--frames", default=None, metavar="A:B", help="frames edited (default: the second half)")
    p.add_argument("--input-out", default=None, help="also write the edited input")
