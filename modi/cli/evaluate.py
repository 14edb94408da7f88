"""Evaluation subcommands: train-classifier, eval, directions, eval-clusters (registered into ``modi``)."""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from modi.cli.options import (
    add_ckpt,
    add_data,
    add_json,
    add_seed,
    add_threads,
    add_truncation,
    data_path,
    float_in,
    fraction,
    int_in,
    positive_float,
    positive_int,
    recorded_dataset,
    set_threads,
)


def _log(args):
    quiet = getattr(args, "json", False) or getattr(args, "quiet", False)
    return (lambda s: print(s, file=sys.stderr, flush=True)) if not quiet else (lambda s: None)


def _ckpt(path) -> str:
    from modi.io.assets import resolve_checkpoint

    return str(resolve_checkpoint(path))


def cmd_train_classifier(args) -> int:
    from modi.data.dataset import load_dataset
    from modi.evaluation.classifier import save_classifier, train_classifier

    set_threads(args.threads)
    args.data = data_path(args.data)
    ds = load_dataset(args.data)
    ds.meta["path"] = args.data
    clf = train_classifier(ds, epochs=args.epochs, batch=args.batch, lr=args.lr, seed=args.seed,
                           min_clips=args.min_clips, heading=args.heading, width=args.width,
                           balance=args.balance, log=lambda s: print(s, flush=True))
    save_classifier(args.out, clf)
    m = clf.meta
    print(f"wrote {args.out} ({Path(args.out).stat().st_size / 1e6:.2f} MB): {len(m['labels'])} labels, "
          f"test accuracy {m['test_accuracy']:.3f} (balanced {m['test_balanced_accuracy']:.3f})")
    for name, acc in m["test_per_class_accuracy"].items():
        print(f"  {name:22s} {acc:6.3f}  (train windows {m['train_counts'][name]})")
    return 0


def cmd_eval(args) -> int:
    from modi.data.dataset import load_dataset
    from modi.evaluation.classifier import load_classifier
    from modi.evaluation.evaluate import evaluate, format_table, json_view, plot_histograms

    set_threads(args.threads)
    log = _log(args)
    t0 = time.perf_counter()
    args.ckpt = [_ckpt(c) for c in args.ckpt or [None]]
    clf = load_classifier(args.classifier)
    ds = load_dataset(data_path(args.data, recorded_dataset(args.ckpt[0])))
    res = evaluate(args.ckpt, ds, clf, n=args.n, seed=args.seed, batch=args.batch, log=log, truncation=args.truncation,
                   clean_feet=args.clean_feet)
    if args.plot:
        plot_histograms(res, clf.labels, args.plot)
        log(f"wrote {args.plot}")
    if args.json:
        print(json.dumps(json_view(res)))
    else:
        print(format_table(res))
        print(f"({args.n} generated motions per checkpoint, psi={args.truncation:g}, seed {args.seed}; real: "
              f"{len(ds.test)} test vs {len(ds.train)} train windows; {time.perf_counter() - t0:.1f} s total)")
    return 0


