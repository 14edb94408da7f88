"""Encoder subcommands: train-encoder, eval-encoder and the BVH applications (invert, complete,
inbetween, fuse, denoise, edit-spatial). Registered into ``modi`` by ``register(sub)``."""
from __future__ import annotations

import functools
import json
import sys

from .errors import CheckpointError, ModiError

TASK_MASK = {"complete": "prefix", "inbetween": "inbetween"}


def _clean_errors(fn):
    """Bad argument values (ValueError from the library) print as errors, not tracebacks."""
    @functools.wraps(fn)
    def run(args):
        try:
            return fn(args)
        except ValueError as exc:
            raise ModiError(str(exc)) from None
    return run


def _threads(args) -> None:
    if getattr(args, "threads", None):
        import torch

        torch.set_num_threads(args.threads)


def _gen_path(args) -> str:
    from .assets import resolve_checkpoint

    try:
        return str(resolve_checkpoint(args.gen))
    except CheckpointError as exc:
        raise CheckpointError(str(exc).replace("--ckpt PATH", "--gen PATH")) from None


def _model(args):
    from .model import Model

    return Model.load(_gen_path(args))


def _load(args, task: str = "none"):
    from .assets import resolve_encoder
    from .encoder import load_encoder, parse_mask

    model = _model(args)
    enc = load_encoder(resolve_encoder(args.encoder, TASK_MASK.get(task, "none")), model)
    want = TASK_MASK.get(task)
    if want and parse_mask(enc.cfg.mask)[0] != want:
        how = ("it reads each window both masked and with the unknown frames filled, and keeps the smoother "
               "join" if parse_mask(enc.cfg.mask)[0] == "none" else "expect a poorer result")
        print(f"note: this encoder was trained with mask {enc.cfg.mask!r}, not {want}:N; {how} (one trained "
              f"with `modi train-encoder --mask {want}:N` predicts the unknown frames better)", file=sys.stderr)
    return model, enc


def _finish(args, model, out, inp=None, inp_path=None) -> int:
    from .apps import save_clip

    save_clip(out, model, args.out)
    msg = f"wrote {args.out} ({out.num_frames} frames at 30 fps)"
    if inp is not None and inp_path:
        save_clip(inp, model, inp_path)
        msg += f"; input as used: {inp_path}"
    if args.png:
        from .motion import clip_fk
        from .plots import contact_sheet
        import numpy as np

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
    from .encoder import EncoderConfig
    from .train_encoder import EncoderTrainConfig, EncoderTrainer

    _threads(args)
    widths = {k: v for k, v in (("reduce", args.reduce), ("hidden", args.hidden), ("fine", args.fine),
                                ("slot_rank", args.slot_rank), ("passes", args.passes)) if v is not None}
    ecfg = EncoderConfig(level=args.level, mask=args.mask, unmasked=args.unmasked, **widths)
    tcfg = EncoderTrainConfig(batch=args.batch, iters=args.iters, lr=args.lr, minutes=args.minutes or None,
                              seed=args.seed,
                              device=args.device, ckpt_every=args.ckpt_every, eval_every=args.eval_every,
                              sample_every=args.sample_every, log_every=args.log_every)
    tr = EncoderTrainer(_gen_path(args), args.data, args.out, ecfg, tcfg, resume=args.resume,
                        progress=not args.quiet, init=args.init)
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
    from .data import load_dataset
    from .inversion import eval_encoder

    _threads(args)
    model, enc = _load(args)
    steps = tuple(int(s) for s in args.steps.split(",") if s.strip())
    refine = tuple(int(s) for s in args.refine.split(",") if s.strip())
    official = tuple(int(s) for s in args.official_steps.split(",") if s.strip())
    res = eval_encoder(model, enc, load_dataset(args.data), n=args.n, steps=steps, batch=args.batch, refine=refine,
                       continuity=not args.no_continuity, progress=not args.json, official_steps=official)
    if args.json:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(f"{k:32s} {v}")
    return 0


@_clean_errors
def cmd_app(args) -> int:
    from . import apps

    _threads(args)
    model, enc = _load(args, args.cmd)
    clip = apps.load_clip(args.input, model)
    args._input_clip = clip
    extra = None
    if args.cmd == "invert":
        out = apps.invert_clip(model, enc, clip, optimize=args.optimize, from_encoder=args.from_encoder)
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


def _common(p, what: str) -> None:
    p.add_argument("--gen", default=None, help="generator checkpoint (default: assets/default.safetensors)")
    p.add_argument("--encoder", default=None, help=f"encoder checkpoint (default: {what})")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")


def _app(sub, name, help_text, enc_default="assets/encoder.safetensors"):
    p = sub.add_parser(name, help=help_text)
    p.add_argument("input", help="input .bvh (joints matched by name; any frame rate, resampled to 30 fps)")
    p.add_argument("--out", required=True, help="output .bvh")
    p.add_argument("--png", default=None, help="also write an input/output contact sheet PNG")
    _common(p, enc_default)
    p.set_defaults(func=cmd_app, input_out=None)
    return p


