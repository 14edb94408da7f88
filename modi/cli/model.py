"""Subcommands that need a model: train, generate, bench (registered into ``modi``)."""
from __future__ import annotations

import argparse
import json

from modi.cli.options import (
    add_ckpt,
    add_data,
    add_encoder,
    add_intervals,
    add_json,
    add_quiet,
    add_seed,
    add_threads,
    add_truncation,
    count,
    data_path,
    float_in,
    int_in,
    positive_float,
    positive_int,
    recorded_dataset,
    set_threads,
)
from modi.train.runs import describe_resume, run_path

MAX_GENERATE = 10_000
SHEET_PAGE = 16


def cmd_train(args) -> int:
    from modi.nn.generator import ModelConfig
    from modi.train.gan import MODEL_OVERRIDABLE, RESUME_OVERRIDABLE, TrainConfig, Trainer

    set_threads(args.threads)
    mcfg = ModelConfig(arch=args.arch, scaler=args.scaler, n_inplace=args.inplace, width=args.width,
                       n_mlp=args.n_mlp, output_blur=args.output_blur or 0.0)
    # Schedule flags left out (None) take TrainConfig's defaults; typed on a --resume, they change
    # the saved run's settings.
    given = {k: getattr(args, k) for k in RESUME_OVERRIDABLE if getattr(args, k) is not None}
    tcfg = TrainConfig(batch=args.batch, iters=args.iters, device=args.device, seed=args.seed,
                       minutes=args.minutes, **given)
    given.update({k: getattr(args, k) for k in MODEL_OVERRIDABLE if getattr(args, k) is not None})
    continued = args.resume or args.init_gen
    out = run_path(args.out)
    recorded = recorded_dataset(out / "checkpoint.safetensors") if args.resume else None
    trainer = Trainer(data_path(args.data, recorded), out, mcfg, tcfg, resume=args.resume, progress=not args.quiet,
                      overrides=given if continued else None, init_gen=args.init_gen, d_warmup=args.d_warmup)
    if trainer.dist.main and args.resume:
        print(describe_resume(out, trainer.resumed_meta))
    if trainer.dist.main and continued and given:
        print(f"{'resumed' if args.resume else 'started'} with changed settings: "
              + ", ".join(f"{k}={v}" for k, v in given.items()))
    if trainer.dist.main and args.init_gen:
        print(f"generator from {args.init_gen} (iteration {trainer.iteration}); a fresh discriminator trains alone "
              f"until iteration {trainer.tcfg.g_start}")
    if trainer.dist.main:
        print(f"training on {trainer.device} x{trainer.dist.world}: {len(trainer.data)} windows, "
              f"G {sum(p.numel() for p in trainer.G.parameters()) / 1e6:.2f} M params, "
              f"W+ {trainer.G.n_latent} x {trainer.mcfg.latent_dim}, from iteration {trainer.iteration}")
    trainer.run()
    if trainer.dist.main:
        print(f"checkpoint: {trainer.out / 'checkpoint.safetensors'} (iteration {trainer.iteration})")
    return 0


def cmd_generate(args) -> int:
    from modi.apps.generate import generate

    bar = None
    if args.seconds is not None:
        from tqdm import tqdm

        bar = tqdm(total=round(args.seconds * 30), unit="frame", desc="continuing", disable=args.quiet)

    def progress(done, total):
        bar.update(done - bar.n)
    try:
        out = generate(args.ckpt, args.out, n=args.n, seed=args.seed, truncation=args.truncation,
                       clean_feet=args.clean_feet, sheet_page=SHEET_PAGE, seconds=args.seconds,
                       encoder=args.encoder, progress=progress if bar is not None else None)
    finally:
        if bar is not None:
            bar.close()
    sheets = out["png"] if len(out["png"]) <= 2 else [out["png"][0], "...", out["png"][-1]]
    print(f"wrote {out['n']} motions to {args.out}: BVH files, {out['npz']}, {', '.join(map(str, sheets))}")
    return 0


def cmd_bench(args) -> int:
    from modi.evaluation.bench import run_model_bench

    res = run_model_bench(args.ckpt, quick=args.quick, compile=args.compile)
    if args.json:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(f"{k:28s} {v:.2f}" if isinstance(v, float) else f"{k:28s} {v}")
    return 0


def cmd_export(args) -> int:
    from pathlib import Path

    from modi.io.checkpoint import export_generator

    meta = export_generator(args.ckpt, args.out, half=not args.float32)
    size = Path(args.out).stat().st_size / 1e6
    print(f"wrote {args.out} ({size:.1f} MB, {meta['precision']}, iteration {meta.get('iteration')})")
    return 0


