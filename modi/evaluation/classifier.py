"""Action recogniser whose 256-D features drive the generation metrics (MoDi reference §8).

Input: FK joint positions (B, 64, J, 3) in metres, Y up, 30 fps. Inside ``forward`` every joint
is made relative to the root in the same frame, and the root slot (joint 0, zero after that)
carries the root trajectory instead: horizontal position relative to frame 0 plus absolute
height. With ``heading="canonical"`` (default) the motion is rotated about Y so that the hips
(left → right upper-leg joints) face +Z in frame 0; training adds a random yaw jitter.
``heading="any"`` skips that and trains with uniform random yaw instead. Positions and their
frame differences feed a 1-D temporal CNN over (J·3·2) channels; global average pooling gives
the feature, a linear layer the class logits.

    clf = load_classifier()                      # assets/classifier.safetensors
    feat, logits = clf.embed(joints)             # numpy (N, 256), (N, C)
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from modi.errors import CheckpointError, ModiError, SkeletonError

FORMAT = "modi-classifier/1"
FRAMES = 64


@dataclass
class ClassifierConfig:
    n_joints: int
    n_classes: int
    hip_l: int = 0          # joint indices used by heading="canonical"
    hip_r: int = 0
    heading: str = "canonical"
    width: int = 64
    feature_dim: int = 256
    dropout: float = 0.2


def _block(cin: int, cout: int, k: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv1d(cin, cout, k, stride, k // 2, bias=False), nn.BatchNorm1d(cout), nn.ReLU())


class _Res(nn.Module):
    def __init__(self, c: int, k: int = 3):
        super().__init__()
        self.body = nn.Sequential(_block(c, c, k), nn.Conv1d(c, c, k, 1, k // 2, bias=False), nn.BatchNorm1d(c))

    def forward(self, x):
        return torch.relu(x + self.body(x))


def rotate_y(x: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Rotate (B, ..., 3) points about +Y by angle (B,) radians."""
    c, s = torch.cos(angle), torch.sin(angle)
    shape = (-1,) + (1,) * (x.dim() - 2)
    c, s = c.view(shape), s.view(shape)
    return torch.stack([c * x[..., 0] + s * x[..., 2], x[..., 1], -s * x[..., 0] + c * x[..., 2]], dim=-1)


