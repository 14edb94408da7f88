"""MoDi encoder (paper §3.4): motion -> W+ for the frozen generator, with optional input masks.

The trunk is the discriminator backbone (skeleton-aware residual down blocks, the reverse of the
synthesis network) cut at a coarse level (default level 1: 128 ch x 6 entities x 8 frames for
the real data). A small head (per-entity 1x1 reduction, one shared linear, one linear per W+
slot) predicts offsets from w̄, zero-initialised so an untrained encoder returns w̄ exactly.
With ``fine`` > 0 the features of that many finer levels (more entities, more frames: the
hands and feet apart from the arms and legs) also feed the trunk, through weights that start
at zero.

The encoder reads the normalised motion with masked frames zeroed plus one extra input feature,
the mask itself (1 = known frame), so a zeroed frame is never confused with the mean pose.

    enc = load_encoder("assets/encoder.safetensors", model)   # refuses another generator
    wplus = invert(model, raw, enc)                           # raw (B, E, 4, 64) -> (B, 14, 512)
"""
from __future__ import annotations

import hashlib
import re
from dataclasses import asdict, dataclass, replace

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from modi.errors import CheckpointError
from modi.io.checkpoint import (
    load_checkpoint,
    nonfinite_tensor,
    save_checkpoint,
    show_value,
    unprefixed,
    weights_problem,
)
from modi.motion.representation import rebase_window, representation_to_joints
from modi.nn.discriminator import DiscriminatorBackbone
from modi.nn.generator import ModelConfig
from modi.nn.layers import EqualLinear, FusedLeakyReLU, fused_leaky_relu
from modi.nn.losses import CONTACT_SHARPNESS
from modi.nn.skeleton_conv import EntityLinear

ENCODER_FORMAT = "modi-encoder/1"


@dataclass
class EncoderConfig:
    level: int = 1        # hierarchy level whose features feed the head (0 = coarsest)
    reduce: int = 48      # channels after the per-entity 1x1 reduction
    hidden: int = 512     # shared trunk width
    fine: int = 0         # finer levels (level+1 .. level+fine) whose features also feed the trunk
    fine_reduce: int = 32  # their channels after the 1x1 reduction (then pooled to the level's frames)
    mask: str = "none"    # training mask: none | prefix:N | inbetween:N (N or A-B, frames)
    unmasked: float = 0.0  # share of training windows shown whole under a mask spec: > 0 trains one
    #                        encoder for both inversion and the masked task

    @classmethod
    def from_dict(cls, d: dict) -> "EncoderConfig":
        return cls(**{k: v for k, v in d.items() if k in cls.__dataclass_fields__})


# --- masks ---------------------------------------------------------------------------------------
_MASK = re.compile(r"^(none|prefix|inbetween)(?::(\d+)(?:-(\d+))?)?$")


def parse_mask(spec: str | None, frames: int = 64) -> tuple[str, int, int]:
    """'none' | 'prefix:N' | 'inbetween:N' | 'prefix:A-B' -> (kind, lo, hi) (N drawn in [lo, hi])."""
    m = _MASK.match((spec or "none").strip())
    if not m or (m.group(1) != "none" and m.group(2) is None):
        raise ValueError(f"bad mask {spec!r}: use none, prefix:N, inbetween:N or prefix:A-B")
    kind = m.group(1)
    if kind == "none":
        return kind, 0, 0
    lo = int(m.group(2))
    hi = int(m.group(3)) if m.group(3) else lo
    limit = frames - 1 if kind == "prefix" else (frames - 1) // 2
    if not 1 <= lo <= hi <= limit:
        raise ValueError(f"bad mask {spec!r}: N must lie in 1..{limit} for {kind} on {frames} frames")
    return kind, lo, hi


def frame_mask(kind: str, n, frames: int = 64) -> torch.Tensor:
    """(B,) or scalar known-frame counts -> (B, T) float mask, 1 = known."""
    n = torch.as_tensor(n).reshape(-1, 1)
    t = torch.arange(frames).reshape(1, -1)
    if kind == "none":
        return torch.ones(n.shape[0], frames)
    if kind == "prefix":
        return (t < n).float()
    if kind == "inbetween":
        return ((t < n) | (t >= frames - n)).float()
    raise ValueError(f"unknown mask kind {kind!r}")