def register(sub) -> None:
    p = sub.add_parser("train", help="train the MoDi generator and discriminator (resumable; Ctrl-C saves)",
                       description="Train MoDi on a prepared dataset. The run folder holds checkpoint.safetensors "
                                   "(exact resume), log.jsonl, losses.png and samples/. Under torchrun every rank "
                                   "trains a shard of each batch and rank 0 writes.")
    add_data(p, recorded="the run (with --resume)")
    p.add_argument("--out", required=True, metavar="RUN",
                   help="run folder; a bare name is a run in $MODI_RUNS (default ~/.cache/modi/runs)")
    p.add_argument("--resume", action="store_true", help="continue exactly from RUN/checkpoint.safetensors")
    p.add_argument("--init-gen", default=None, metavar="CKPT",
                   help="start a new run from CKPT's generator (an export or a run's checkpoint) with its settings "
                        "and iteration count and a fresh discriminator")
    p.add_argument("--minutes", type=positive_float, default=None,
                   help="stop with a checkpoint after this wall time (default: no limit)")
    p.add_argument("--iters", type=positive_int, default=80_000, help="total iteration limit, counted across resumes")
    p.add_argument("--batch", type=positive_int, default=16, help="windows per iteration (all ranks together)")
    add_threads(p)
    p.add_argument("--device", default="auto", help="auto (CUDA when present), cpu, cuda, cuda:1 ...")
    add_seed(p)
    add_quiet(p)
    adv = p.advanced()
    adv.add_argument("--d-warmup", type=count, default=500,
                     help="with --init-gen: iterations in which the fresh discriminator trains alone")
    add_intervals(adv, {"ckpt": 2000, "snapshot": 1000, "sample": 2000, "log": 10}, resumable=True)
    adv.add_argument("--g-lr", type=positive_float, default=None,
                     help="generator Adam learning rate (default: the run's, 0.002 for a new one)")
    adv.add_argument("--d-lr", type=positive_float, default=None,
                     help="discriminator Adam learning rate (default: the run's, 0.002 for a new one)")
    adv.add_argument("--foot-weight", type=float_in(0.0), default=None,
                     help="foot-skate loss weight (default: the run's, 1 as in the paper)")
    adv.add_argument("--foot-start", type=count, default=None, help="iteration at which the foot losses switch on")
    adv.add_argument("--foot-ramp", type=count, default=None, help="iterations to ramp the foot losses to full weight")
    adv.add_argument("--d-contacts", choices=("raw", "prob"), default=None,
                     help="what D sees of the contact channels: raw values or σ(12(c-0.5)) (default: raw)")
    adv.add_argument("--output-blur", type=float_in(0.0), default=None, metavar="SIGMA",
                     help="fixed Gaussian low-pass in time on G's output, σ in frames; not in the paper "
                          "(default: 0, none)")
    adv.add_argument("--mirror", action=argparse.BooleanOptionalAction, default=None,
                     help="also train on every window's left/right mirror image (default: on for a new run; a "
                          "continued run keeps its setting unless this is given)")
    adv.add_argument("--arch", choices=["skeleton", "non-skeleton"], default="skeleton",
                     help="ablation: non-skeleton uses plain 2-D convs on the entity x time grid")
    adv.add_argument("--scaler", choices=["conv", "pool"], default="conv",
                     help="ablation: pool uses skeleton pooling/unpooling instead of the convolutional scaler")
    adv.add_argument("--inplace", type=positive_int, default=2, help="in-place convolutions per level")
    adv.add_argument("--width", type=positive_float, default=1.0, help="channel width multiplier")
    adv.add_argument("--n-mlp", type=positive_int, default=8, help="mapping network depth")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("generate", help="sample motions: BVH files, an npz of latents and joints, contact sheets",
                       description="Sample N motions from a generator and write one BVH each, motions.npz (seeds, "
                                   f"W, joints, contacts) and contact sheets of up to {SHEET_PAGE} motions a page.")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    add_ckpt(p)
    p.add_argument("--n", type=int_in(1, MAX_GENERATE), default=16, help="motions to sample")
    add_seed(p, "run seed (the same seed gives the same motions)")
    add_truncation(p)
    p.add_argument("--clean-feet", action=argparse.BooleanOptionalAction, default=True,
                   help="IK foot clean-up: plant feet while in contact (default: on; it leaves FID, precision and "
                        "recall unchanged, docs/results.md)")
    p.add_argument("--seconds", type=float_in(0.0, 3600.0, lo_open=True), metavar="S",
                   help="make each motion S seconds long: past the generator's 64 frames (2.1 s) it goes on, "
                        "each next 0.8 s predicted from the last frames through the encoder (default: 64 frames)")
    add_encoder(p, "for --seconds: beside --ckpt, $MODI_ENCODER, else the shipped encoder")
    add_quiet(p)
    p.set_defaults(func=cmd_generate)

    p = sub.add_parser("export", help="small inference checkpoint (EMA generator, fp16) from a training run")
    p.add_argument("--ckpt", required=True, help="training checkpoint (RUN/checkpoint.safetensors) or encoder file")
    p.add_argument("--out", required=True, help="output .safetensors")
    p.add_argument("--float32", action="store_true", help="keep float32 weights")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("bench", help="time generation and a training iteration on this machine",
                       description="Generator latency and throughput (the training path, g_*, and the fused "
                                   "inference path, g_fused_*) and the cost of one training iteration. "
                                   "The renderer has its own: python -m explorer.render.bench.")
    p.add_argument("--ckpt", default=None, help="checkpoint to time (default: a fresh model of the default size)")
    p.add_argument("--quick", action="store_true", help="fewer repetitions")
    p.add_argument("--compile", action="store_true",
                   help="also time torch.compile of the fused path (g_compile_*; minutes on a small CPU)")
    add_json(p)
    p.set_defaults(func=cmd_bench)
