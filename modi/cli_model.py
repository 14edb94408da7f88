"""Subcommands that need a model: train, generate, bench (registered into ``modi``)."""
from __future__ import annotations

import json


def cmd_train(args) -> int:
    import torch

    from .generator import ModelConfig
    from .train import MODEL_OVERRIDABLE, RESUME_OVERRIDABLE, TrainConfig, Trainer

    if args.threads:
        torch.set_num_threads(args.threads)

    mcfg = ModelConfig(arch=args.arch, scaler=args.scaler, n_inplace=args.inplace, width=args.width,
                       n_mlp=args.n_mlp, output_blur=args.output_blur or 0.0)
    # Schedule flags left out (None) take TrainConfig's defaults; typed on a --resume, they change
    # the saved run's settings.
    given = {k: getattr(args, k) for k in RESUME_OVERRIDABLE if getattr(args, k) is not None}
    tcfg = TrainConfig(batch=args.batch, iters=args.iters, device=args.device, seed=args.seed,
                       minutes=args.minutes, **given)
    given.update({k: getattr(args, k) for k in MODEL_OVERRIDABLE if getattr(args, k) is not None})
    continued = args.resume or args.init_gen
    trainer = Trainer(args.data, args.out, mcfg, tcfg, resume=args.resume, progress=not args.quiet,
                      overrides=given if continued else None, init_gen=args.init_gen, d_warmup=args.d_warmup)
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
    from .generate import generate

    out = generate(args.ckpt, args.out, n=args.n, seed=args.seed, truncation=args.truncation,
                   clean_feet=args.clean_feet)
    print(f"wrote {out['n']} motions to {args.out}: BVH files, {out['npz']}, {out['png']}")
    return 0


def cmd_bench(args) -> int:
    if args.what == "render":
        from explorer.render.bench import run_render_bench

        res = run_render_bench()
    else:
        from .bench import run_model_bench

        res = run_model_bench(args.ckpt, quick=args.quick)
    if args.json:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(f"{k:28s} {v:.2f}" if isinstance(v, float) else f"{k:28s} {v}")
    return 0


def cmd_export(args) -> int:
    from pathlib import Path

    from .checkpoint import export_generator

    meta = export_generator(args.ckpt, args.out, half=not args.float32)
    size = Path(args.out).stat().st_size / 1e6
    print(f"wrote {args.out} ({size:.1f} MB, {meta['precision']}, iteration {meta.get('iteration')})")
    return 0


def register(sub) -> None:
    p = sub.add_parser("train", help="train the MoDi generator and discriminator")
    p.add_argument("--data", required=True, help="dataset file from `modi data prepare`")
    p.add_argument("--out", required=True, help="run folder (checkpoint, log.jsonl, losses.png, samples/)")
    p.add_argument("--resume", action="store_true", help="continue exactly from RUN_DIR/checkpoint.safetensors")
    p.add_argument("--init-gen", default=None, metavar="CKPT",
                   help="start a new run from CKPT's generator (an export such as assets/default.safetensors, or a "
                        "run's checkpoint) with its saved settings and iteration count and a fresh discriminator; "
                        "schedule flags you type change those settings, as on --resume")
    p.add_argument("--d-warmup", type=int, default=500,
                   help="with --init-gen: iterations in which the fresh discriminator trains alone (default 500)")
    p.add_argument("--iters", type=int, default=80_000, help="total iteration limit (counted from 0 across resumes)")
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--minutes", type=float, default=None, help="stop (with a checkpoint) after this wall time")
    p.add_argument("--device", default="auto", help="auto (CUDA when present), cpu, cuda, cuda:1 ...")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--ckpt-every", type=int, default=None)
    p.add_argument("--sample-every", type=int, default=None)
    p.add_argument("--log-every", type=int, default=None)
    p.add_argument("--foot-weight", type=float, default=None, help="foot-skate loss weight (paper and default: 1, BVH units); with --resume, changes the saved run's")
    p.add_argument("--g-lr", type=float, default=None, help="generator Adam lr (default 0.002); with --resume, "
                   "changes the saved run's (e.g. halve both to settle a long run)")
    p.add_argument("--d-lr", type=float, default=None, help="discriminator Adam lr (default 0.002); with --resume, "
                   "changes the saved run's")
    p.add_argument("--foot-start", type=int, default=None, help="iteration at which the foot losses switch on")
    p.add_argument("--foot-ramp", type=int, default=None, help="iterations to ramp the foot losses to full weight")
    p.add_argument("--arch", choices=["skeleton", "non-skeleton"], default="skeleton",
                   help="ablation: plain 2-D convs on the entity x time grid")
    p.add_argument("--scaler", choices=["conv", "pool"], default="conv",
                   help="ablation: skeleton pooling/unpooling instead of the convolutional scaler")
    p.add_argument("--inplace", type=int, default=2, help="in-place convs per level (ablation: 1)")
    p.add_argument("--width", type=float, default=1.0, help="channel width multiplier")
    p.add_argument("--n-mlp", type=int, default=8, help="mapping network depth")
    p.add_argument("--output-blur", type=float, default=None, metavar="SIGMA",
                   help="not in the paper: fixed Gaussian low-pass (sigma in frames) on G's output in time, "
                        "against jitter (default 0: none); with --resume, switches it on for the saved run")
    p.add_argument("--d-contacts", choices=("raw", "prob"), default=None,
                   help="what D sees of the contact channels: raw values, or σ(12(c-0.5)) for real and fake")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's choice)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("generate", help="sample motions: BVH files, latents/joints npz and a contact sheet")
    p.add_argument("--ckpt", default=None, help="checkpoint (default: the shipped assets/ model)")
    p.add_argument("--n", type=int, default=16)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--truncation", type=float, default=1.0)
    p.add_argument("--clean-feet", action="store_true", help="IK foot-contact clean-up")
    p.add_argument("--out", required=True)
    p.set_defaults(func=cmd_generate)

    p = sub.add_parser("export", help="small inference checkpoint (EMA generator, fp16) from a training run")
    p.add_argument("--ckpt", required=True, help="training checkpoint (RUN_DIR/checkpoint.safetensors)")
    p.add_argument("--out", required=True, help="e.g. assets/default.safetensors")
    p.add_argument("--float32", action="store_true", help="keep float32 weights")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("bench", help="benchmarks: the generator/training (default) or the renderer")
    p.add_argument("what", nargs="?", choices=["model", "render"], default="model")
    p.add_argument("--ckpt", default=None, help="checkpoint to time (default: a fresh default-size model)")
    p.add_argument("--quick", action="store_true", help="fewer repetitions")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_bench)
