"""``modi eval``: classifier features of generated and real motions -> FID, KID, precision/recall,
diversity, multimodality and foot skating (MoDi reference §8, paper Tables 1–2).

Generated motions (ψ = 1, seeds ``seed·10⁷ + i``, batches of 64) are compared with the real TRAIN
split; the real TEST split against TRAIN gives the floor. Both sets are root-relative inside the
classifier, so the metrics see the root trajectory only through the classifier's root slot.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from modi.errors import SkeletonError
from modi.evaluation import metrics as M
from modi.evaluation.classifier import Classifier, windows_to_joints

KEYS = ("fid", "kid", "precision", "recall", "diversity", "multimodality", "foot_skate_cm_s", "root_speed_m_s",
        "joint_accel_m_s2")
SEED_STRIDE = 10_000_000


@dataclass
class FeatureSet:
    """Per-motion classifier features (N, D), predicted class ids (N,), feet (N, T, 2, 3) metres,
    contacts (N, T, 2) in [0, 1], root (N, T, 3) metres, accel (N,) mean root-relative joint
    acceleration m/s², toes (N, T, 2, 3) metres; ``labels`` true classifier-label ids (-1 = none)
    for real data."""

    feat: np.ndarray
    pred: np.ndarray
    feet: np.ndarray
    contacts: np.ndarray
    labels: np.ndarray | None = None
    w: np.ndarray | None = None
    root: np.ndarray | None = None
    accel: np.ndarray | None = None
    toes: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.feat)


def check_compatible(model_skeleton, data_skeleton, clf: Classifier | None = None, what: str = "checkpoint") -> None:
    """SkeletonError when the model's skeleton (names + parents) differs from the dataset's or the
    classifier's; a warning on stderr when only bone lengths differ."""
    if model_skeleton.signature() != data_skeleton.signature():
        a, b = list(model_skeleton.names), list(data_skeleton.names)
        diff = [f"{x}≠{y}" for x, y in zip(a, b) if x != y][:5]
        raise SkeletonError(
            f"{what} skeleton differs from the dataset's ({len(a)} vs {len(b)} joints"
            + (f"; first differences: {', '.join(diff)}" if diff else "; parents differ")
            + "): evaluate against the dataset it was trained on")
    tol = 1e-3 / max(model_skeleton.unit_to_metre, 1e-9)   # 1 mm
    if not np.allclose(model_skeleton.offsets, data_skeleton.offsets, atol=tol):
        print(f"warning: {what} bone lengths differ from the dataset's", file=sys.stderr)
    if clf is not None:
        clf.check_joints(data_skeleton.names)


def dataset_label_map(dataset, clf: Classifier) -> np.ndarray:
    """Dataset content id -> classifier label id (-1 where the classifier does not know it)."""
    names = dataset.content_names
    lookup = {n: i for i, n in enumerate(clf.labels)}
    out = np.full(len(names) + 1, -1, np.int64)   # index -1 (no label) maps to -1 as well
    for i, n in enumerate(names):
        out[i] = lookup.get(n, -1)
    return out


def real_features(dataset, split: str, clf: Classifier) -> FeatureSet:
    """Features of every window of ``split`` ('train' | 'test'), with the data's contact labels."""
    raw = dataset.train if split == "train" else dataset.test
    j = dataset.skeleton.num_joints
    joints = windows_to_joints(raw, dataset.skeleton)
    feat, logits = clf.embed(joints)
    feet = joints[:, :, list(dataset.skeleton.feet)]
    contacts = np.stack([raw[:, j + 1, 0, :], raw[:, j + 2, 0, :]], axis=-1)
    labels = dataset_label_map(dataset, clf)[dataset.labels(split)]
    return FeatureSet(feat, logits.argmax(1), feet, contacts, labels, root=joints[:, :, 0],
                      accel=M.joint_accel(joints), toes=joints[:, :, list(dataset.skeleton.toes)])


def generated_features(model, clf: Classifier, n: int = 2000, seed: int = 0, batch: int = 64,
                       truncation: float = 1.0, keep_w: bool = False, clean_feet: bool = False) -> FeatureSet:
    """Generate ``n`` motions in batches of ``batch`` and featurise them (predicted contacts);
    ``clean_feet``: after the IK foot clean-up (:func:`modi.apps.footik.clean_batch`), as
    ``modi generate --clean-feet`` writes them."""
    from modi.apps.footik import clean_batch

    feats, preds, feet, toes, contacts, ws, roots, accels = [], [], [], [], [], [], [], []
    seeds = seed * SEED_STRIDE + np.arange(n)
    f, toe = list(model.skeleton.feet), list(model.skeleton.toes)
    for i in range(0, n, batch):
        w = model.sample_w(seeds[i:i + batch], truncation)
        mb = model.synthesize(w)
        if clean_feet:
            mb = clean_batch(model, mb)
        ft, lg = clf.embed(mb.joints)
        feats.append(ft)
        preds.append(lg.argmax(1))
        feet.append(mb.joints[:, :, f])
        toes.append(mb.joints[:, :, toe])
        roots.append(mb.joints[:, :, 0])
        accels.append(M.joint_accel(mb.joints))
        contacts.append(mb.contacts)
        if keep_w:
            ws.append(w.cpu().numpy())
    cat = np.concatenate
    return FeatureSet(cat(feats), cat(preds), cat(feet), cat(contacts), None, cat(ws) if keep_w else None,
                      cat(roots), cat(accels), cat(toes))