def cmd_directions(args) -> int:
    from modi.errors import ModiError
    from modi.latent.analysis import GRAD, directions_path, fit_directions
    from modi.model import Model

    set_threads(args.threads)
    log = _log(args)
    args.ckpt = _ckpt(args.ckpt)
    model = Model.load(args.ckpt)
    t0 = time.perf_counter()
    attrs = list(args.attr or [])
    if args.check and attrs and GRAD not in attrs and "grad" not in attrs:
        attrs.append(GRAD)
    dirs, reused, failed = fit_directions(model, args.ckpt, attrs or None, n=args.n, seed=args.seed,
                                          ratio=args.ratio, ortho=args.orthogonalize, force=args.force, log=log)
    if not dirs:
        raise ModiError("no direction could be fitted: " + "; ".join(f"{k}: {v}" for k, v in failed.items()))
    how = "from cached scores/directions" if reused else f"{args.n} motions synthesised and scored"
    print(f"directions: {directions_path(args.ckpt)} ({how}, {time.perf_counter() - t0:.1f} s)")
    print(f"{'direction':26s} {'val acc':>8s} {'rest acc':>9s} {'score mean±std':>18s} {'edit r0':>8s}")
    for name, d in dirs.items():
        md = d.metadata
        if name.endswith(".ortho"):
            continue
        print(f"{name:26s} {d.val_accuracy:8.3f} {d.remaining_accuracy:9.3f} "
              f"{md.get('score_mean', float('nan')):9.3f}±{md.get('score_std', float('nan')):<8.3f}"
              f"{md.get('edit_radius', float('nan')):8.2f}")
    ortho = [k for k in dirs if k.endswith(".ortho")]
    if ortho:
        print("orthogonalised (stored as '<attr>.ortho'; cosine to the raw normal): " + ", ".join(
            f"{k[:-6]} {float(dirs[k].normal @ dirs[k[:-6]].normal):.2f}" for k in ortho))
    for name, why in failed.items():
        print(f"{name:26s} not fitted: {why}")
    if args.gradient:
        from modi.latent.analysis import fit_gradient_directions

        t = time.perf_counter()
        grads = fit_gradient_directions(model, args.ckpt, list(dirs), n=args.n, seed=args.seed, ratio=args.ratio,
                                        n_gradient=args.gradient_n, log=log)
        for name, d in grads.items():
            print(f"{name:26s} {d.val_accuracy:8.3f} {d.remaining_accuracy:9.3f}  (mean gradient of the smooth score "
                  f"over {args.gradient_n} latents; cosine to the SVM normal "
                  f"{float(d.normal @ dirs[d.attr].normal):.2f}; {time.perf_counter() - t:.0f} s)")
        dirs.update(grads)
    if args.path:
        from tqdm import tqdm

        from modi.latent.analysis import fit_path_directions

        t = time.perf_counter()
        with tqdm(total=args.path_iters, desc="path direction", unit="step", disable=getattr(args, "quiet", False),
                  dynamic_ncols=True) as bar:
            def progress(i, stats):
                bar.update(1)
                bar.set_postfix(rise=f"{stats['rise']:.2f}", keep=f"{100 * stats['keep_rms_m']:.1f}cm")

            base = [k for k in dirs if "." not in k]   # the SVM directions, not their variants
            paths = fit_path_directions(model, args.ckpt, base, n=args.n, seed=args.seed, ratio=args.ratio, log=log,
                                        progress=progress, iters=args.path_iters, radius=args.path_radius,
                                        keep_weight=args.path_keep)
        for name, d in paths.items():
            st = d.metadata["path_stats"]
            print(f"{name:26s} {d.val_accuracy:8.3f} {d.remaining_accuracy:9.3f}  (W+ path direction, r = "
                  f"{args.path_radius:g}; smooth-score rise {st['rise']:.2f} over the edit, body joints moved "
                  f"{100 * st['keep_rms_m']:.1f} cm rms; {time.perf_counter() - t:.0f} s)")
        dirs.update(paths)
    if args.check:
        if GRAD not in dirs:
            raise ModiError(f"--check needs the {GRAD} direction, which could not be fitted")
        twins = [GRAD + ".grad", GRAD + ".path"]
        if directions_path(args.ckpt).is_file():   # stored by an earlier --gradient / --path
            from modi.latent.directions import load_directions

            stored = load_directions(directions_path(args.ckpt))
            for twin in twins:
                d = stored.get(twin)
                if twin not in dirs and d is not None and d.metadata.get("params") == dirs[GRAD].metadata.get("params"):
                    dirs[twin] = d
        for name in [GRAD] + twins:
            if name in dirs:
                _check_grad(args, model, name, dirs[name], log)
    return 0


def _print_check(name: str, label: str, res: dict) -> None:
    lo, hi = res["slots"]
    print(f"check {name} ({label}), r = {res['radius']:.2f}, W+ slots {lo}..{hi - 1}: rises monotonically for "
          f"{res['monotonic']:.0%} of {res['n']} fresh latents (7 steps in [-r, r]; no step falls by more than "
          f"{res['tol']:.3f}, last > first; strict {res['strict']:.0%}, 2x tolerance {res['loose']:.0%}); "
          f"bar 90%: {'PASS' if res['monotonic'] >= 0.9 else 'FAIL'}")
    print("  mean score per step: " + " ".join(f"{v:.3f}" for v in res["mean_scores"]))