class Classifier(nn.Module):
    """Temporal-conv action recogniser; ``meta`` holds labels, input spec and test accuracy."""

    def __init__(self, cfg: ClassifierConfig, meta: dict | None = None):
        super().__init__()
        self.cfg = cfg
        self.meta = meta or {}
        w, c_in = cfg.width, cfg.n_joints * 6
        self.norm = nn.BatchNorm1d(c_in)
        self.net = nn.Sequential(
            _block(c_in, w, 5), _block(w, 2 * w, 3, 2), _Res(2 * w),
            _block(2 * w, cfg.feature_dim, 3, 2), _Res(cfg.feature_dim), _Res(cfg.feature_dim))
        self.drop = nn.Dropout(cfg.dropout)
        self.head = nn.Linear(cfg.feature_dim, cfg.n_classes)

    @property
    def labels(self) -> list[str]:
        return list(self.meta.get("labels", []))

    def prepare(self, joints: torch.Tensor, yaw: torch.Tensor | None = None) -> torch.Tensor:
        """(B, T, J, 3) metres -> root-relative (B, T, J, 3), root slot = trajectory; yaw (B,) extra rotation."""
        root = joints[:, :, :1]
        x = joints - root
        traj = root[:, :, 0] - root[:, :1, 0] * joints.new_tensor([1.0, 0.0, 1.0])
        x = torch.cat([traj[:, :, None], x[:, :, 1:]], dim=2)
        angle = torch.zeros(len(x), dtype=x.dtype, device=x.device)
        if self.cfg.heading == "canonical":
            v = joints[:, 0, self.cfg.hip_r] - joints[:, 0, self.cfg.hip_l]   # points to the body's right
            angle = math.pi - torch.atan2(-v[:, 2], v[:, 0])                   # -> right = -X, facing +Z
        if yaw is not None:
            angle = angle + yaw.to(x)
        return rotate_y(x, angle)

    def forward(self, joints: torch.Tensor, yaw: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """joints (B, T, J, 3) metres -> (features (B, feature_dim), logits (B, C))."""
        if joints.dim() != 4 or joints.shape[2] != self.cfg.n_joints or joints.shape[3] != 3:
            raise ModiError(f"classifier expects joints (B, T, {self.cfg.n_joints}, 3), got {tuple(joints.shape)}")
        x = self.prepare(joints.float(), yaw)
        vel = torch.diff(x, dim=1, prepend=x[:, :1])
        h = torch.cat([x, vel * 10.0], dim=-1).flatten(2).transpose(1, 2)   # (B, J*6, T)
        feat = self.net(self.norm(h)).mean(-1)
        return feat, self.head(self.drop(feat))

    @torch.no_grad()
    def embed(self, joints, batch: int = 512) -> tuple[np.ndarray, np.ndarray]:
        """numpy/torch joints (N, T, J, 3) -> float64 features (N, D) and logits (N, C)."""
        self.eval()
        feats, logits = [], []
        for i in range(0, len(joints), batch):
            f, lg = self(torch.as_tensor(np.asarray(joints[i:i + batch]), dtype=torch.float32))
            feats.append(f.double().numpy())
            logits.append(lg.double().numpy())
        d = self.cfg.feature_dim
        return (np.concatenate(feats) if feats else np.zeros((0, d)),
                np.concatenate(logits) if logits else np.zeros((0, self.cfg.n_classes)))

    def check_joints(self, names) -> None:
        """Raise SkeletonError when a skeleton's joint names differ from the ones trained on."""
        want = self.meta.get("input", {}).get("joints")
        if want is not None and list(names) != list(want):
            raise SkeletonError(f"classifier was trained on joints {want}, got {list(names)}")


# ------------------------------------------------------------------------------ save / load
def save_classifier(path, clf: Classifier, half: bool = True) -> None:
    """Write weights (fp16 when ``half``) + config/meta JSON as safetensors, atomically."""
    from safetensors.torch import save_file

    from modi.io.atomic import atomic_path

    state = {k: (v.half() if half and v.is_floating_point() else v).detach().contiguous().cpu()
             for k, v in clf.state_dict().items()}
    with atomic_path(path) as tmp:
        save_file(state, str(tmp), metadata={"format": FORMAT, "config": json.dumps(asdict(clf.cfg)),
                                             "meta": json.dumps(clf.meta)})


def load_classifier(path=None) -> Classifier:
    """Load a file from :func:`save_classifier` (default: the shipped assets/classifier.safetensors)."""
    from safetensors import SafetensorError, safe_open

    from modi.io.assets import CLASSIFIER

    path = Path(path or CLASSIFIER)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such classifier file (train one with `modi train-classifier`)")
    try:
        with safe_open(str(path), framework="pt") as fh:
            header = fh.metadata() or {}
            state = {k: fh.get_tensor(k) for k in fh.keys()}
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{path}: not a readable classifier file: {exc}") from exc
    if header.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a MoDi classifier (format {header.get('format')!r})")
    try:
        clf = Classifier(ClassifierConfig(**json.loads(header["config"])), json.loads(header["meta"]))
        clf.load_state_dict({k: (v.float() if v.is_floating_point() else v) for k, v in state.items()})
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{path}: classifier metadata or weights are damaged: {exc}") from exc
    clf.meta["path"] = str(path)
    return clf.eval()


# ------------------------------------------------------------------------------ data -> joints
def windows_to_joints(raw, skeleton, batch: int = 256) -> np.ndarray:
    """Raw representation windows (N, E, 4, T) -> FK joints (N, T, J, 3) float32 metres.

    FK runs in float32 (3x faster than float64; positions agree to ~2 µm)."""
    from modi.motion.representation import representation_to_joints

    out = [representation_to_joints(torch.as_tensor(raw[i:i + batch], dtype=torch.float32), skeleton).numpy()
           * np.float32(skeleton.unit_to_metre) for i in range(0, len(raw), batch)]
    j = skeleton.num_joints
    return np.concatenate(out).astype(np.float32) if out else np.zeros((0, raw.shape[-1], j, 3), np.float32)


def _hips(names) -> tuple[int, int]:
    from modi.latent.attributes import JointRoles

    r = JointRoles.from_names(list(names))
    return r["l_upper_leg"], r["r_upper_leg"]


# ------------------------------------------------------------------------------ training
def select_labels(train_labels, train_clips, names, min_clips: int = 3) -> tuple[list[int], list[int]]:
    """Classes (dataset ids) with ≥ min_clips distinct training clips, and the dropped ones."""
    keep, drop = [], []
    for c in range(len(names)):
        n = len(np.unique(train_clips[train_labels == c]))
        (keep if n >= min_clips else drop).append(c)
    return keep, drop


def _accuracy(pred, y, n_classes):
    acc = float(np.mean(pred == y)) if len(y) else float("nan")
    per = [float(np.mean(pred[y == c] == c)) if np.any(y == c) else float("nan") for c in range(n_classes)]
    present = [p for p in per if not math.isnan(p)]
    return acc, (float(np.mean(present)) if present else float("nan")), per


def train_classifier(dataset, epochs: int = 20, batch: int = 128, lr: float = 2e-3, seed: int = 0,
                     min_clips: int = 3, heading: str = "canonical", width: int = 64, balance: float = 0.5,
                     jitter_deg: float = 20.0, log=print) -> Classifier:
    """Train on ``dataset.train`` content labels; test accuracy goes into ``clf.meta``.

    Class imbalance: windows are drawn with probability ∝ count(class)^(−balance) (0 = natural
    frequencies, 1 = uniform over classes; 0.5 ~ square-root sampling). Classes with fewer than
    ``min_clips`` training clips are dropped (listed in meta). Yaw augmentation: uniform in
    [−π, π) for heading="any", ±jitter_deg after canonicalisation otherwise.
    """
    if heading not in ("canonical", "any"):
        raise ModiError(f"heading must be 'canonical' or 'any', got {heading!r}")
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    names = dataset.content_names
    y_tr_all, y_te_all = dataset.labels("train"), dataset.labels("test")
    keep, drop = select_labels(y_tr_all, dataset.train_clip, names, min_clips)
    if len(keep) < 2:
        raise ModiError(f"need at least 2 content labels with ≥ {min_clips} training clips, found {len(keep)}")
    remap = np.full(len(names) + 1, -1, np.int64)
    remap[keep] = np.arange(len(keep))
    y_tr, y_te = remap[y_tr_all], remap[y_te_all]
    m_tr, m_te = y_tr >= 0, y_te >= 0
    t0 = time.perf_counter()
    x_tr = torch.from_numpy(windows_to_joints(dataset.train[m_tr], dataset.skeleton))
    x_te = windows_to_joints(dataset.test[m_te], dataset.skeleton)
    y_tr, y_te = torch.from_numpy(y_tr[m_tr]), y_te[m_te]
    log(f"FK of {len(x_tr)} train / {len(x_te)} test windows in {time.perf_counter() - t0:.1f} s; "
        f"{len(keep)} classes (dropped {[names[c] for c in drop]})")

    hl, hr = _hips(dataset.skeleton.names)
    cfg = ClassifierConfig(n_joints=dataset.skeleton.num_joints, n_classes=len(keep), hip_l=hl, hip_r=hr,
                           heading=heading, width=width)
    clf = Classifier(cfg)
    counts = np.bincount(y_tr.numpy(), minlength=len(keep)).astype(np.float64)
    p = counts[y_tr.numpy()] ** (-balance)
    p /= p.sum()
    steps_per_epoch = max(1, len(x_tr) // batch)
    opt = torch.optim.AdamW(clf.parameters(), lr=lr, weight_decay=1e-2)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, lr, total_steps=epochs * steps_per_epoch, pct_start=0.15)
    loss_fn = nn.CrossEntropyLoss(label_smoothing=0.1)
    for ep in range(epochs):
        clf.train()
        tot, hit, n = 0.0, 0, 0
        for _ in range(steps_per_epoch):
            idx = torch.from_numpy(rng.choice(len(x_tr), batch, p=p))
            if heading == "any":
                yaw = torch.rand(batch) * 2 * math.pi - math.pi
            else:
                yaw = (torch.rand(batch) * 2 - 1) * math.radians(jitter_deg)
            _, logits = clf(x_tr[idx], yaw)
            loss = loss_fn(logits, y_tr[idx])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            tot += float(loss.detach()) * batch
            hit += int((logits.argmax(1) == y_tr[idx]).sum())
            n += batch
        log(f"epoch {ep + 1}/{epochs}: loss {tot / n:.3f}, train-batch acc {hit / n:.3f} "
            f"({time.perf_counter() - t0:.0f} s)")
    clf.eval()
    _, logits = clf.embed(x_te)
    acc, bal, per = _accuracy(logits.argmax(1), y_te, len(keep))
    _, lg_rot = clf.embed(_random_yaw(x_te, seed))
    acc_rot = float(np.mean(lg_rot.argmax(1) == y_te)) if len(y_te) else float("nan")
    log(f"test accuracy {acc:.3f} (balanced {bal:.3f}; randomly re-headed input {acc_rot:.3f}) "
        f"on {len(y_te)} windows")
    clf.meta = {
        "labels": [names[c] for c in keep], "dataset_label_ids": keep, "dropped_labels": [names[c] for c in drop],
        "input": {"frames": FRAMES, "fps": 30.0, "units": "metre", "up": "y", "layout": "(B, T, J, 3)",
                  "joints": list(dataset.skeleton.names),
                  "transform": "per-frame root-relative; root slot = root trajectory (xz rel. frame 0, abs. y)",
                  "heading": heading},
        "test_accuracy": acc, "test_balanced_accuracy": bal, "test_accuracy_random_heading": acc_rot,
        "test_per_class_accuracy": dict(zip([names[c] for c in keep], per)), "n_test": int(len(y_te)),
        "n_train": int(len(y_tr)), "train_counts": dict(zip([names[c] for c in keep], counts.astype(int).tolist())),
        "train": {"epochs": epochs, "batch": batch, "lr": lr, "seed": seed, "min_clips": min_clips,
                  "balance": balance, "jitter_deg": jitter_deg, "seconds": round(time.perf_counter() - t0, 1)},
        "data": str(dataset.meta.get("path", "")),
    }
    return clf


def _random_yaw(x: np.ndarray, seed: int) -> np.ndarray:
    g = torch.Generator().manual_seed(seed + 1)
    ang = torch.rand(len(x), generator=g, dtype=torch.float64) * 2 * math.pi
    return rotate_y(torch.as_tensor(x, dtype=torch.float64), ang).float().numpy()