def sample_mask(spec: str, batch: int, frames: int = 64, generator: torch.Generator | None = None,
                unmasked: float = 0.0):
    """Random training mask (B, T) for a mask spec (N uniform in [lo, hi] per sample); each row is
    left whole (all ones) with probability ``unmasked``."""
    kind, lo, hi = parse_mask(spec, frames)
    if not 0.0 <= unmasked < 1.0:
        raise ValueError(f"the unmasked share must lie in [0, 1), got {unmasked}")
    n = torch.randint(lo, hi + 1, (batch,), generator=generator) if kind != "none" else torch.zeros(batch)
    mask = frame_mask(kind, n, frames)
    if unmasked > 0 and kind != "none":
        whole = torch.rand(batch, generator=generator) < unmasked
        mask[whole] = 1.0
    return mask


# --- network -------------------------------------------------------------------------------------
class Encoder(nn.Module):
    """normalised motion (B, E, K, T) [+ mask (B, T)] -> W+ (B, n_latent, D)."""

    def __init__(self, gcfg: ModelConfig, topology, n_latent: int, w_avg: torch.Tensor,
                 cfg: EncoderConfig | None = None):
        super().__init__()
        self.cfg = cfg or EncoderConfig()
        self.gcfg = gcfg
        n_levels = len(topology)
        if not 0 <= self.cfg.level < n_levels:
            raise ValueError(f"encoder level must lie in 0..{n_levels - 1}")
        self.backbone = DiscriminatorBackbone(replace(gcfg, features=gcfg.features + 1), topology)
        self.backbone.blocks = self.backbone.blocks[:n_levels - 1 - self.cfg.level]
        ch = gcfg.level_channels()[self.cfg.level]  # the block into level l outputs chans[l]
        ent = topology[self.cfg.level].n_entities
        frames = gcfg.frames // 2 ** (n_levels - 1 - self.cfg.level)
        shared = gcfg.arch == "non-skeleton"
        self.reduce = EntityLinear(ch, self.cfg.reduce, ent, shared=shared)
        self.reduce_act = FusedLeakyReLU(self.cfg.reduce)
        self.trunk = EqualLinear(self.cfg.reduce * ent * frames, self.cfg.hidden, activation=True)
        if not 0 <= self.cfg.fine < n_levels - self.cfg.level:
            raise ValueError(f"encoder fine levels must lie in 0..{n_levels - 1 - self.cfg.level} above level "
                             f"{self.cfg.level}, got {self.cfg.fine}")
        self.fine_levels = list(range(self.cfg.level + 1, self.cfg.level + 1 + self.cfg.fine))
        self.frames = frames
        if self.fine_levels:
            self.fine_reduce = nn.ModuleList(
                EntityLinear(gcfg.level_channels()[lv], self.cfg.fine_reduce, topology[lv].n_entities, shared=shared)
                for lv in self.fine_levels)
            self.fine_act = nn.ModuleList(FusedLeakyReLU(self.cfg.fine_reduce) for _ in self.fine_levels)
            dims = sum(self.cfg.fine_reduce * topology[lv].n_entities * frames for lv in self.fine_levels)
            self.fine_trunk = EqualLinear(dims, self.cfg.hidden, bias=False)
            nn.init.zeros_(self.fine_trunk.weight)  # starts as the plain encoder (e.g. one --init copies)
        d = gcfg.latent_dim
        self.n_latent = n_latent
        self.head_weight = nn.Parameter(torch.zeros(n_latent, d, self.cfg.hidden))
        self.head_bias = nn.Parameter(torch.zeros(n_latent, d))
        self.head_scale = 1.0 / self.cfg.hidden ** 0.5
        self.register_buffer("w_avg", w_avg.detach().clone().float().reshape(d))

    def forward(self, x: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        return self.head(self.code(x, mask))

    def code(self, x: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """The trunk's code h (B, hidden) of normalised motion (B, E, K, T) [+ mask (B, T)]."""
        if mask is None:
            mask = x.new_ones(x.shape[0], x.shape[-1])
        m = mask.to(x.dtype)[:, None, None, :].expand(-1, x.shape[1], 1, -1)
        feats = self.backbone(torch.cat([x * m, m], dim=2))
        coarse = self.reduce_act(self.reduce(feats[-1])).flatten(1)
        t = self.trunk  # EqualLinear with its activation, opened so the finer levels join before it
        pre = F.linear(coarse, t.weight) * t.scale
        if self.fine_levels:
            pre = pre + self.fine_trunk(self._fine_features(feats))
        return fused_leaky_relu(pre, t.bias * t.lr_mul, channel_dim=-1)

    def head(self, h: torch.Tensor) -> torch.Tensor:
        """code h (B, hidden) -> W+ (B, n_latent, D), affine in h."""
        offset = F.linear(h * self.head_scale, self.head_weight.flatten(0, 1)).view(-1, *self.head_bias.shape)
        return self.w_avg + offset + self.head_bias

    def _fine_features(self, feats: list) -> torch.Tensor:
        """Finer levels' features (finest first in ``feats``), reduced and average-pooled in time to the
        head level's frame count -> (B, Σ fine_reduce · E_l · frames)."""
        out = []
        for lv, red, act in zip(self.fine_levels, self.fine_reduce, self.fine_act):
            f = act(red(feats[len(feats) - 1 - (lv - self.cfg.level)]))   # (B, E_l, C, T_l)
            b, e, c, t = f.shape
            out.append(f.reshape(b, e, c, self.frames, t // self.frames).mean(-1).flatten(1))
        return torch.cat(out, dim=1)


def build_encoder(model, cfg: EncoderConfig | None = None) -> Encoder:
    from modi.model import topology_for

    return Encoder(model.G.cfg, topology_for(model.G.cfg, model.skeleton), model.n_latent, model.w_avg,
                   cfg).to(model.device)


# --- generator identity --------------------------------------------------------------------------
def generator_fingerprint(G: nn.Module) -> str:
    """Hash of the generator weights rounded to fp16 (equal for a run's checkpoint and its export)."""
    h = hashlib.sha1()
    for k, v in sorted(G.state_dict().items()):
        h.update(k.encode())
        h.update(v.detach().cpu().half().numpy().tobytes() if v.is_floating_point() else v.cpu().numpy().tobytes())
    return h.hexdigest()[:16]


def encoder_meta(enc: Encoder, model) -> dict:
    return {"format": ENCODER_FORMAT, "encoder": asdict(enc.cfg), "generator_hash": model.hash,
            "generator_fingerprint": generator_fingerprint(model.G), "generator_path": model.path,
            "skeleton": model.skeleton.signature(), "n_latent": enc.n_latent}


def _plain(v) -> str:
    """A short printable string from a file as it is, anything else as a cut repr."""
    return v if isinstance(v, str) and v.isprintable() and len(v) <= 200 else show_value(v)


def check_generator(meta: dict, model, path) -> None:
    """Raise CheckpointError unless ``model`` is the generator the encoder at ``path`` was trained for."""
    if meta.get("generator_hash") == model.hash:
        return
    if meta.get("generator_fingerprint") == generator_fingerprint(model.G):
        return  # same weights in another file (e.g. the fp16 export of the training checkpoint)
    raise CheckpointError(
        f"{path}: this encoder was trained against generator {_plain(meta.get('generator_path'))} (hash "
        f"{_plain(meta.get('generator_hash'))}), not {model.path} (hash {model.hash}); pass the matching "
        "--gen, or train an encoder for this generator with `modi train-encoder --gen ...`")


def save_encoder(path, enc: Encoder, model, extra_tensors: dict | None = None, extra_meta: dict | None = None):
    tensors = {f"enc.{k}": v for k, v in enc.state_dict().items()}
    tensors.update(extra_tensors or {})
    save_checkpoint(path, tensors, {**encoder_meta(enc, model), **(extra_meta or {})})


# config keys of removed features (null results, docs/experiments.md): key -> (value that meant off, feature)
_REMOVED = {"slot_rank": (0, "per-slot heads"), "passes": (1, "feedback passes")}


_SIZES = {"reduce": ("reduce.weight", 1), "hidden": ("head_weight", 2)}  # config size -> (weight, its axis)
_MAX_LEVELS = 64


def _config_problem(cfg: dict) -> str | None:
    """What is wrong with an encoder config read from a file (types and ranges), or None."""
    for name in ("level", "reduce", "hidden", "fine", "fine_reduce"):
        v = cfg.get(name, getattr(EncoderConfig, name))
        lo, hi = (0, _MAX_LEVELS) if name in ("level", "fine") else (1, None)
        if isinstance(v, bool) or not isinstance(v, int) or v < lo or (hi is not None and v > hi):
            bound = f"in {lo}..{hi}" if hi is not None else f">= {lo}"
            return f"encoder config {name} must be an integer {bound}, got {show_value(v)}"
    mask, unmasked = cfg.get("mask", EncoderConfig.mask), cfg.get("unmasked", EncoderConfig.unmasked)
    if not isinstance(mask, str):
        return f"encoder config mask must be a string, got {show_value(mask)}"
    try:
        parse_mask(mask)
    except ValueError:
        return f"encoder config mask must be none, prefix:N or inbetween:N, got {show_value(mask)}"
    if isinstance(unmasked, bool) or not isinstance(unmasked, (int, float)) or not 0 <= unmasked < 1:
        return f"encoder config unmasked must be a number in [0, 1), got {show_value(unmasked)}"
    return None


def _size_problem(cfg: dict, state: dict[str, torch.Tensor]) -> str | None:
    """The config's sizes against the weights that carry them, or None: so that building the encoder
    allocates no more than the file holds."""
    sizes = dict(_SIZES, **({"fine_reduce": ("fine_reduce.0.weight", 1)} if cfg.get("fine", 0) else {}))
    for name, (key, axis) in sizes.items():
        t, want = state.get(key), cfg.get(name, getattr(EncoderConfig, name))
        if t is None:
            return f"enc.{key} is missing"
        if t.dim() != 3 or t.shape[axis] != want:
            return f"enc.{key} has shape {tuple(t.shape)}, which does not fit encoder config {name} {want}"
    return None


def read_encoder_file(path, device) -> tuple[dict, dict]:
    """(tensors, meta) of an encoder checkpoint; CheckpointError for any other file, a malformed config,
    one whose sizes its weights do not carry, or one that uses a removed feature (such keys at their off
    value are dropped from meta["encoder"])."""
    tensors, meta = load_checkpoint(path, device)
    if meta.get("format") != ENCODER_FORMAT:
        raise CheckpointError(f"{path}: not an encoder checkpoint (a generator? use it as --gen)")
    cfg = meta.get("encoder")
    if not isinstance(cfg, dict):
        raise CheckpointError(f"{path}: encoder metadata is malformed: 'encoder' must be a JSON object, "
                              f"got {show_value(cfg)}")
    for key, (off, feature) in _REMOVED.items():
        value = cfg.pop(key, off)
        if value != off:
            raise CheckpointError(f"{path}: encoders with {feature} ({key} {show_value(value)}) are no longer "
                                  "supported (see docs/experiments.md)")
    problem = _config_problem(cfg)
    if problem:
        raise CheckpointError(f"{path}: encoder metadata is malformed: {problem}")
    problem = _size_problem(cfg, unprefixed(tensors, "enc"))
    if problem:
        raise CheckpointError(f"{path}: encoder weights do not fit the stored config: {problem}")
    return tensors, meta


def load_encoder(path, model, any_generator: bool = False) -> Encoder:
    """Load an encoder checkpoint for ``model`` (CheckpointError if it belongs to another generator,
    unless ``any_generator``: starting weights for training against a generator of the same shape;
    and for a config, weights of the wrong shape or dtype, missing weights or NaN / Inf in them)."""
    tensors, meta = read_encoder_file(path, model.device)
    if not any_generator:
        check_generator(meta, model, path)
    cfg = EncoderConfig.from_dict(meta["encoder"])
    n_levels = len(model.G.cfg.channels)
    if cfg.level >= n_levels or cfg.fine >= n_levels - cfg.level:
        raise CheckpointError(f"{path}: encoder level {cfg.level} with {cfg.fine} finer levels does not fit "
                              f"generator {model.path} ({n_levels} levels)")
    enc = build_encoder(model, cfg)
    state = unprefixed(tensors, "enc")
    problem = weights_problem(enc.state_dict(), state, "enc")
    if problem:
        raise CheckpointError(f"{path}: encoder weights do not fit generator {model.path}: {problem}")
    enc.load_state_dict(state)
    bad = nonfinite_tensor({f"enc.{k}": v for k, v in enc.state_dict().items()})
    if bad:
        raise CheckpointError(f"{path}: weight {bad} contains NaN or Inf (a damaged file or a diverged run)")
    enc.meta = meta
    return enc.eval().requires_grad_(False)


# --- inversion -----------------------------------------------------------------------------------
def prepare_input(model, raw: torch.Tensor) -> torch.Tensor:
    """raw windows (B, E, 4, T) -> rebased, normalised float tensor on the model's device."""
    raw = rebase_window(np.asarray(torch.as_tensor(raw).detach().cpu(), dtype=np.float32),
                        model.skeleton.num_joints)
    return model.normalizer.normalize(torch.as_tensor(raw).to(model.device))


_DEFAULT: dict = {}


@torch.no_grad()
def invert(model, raw, encoder: Encoder | None = None, mask: torch.Tensor | None = None,
           batch: int = 64) -> torch.Tensor:
    """raw (B, E, 4, 64) un-normalised windows [+ mask (B, 64)] -> W+ (B, n_latent, D).

    ``encoder`` defaults to the shipped asset (assets/encoder.safetensors)."""
    if encoder is None:
        from modi.io.assets import resolve_encoder

        path = resolve_encoder(None)
        key = (str(path), id(model))
        if key not in _DEFAULT:
            _DEFAULT[key] = load_encoder(path, model)
        encoder = _DEFAULT[key]
    x = prepare_input(model, raw)
    outs = [encoder(x[i:i + batch], None if mask is None else mask[i:i + batch].to(x.device))
            for i in range(0, len(x), batch)]
    return torch.cat(outs)


# --- losses (eq. 4-8) ----------------------------------------------------------------------------
def local_positions_cm(raw: torch.Tensor, skeleton) -> torch.Tensor:
    """(B, E, 4, T) raw -> FK joints (B, T, J, 3) in cm with the root trajectory removed (height kept)."""
    j = skeleton.num_joints
    keep = torch.ones_like(raw)
    keep[:, j, 0] = 0.0
    keep[:, j, 2] = 0.0
    return representation_to_joints(raw * keep, skeleton) * (skeleton.unit_to_metre * 100.0)


def encoder_losses(pred: torch.Tensor, target: torch.Tensor, normalizer, skeleton,
                   weights: dict[str, float]) -> dict[str, torch.Tensor]:
    """pred / target normalised (B, E, K, T) -> {rec, contact, root, pos, total} (eq. 8).

    rec: MSE on the normalised tensor; contact: BCE of sigmoid(12 (ĉ - 0.5)) vs the data's labels;
    root: MSE on the root-rotation and root-displacement entities (normalised); pos: MSE of FK
    joint positions in cm, root trajectory removed."""
    j = skeleton.num_joints
    raw_p, raw_t = normalizer.denormalize(pred), normalizer.denormalize(target)
    out = {"rec": F.mse_loss(pred, target)}
    logits = CONTACT_SHARPNESS * (raw_p[:, j + 1:j + 3, 0] - 0.5)
    out["contact"] = F.binary_cross_entropy_with_logits(logits, raw_t[:, j + 1:j + 3, 0].clamp(0, 1))
    out["root"] = F.mse_loss(pred[:, [0, j]], target[:, [0, j]])
    out["pos"] = F.mse_loss(local_positions_cm(raw_p, skeleton), local_positions_cm(raw_t, skeleton))
    out["total"] = out["rec"] + sum(weights[k] * out[k] for k in ("contact", "root", "pos"))
    return out