def _check_grad(args, model, name, d, log) -> None:
    """The monotonic-lift check: at the calibrated edit setting (chosen on separate latents and
    stored with the direction), at the reference radius on all slots, and at any --radius given."""
    from modi.latent.analysis import GRAD, calibrate_edit, check_direction, store_edit_setting

    md = d.metadata
    if args.radius is None:
        if "edit_slots" not in md or args.recalibrate:
            t = time.perf_counter()
            log(f"calibrating the edit setting of {name} on {args.calibrate_n} separate latents")
            calib = calibrate_edit(model, d, GRAD, n=args.calibrate_n)
            d = store_edit_setting(args.ckpt, name, calib)
            md = d.metadata
            print(f"calibrated edit setting of {name}: W+ slots {calib['slots'][0]}..{calib['slots'][1] - 1}, "
                  f"r = {calib['radius']:.2f} (monotonic for {calib['monotonic']:.0%} of {calib['n']} calibration "
                  f"latents, mean rise {calib['rise']:.3f}; {time.perf_counter() - t:.0f} s; stored with the direction)")
            for hi, r, mono, rise in calib["grid"]:
                log(f"  slots 0..{hi - 1} r {r:.2f}: monotonic {mono:.0%}, rise {rise:.3f}")
        label = "calibrated setting" if "calibration" in md or md.get("method") != "path" else "trained setting"
        _print_check(name, label, check_direction(model, d, GRAD, n=args.check_n, steps=7,
                                                  slots=tuple(md["edit_slots"])))
        r0 = md.get("edit_radius_r0", md.get("edit_radius"))
        _print_check(name, "reference radius, all slots",
                     check_direction(model, d, GRAD, n=args.check_n, steps=7, radius=r0))
    for r in args.radius or []:
        _print_check(name, "all slots", check_direction(model, d, GRAD, n=args.check_n, steps=7, radius=r))


def cmd_eval_clusters(args) -> int:
    from modi.data.dataset import load_dataset
    from modi.evaluation.classifier import load_classifier
    from modi.evaluation.evaluate import check_compatible, generated_features, real_features
    from modi.latent.analysis import cluster_scores, encoder_invert
    from modi.model import Model

    set_threads(args.threads)
    args.ckpt = _ckpt(args.ckpt)
    clf = load_classifier(args.classifier)
    model = Model.load(args.ckpt)
    t0 = time.perf_counter()
    gen = generated_features(model, clf, args.n, args.seed, keep_w=True)
    res = {"generated": cluster_scores(gen.w, {"predicted": gen.pred}, k=args.k, seed=args.seed)}
    if args.encoder:
        ds = load_dataset(data_path(args.data, recorded_dataset(args.ckpt)))
        check_compatible(model.skeleton, ds.skeleton, clf, what=args.ckpt)
        w, why = encoder_invert(args.encoder, model, ds.test)
        if w is None:
            res["encoded_test"] = {"skipped": why}
        else:
            real = real_features(ds, "test", clf)
            res["encoded_test"] = cluster_scores(w, {"predicted": real.pred, "true": real.labels}, k=args.k,
                                                 seed=args.seed)
    res["seconds"] = time.perf_counter() - t0
    if args.json:
        print(json.dumps(res))
        return 0
    for name, r in res.items():
        if name == "seconds":
            continue
        if "skipped" in r:
            print(f"{name}: skipped: {r['skipped']}")
            continue
        print(f"{name}: K-means k={r['k']} on {r['n']} W codes; cluster sizes {r['cluster_sizes']}")
        for lab in ("predicted", "true"):
            if lab in r:
                s = r[lab]
                print(f"  vs {lab:9s} labels: purity {s['purity']:.3f} (chance {s['chance_purity']:.3f}, "
                      f"majority class {s['majority']:.3f}), NMI {s['nmi']:.3f} (chance {s['chance_nmi']:.3f})")
    print(f"({res['seconds']:.1f} s)")
    return 0


def _classifier(p) -> None:
    p.add_argument("--classifier", default=None, help="evaluation classifier (default: the shipped one)")