def register(sub) -> None:
    p = sub.add_parser("train-encoder", help="train the encoder (motion -> W+) against a frozen generator")
    p.add_argument("--gen", default=None, help="generator checkpoint (default: assets/default.safetensors)")
    p.add_argument("--data", required=True, help="dataset file (the generator's); trains on the train split")
    p.add_argument("--out", required=True, help="run folder: checkpoint, encoder.safetensors, log.jsonl, samples/")
    p.add_argument("--mask", default="none",
                   help="none | prefix:N | inbetween:N (N frames kept; N may be a range A-B drawn per sample)")
    p.add_argument("--unmasked", type=float, default=0.0,
                   help="with a --mask: share of training windows shown whole (e.g. 0.5), so one encoder serves "
                        "inversion and the masked task")
    p.add_argument("--iters", type=int, default=100_000, help="iteration limit (default: the time budget decides)")
    p.add_argument("--minutes", type=float, default=30.0,
                   help="total wall-time budget across resumes, default 30; the LR schedule follows it "
                        "(0: none, iterations only, exactly reproducible)")
    p.add_argument("--resume", action="store_true", help="continue exactly from RUN/checkpoint.safetensors")
    p.add_argument("--init", default=None, help="start from this encoder's weights (e.g. fine-tune it for a mask, or for a "
                        "retrained generator of the same shape); it is then trained for --gen")
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--lr", type=float, default=0.002)
    p.add_argument("--level", type=int, default=1, help="backbone level feeding the head (0 = coarsest)")
    p.add_argument("--reduce", type=int, default=None,
                   help="channels per entity after the 1x1 reduction (default 48)")
    p.add_argument("--hidden", type=int, default=None,
                   help="width of the shared trunk before the per-slot heads (default 512)")
    p.add_argument("--fine", type=int, default=None,
                   help="finer backbone levels whose features also feed the trunk (default 0); their weights "
                        "start at zero, so --init from a plain encoder starts from its function")
    p.add_argument("--slot-rank", type=int, default=None,
                   help="rank of a small nonlinear head per W+ slot beside its linear one (default 0: none); it "
                        "starts at zero, so --init from an encoder without one starts from its function")
    p.add_argument("--passes", type=int, default=None,
                   help="encoder passes (default 1); each later pass also reads the residual x - G(w) of the "
                        "pass before, through input weights that start at zero, so --init keeps ENC's function "
                        "(each pass costs one more generator forward at inversion)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="auto")
    p.add_argument("--ckpt-every", type=int, default=250)
    p.add_argument("--eval-every", type=int, default=250)
    p.add_argument("--sample-every", type=int, default=500)
    p.add_argument("--log-every", type=int, default=10)
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's choice)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_train_encoder)

    p = sub.add_parser("eval-encoder", help="test-split MPJPE / rotation error / time: encoder vs optimisation")
    _common(p, "assets/encoder.safetensors")
    p.add_argument("--data", required=True, help="dataset file (uses its test split)")
    p.add_argument("--n", type=int, default=32, help="test windows (optimisation is slow: keep it modest)")
    p.add_argument("--steps", default="100,1000", help="optimisation step counts to compare")
    p.add_argument("--batch", type=int, default=32, help="clips optimised together")
    p.add_argument("--refine", default="10", help="also: encoder + this many Adam steps (comma list; '' for none)")
    p.add_argument("--official-steps", default="100",
                   help="also: the official inverse_optim.py setup (randn init, constant lr 0.1) at these step "
                        "counts ('' for none); ours starts at w-bar with a warm-up/cosine lr schedule")
    p.add_argument("--no-continuity", action="store_true", help="skip the prediction-from-prefix seam check")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_eval_encoder)

    p = _app(sub, "invert", "project a BVH into W+ and decode it: G(I(m))")
    p.add_argument("--optimize", type=int, default=0, metavar="STEPS", help="Adam on W+ instead of the encoder")
    p.add_argument("--from-encoder", action="store_true", help="with --optimize: refine the encoder's W+ (lr scaled to the step count; the world-space trajectory is fitted too)")
    p = _app(sub, "complete", "prediction from a prefix: keep the first N frames, generate the rest",
             "assets/encoder_prefix.safetensors, else assets/encoder.safetensors")
    p.add_argument("--prefix", type=int, required=True, help="frames kept exactly")
    p.add_argument("--frames", type=int, default=None, help="output length (default: the input's)")
    p = _app(sub, "inbetween", "keep the first and last N frames, generate the frames between them",
             "assets/encoder_inbetween.safetensors, else assets/encoder.safetensors")
    p.add_argument("--keep", type=int, required=True, help="frames kept exactly at each end")
    p = _app(sub, "fuse", "A's frames before the cut, then B's: a natural transition")
    p.add_argument("second", help="second .bvh (B)")
    p.add_argument("--cut", type=int, required=True, help="frames taken from A")
    p.add_argument("--b-from", type=int, default=None, help="B's first frame used (default: the cut)")
    p.add_argument("--no-align", action="store_true", help="do not turn B to A's heading at the cut")
    p.add_argument("--regenerate", type=int, default=None, metavar="K",
                   help="only regenerate +-K frames around the cut (default: the whole motion, as the paper)")
    p.add_argument("--input-out", default=None, help="also write the naive splice")
    p = _app(sub, "denoise", "a natural, smooth version of a noisy motion")
    p.add_argument("--sigma", type=float, default=0.0, help="first add this much noise (normalised units; demo)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--input-out", default=None, help="also write the noisy input used")
    p = _app(sub, "edit-spatial", "make a roughly edited motion natural (optionally apply the rough edit)")
    p.add_argument("--joint", default=None, help="apply a rough edit to this joint first (e.g. UpperArm_R)")
    p.add_argument("--angle", type=float, default=110.0, help="degrees added by the rough edit")
    p.add_argument("--axis", default="y", choices=["x", "y", "z"], help="local axis of the rough edit")
    p.add_argument("--frames", default=None, help="A:B frames edited (default: the second half)")
    p.add_argument("--input-out", default=None, help="also write the edited input")