def compare(ref: FeatureSet, other: FeatureSet, seed: int = 0, kid_subsets: int = 100,
            kid_size: int = 1000) -> dict:
    """Metrics of ``other`` against the reference (real TRAIN) set."""
    k_mean, k_std = M.kid(ref.feat, other.feat, n_subsets=kid_subsets, subset_size=kid_size, seed=seed)
    prec, rec = M.precision_recall(ref.feat, other.feat, k=3, seed=seed)
    return {
        "fid": M.fid(ref.feat, other.feat), "kid": k_mean, "kid_std": k_std, "precision": prec, "recall": rec,
        "diversity": M.diversity(other.feat, 200, seed=seed),
        "multimodality": M.multimodality(other.feat, other.pred, 20, seed=seed),
        "foot_skate_cm_s": M.foot_skate(other.feet, other.contacts, toe_pos=other.toes),
        "root_speed_m_s": M.root_speed(other.root) if other.root is not None else float("nan"),
        "joint_accel_m_s2": float(other.accel.mean()) if other.accel is not None else float("nan"),
        "n": len(other),
    }


def evaluate(ckpts, dataset, clf: Classifier, n: int = 2000, seed: int = 0, batch: int = 64, log=None,
             truncation: float = 1.0, clean_feet: bool = False) -> dict:
    """-> {"real": metrics(test vs train), "generated": {ckpt: metrics}, "timing": {...},
    "hist": {"train"|"test"|ckpt: predicted-class counts}}. ``truncation``: ψ of the samples;
    ``clean_feet``: measure them after the IK foot clean-up."""
    from modi.model import Model

    log = log or (lambda s: None)
    models = {}
    for c in ckpts:  # fail fast on bad or incompatible checkpoints before the slow part
        models[str(c)] = Model.load(c)
        check_compatible(models[str(c)].skeleton, dataset.skeleton, clf, what=str(c))
    clf.check_joints(dataset.skeleton.names)
    t0 = time.perf_counter()
    train, test = real_features(dataset, "train", clf), real_features(dataset, "test", clf)
    timing = {"real_features_s": time.perf_counter() - t0}
    log(f"real features: {len(train)} train / {len(test)} test windows in {timing['real_features_s']:.1f} s")
    t1 = time.perf_counter()
    real = compare(train, test, seed) if len(test) > 3 else {k: float("nan") for k in KEYS}
    timing["real_metrics_s"] = time.perf_counter() - t1
    out = {"real": real, "generated": {}, "timing": timing, "hist": {}}
    n_cls = len(clf.labels) or clf.cfg.n_classes
    out["hist"]["train"] = np.bincount(train.pred, minlength=n_cls).tolist()
    out["hist"]["test"] = np.bincount(test.pred, minlength=n_cls).tolist()
    for name, model in models.items():
        t2 = time.perf_counter()
        gen = generated_features(model, clf, n, seed, batch, truncation=truncation, clean_feet=clean_feet)
        tg = time.perf_counter() - t2
        res = compare(train, gen, seed)
        res["truncation"], res["clean_feet"] = truncation, clean_feet
        timing[name] = {"generate_s": tg, "metrics_s": time.perf_counter() - t2 - tg}
        log(f"{name}: {n} motions generated + featurised in {tg:.1f} s, metrics in {timing[name]['metrics_s']:.1f} s")
        out["generated"][name] = res
        out["hist"][name] = np.bincount(gen.pred, minlength=n_cls).tolist()
    timing["total_s"] = time.perf_counter() - t0
    return out


def json_view(result: dict) -> dict:
    """The ``--json`` object: {"generated", "real"} for one checkpoint, else name -> that object."""
    def clean(d):
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}

    per = {name: {"generated": clean(g), "real": clean(result["real"])} for name, g in result["generated"].items()}
    return next(iter(per.values())) if len(per) == 1 else per


def format_table(result: dict) -> str:
    """Paper-Table-2-style text: one row per checkpoint plus the real TEST-vs-TRAIN floor."""
    cols = [("FID↓", "fid", "{:.2f}"), ("KID↓", "kid", "{:.3f}"), ("Prec↑", "precision", "{:.3f}"),
            ("Rec↑", "recall", "{:.3f}"), ("Div", "diversity", "{:.2f}"), ("MModal", "multimodality", "{:.2f}"),
            ("Skate cm/s↓", "foot_skate_cm_s", "{:.2f}"), ("Root m/s", "root_speed_m_s", "{:.3f}"),
            ("Accel m/s²", "joint_accel_m_s2", "{:.2f}")]
    rows = [("real TEST vs TRAIN (floor)", result["real"])] + list(result["generated"].items())
    width = max(len(r[0]) for r in rows) + 2
    lines = ["".ljust(width) + "".join(h.rjust(12) for h, _, _ in cols)]
    for name, m in rows:
        lines.append(name.ljust(width) + "".join(fmt.format(m[key]).rjust(12) for _, key, fmt in cols))
    return "\n".join(lines)


def plot_histograms(result: dict, labels: list[str], path) -> None:
    """Bar chart of predicted-class fractions per set (real train/test, each checkpoint)."""
    from modi.io.plots import pyplot, save_figure

    plt = pyplot()
    sets = list(result["hist"].items())
    fig, ax = plt.subplots(figsize=(max(8, 0.55 * len(labels) + 2), 4.5))
    width = 0.8 / len(sets)
    x = np.arange(len(labels))
    for i, (name, counts) in enumerate(sets):
        c = np.asarray(counts, dtype=float)
        ax.bar(x + (i - (len(sets) - 1) / 2) * width, c / max(c.sum(), 1), width, label=Path(name).name[:40])
    ax.set_xticks(x)
    ax.set_xticklabels(labels, rotation=60, ha="right", fontsize=8)
    ax.set_ylabel("fraction of motions")
    ax.set_title("predicted action classes")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