def register(sub) -> None:
    p = sub.add_parser("train-classifier", help="train the action recogniser behind the metrics",
                       description="Train the action recogniser whose features the metrics compare.")
    p.add_argument("--out", required=True, help="output .safetensors")
    add_data(p)
    p.add_argument("--epochs", type=positive_int, default=15, help="passes over the training windows")
    add_threads(p, default=1)
    adv = p.advanced()
    adv.add_argument("--batch", type=positive_int, default=128, help="windows per step")
    adv.add_argument("--lr", type=positive_float, default=2e-3, help="Adam learning rate")
    add_seed(adv)
    adv.add_argument("--min-clips", type=positive_int, default=3, help="drop labels with fewer training clips")
    adv.add_argument("--balance", type=fraction, default=0.5,
                     help="class-balanced sampling exponent: p ∝ count^-balance (0 natural, 1 uniform)")
    adv.add_argument("--heading", choices=["canonical", "any"], default="canonical",
                     help="canonical: turn each window to face +Z in frame 0, with yaw jitter; any: random yaw")
    adv.add_argument("--width", type=positive_int, default=64, help="channel width")
    p.set_defaults(func=cmd_train_classifier)

    p = sub.add_parser("eval", help="FID, KID, precision/recall, diversity, foot skate ... of generators",
                       description="Compare generated motions with the real test windows in the classifier's "
                                   "feature space; several --ckpt give one table.")
    add_ckpt(p, many=True)
    add_data(p, "dataset", recorded="the first checkpoint")
    p.add_argument("--n", type=positive_int, default=2000, help="generated motions per checkpoint")
    add_truncation(p)
    p.add_argument("--clean-feet", action="store_true",
                   help="measure the generated motions after the IK foot clean-up (as modi generate --clean-feet)")
    add_json(p)
    add_threads(p, default=1)
    adv = p.advanced()
    _classifier(adv)
    add_seed(adv)
    adv.add_argument("--batch", type=positive_int, default=64, help="motions synthesised together")
    adv.add_argument("--plot", default=None, metavar="PNG", help="write a PNG of predicted-class histograms")
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("directions", help="fit attribute edit directions in W (linear SVM), cached beside --ckpt",
                       description="Fit one InterFaceGAN-style direction per motion attribute and store them in "
                                   "<ckpt stem>.directions.safetensors, where the explorer finds them.")
    add_ckpt(p)
    p.add_argument("--attr", nargs="+", default=None, help="attributes (default: all registered)")
    p.add_argument("--n", type=positive_int, default=10000, help="latents to sample and score")
    p.add_argument("--check", action="store_true",
                   help="check that the gradual-arm-lift direction (and its .grad and .path twins) raises the arm "
                        "monotonically on fresh latents")
    add_threads(p, default=1)
    adv = p.advanced()
    add_seed(adv)
    adv.add_argument("--ratio", type=float_in(0.0, 0.5, lo_open=True), default=0.2,
                     help="top/bottom fraction of the scores the SVM separates")
    adv.add_argument("--orthogonalize", action="store_true", help="also store '<attr>.ortho', orthogonal to the rest")
    adv.add_argument("--force", action="store_true", help="ignore the cache")
    adv.add_argument("--gradient", action="store_true",
                     help="also store '<attr>.grad' for attributes with a smooth twin: the mean gradient of the "
                          "smooth score through the generator")
    adv.add_argument("--gradient-n", type=positive_int, default=256, help="latents averaged for --gradient")
    adv.add_argument("--path", action="store_true",
                     help="also store '<attr>.path': a W+ direction optimised along the whole edit so the smooth "
                          "score rises at every step while the rest of the body stays put")
    adv.add_argument("--path-iters", type=positive_int, default=300, help="optimisation steps for --path")
    adv.add_argument("--path-radius", type=positive_float, default=10.0, help="edit radius --path optimises for")
    adv.add_argument("--path-keep", type=float_in(0.0), default=5.0,
                     help="weight of the keep-the-body term for --path (per m² of mean squared joint shift)")
    adv.add_argument("--check-n", type=positive_int, default=100, help="fresh latents the --check uses")
    adv.add_argument("--radius", type=positive_float, nargs="+", default=None,
                     help="--check at these radii on all W+ slots instead of the calibrated setting")
    adv.add_argument("--calibrate-n", type=positive_int, default=150,
                     help="latents (apart from the check's) used to choose the edit slots and radius")
    adv.add_argument("--recalibrate", action="store_true", help="choose the edit setting again")
    p.set_defaults(func=cmd_directions)

    p = sub.add_parser("eval-clusters", help="K-means on W: purity and NMI against predicted (and true) actions",
                       description="Cluster W of generated motions (and of encoded real test windows with "
                                   "--encoder) and score the clusters against the classifier's predictions.")
    add_ckpt(p)
    p.add_argument("--n", type=positive_int, default=2000, help="generated latents clustered")
    p.add_argument("--k", type=int_in(2, 256), default=8, help="K-means clusters")
    p.add_argument("--encoder", default=None, metavar="ENC", help="also cluster the encoded real test windows")
    add_json(p)
    add_threads(p, default=1)
    adv = p.advanced()
    add_data(adv, "dataset for --encoder", recorded="the checkpoint")
    _classifier(adv)
    add_seed(adv)
    p.set_defaults(func=cmd_eval_clusters)
