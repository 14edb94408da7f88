"""``Model``: the one API the rest of the project (CLI apps, evaluation, explorer) uses.

    model = Model.load("assets/default.safetensors")
    w = model.sample_w([1, 2, 3], truncation=0.7)        # (3, 512)
    batch = model.synthesize(w)                          # MotionBatch: joints in metres, contacts...
    model.to_bvh(batch, 0)                               # BVHData at 30 fps
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np
import torch

from modi.errors import CheckpointError, ModiError
from modi.io.checkpoint import file_hash, load_checkpoint, nonfinite_tensor, unprefixed, weights_problem
from modi.motion.hierarchy import build_hierarchy
from modi.motion.normalization import Normalizer
from modi.motion.representation import Clip, clip_fk, clip_to_bvh, live_feature_mask, split_representation
from modi.motion.skeleton import Skeleton
from modi.nn.generator import Generator, ModelConfig
from modi.nn.losses import contact_probability
from modi.nn.topology import grid_topology, skeleton_topology


def topology_for(cfg: ModelConfig, skeleton: Skeleton):
    levels = build_hierarchy(skeleton.parents, skeleton.feet, n_levels=len(cfg.channels))
    return grid_topology(levels) if cfg.arch == "non-skeleton" else skeleton_topology(levels)


def build_generator(cfg: ModelConfig, skeleton: Skeleton) -> Generator:
    return Generator(cfg, topology_for(cfg, skeleton), live_features=live_feature_mask(skeleton.num_joints))


def z_from_seeds(seeds, dim: int) -> torch.Tensor:
    """One standard-normal z per integer seed (independent of batch composition): (B, dim)."""
    return torch.stack([torch.randn(dim, generator=torch.Generator().manual_seed(int(s))) for s in seeds])


@dataclass
class MotionBatch:
    """Decoded motions. raw (B, E, 4, T) un-normalised representation; quats (B, T, J, 4);
    root (B, T, 3) BVH units; contacts (B, T, 2) probabilities in [0, 1]; joints (B, T, J, 3) metres."""

    raw: np.ndarray
    quats: np.ndarray
    root: np.ndarray
    contacts: np.ndarray
    joints: np.ndarray

    def __len__(self) -> int:
        return int(self.raw.shape[0])


def _one_line(exc: BaseException, limit: int = 300) -> str:
    text = " ".join(str(exc).split())
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _show(v) -> str:
    text = repr(v)
    return text if len(text) <= 40 else text[:37] + "..."


_CONFIG_INTS = {"latent_dim": 1, "n_mlp": 0, "n_inplace": 0, "frames": 1, "features": 1}  # name -> least value
_MAX_LAYERS = 64  # n_mlp, n_inplace and levels: module counts, bounded before anything is built
_MAX_OFFSET = 1e9  # bone lengths in BVH units
_CONFIG_CHOICES = {"arch": ("skeleton", "non-skeleton"), "scaler": ("conv", "pool")}


def _config_problem(cfg: ModelConfig) -> str | None:
    """What is wrong with a config read from a file (types and ranges), or None."""
    for name, least in _CONFIG_INTS.items():
        v = getattr(cfg, name)
        if isinstance(v, bool) or not isinstance(v, int) or v < least or (
                name in ("n_mlp", "n_inplace") and v > _MAX_LAYERS):
            return f"config {name} must be an integer >= {least}, got {_show(v)}"
    for name in ("lr_mlp", "width", "output_blur"):
        v = getattr(cfg, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 or (
                name != "output_blur" and v == 0):
            return f"config {name} must be a finite positive number, got {_show(v)}"
    ch = cfg.channels
    if not 1 <= len(ch) <= _MAX_LAYERS or any(isinstance(c, bool) or not isinstance(c, int) or c < 1 for c in ch):
        return f"config channels must be 1-{_MAX_LAYERS} positive integers, got {_show(list(ch))}"
    for name, options in _CONFIG_CHOICES.items():
        if getattr(cfg, name) not in options:
            return f"config {name} must be one of {', '.join(options)}, got {_show(getattr(cfg, name))}"
    return None


def _statistics_problem(cfg: ModelConfig, skeleton: Skeleton, normalizer: Normalizer) -> str | None:
    """What does not fit between the stored skeleton and statistics, or None."""
    j = skeleton.num_joints
    if not all(0 <= f < j for f in skeleton.feet):
        return f"skeleton feet {skeleton.feet} are not joints of its {j}"
    if not (np.abs(skeleton.offsets) < _MAX_OFFSET).all():  # also NaN: FK in float32 would overflow or NaN
        return f"skeleton offsets must be finite numbers below {_MAX_OFFSET:g} in size"
    order = skeleton.rotation_order
    if not isinstance(order, str) or sorted(order.upper()) != ["X", "Y", "Z"]:
        return f"skeleton rotation_order must be a permutation of XYZ, got {_show(order)}"
    for k, v in skeleton.end_sites.items():
        if not 0 <= k < j or np.shape(v) != (3,) or not np.isfinite(v).all():
            return f"skeleton end site {k} must be 3 finite numbers on a joint"
    shape = (j + 3, cfg.features)
    for name in ("mean", "std"):
        a = getattr(normalizer, name)
        if a.shape != shape:
            return f"normalizer {name} has shape {a.shape}, the skeleton needs {shape}"
        if not np.isfinite(a).all():
            return f"normalizer {name} contains NaN or inf"
    if not (normalizer.std > 0).all():
        return "normalizer std must be positive"
    return None


def _progress_problem(meta: dict) -> str | None:
    """A stored iteration count or training time that is no plain number, or None."""
    it, elapsed = meta.get("iteration", 0), meta.get("elapsed_s", 0.0)
    if isinstance(it, bool) or not isinstance(it, int) or not 0 <= it < 2 ** 63:
        return f"iteration must be a non-negative integer, got {_show(it)}"
    if isinstance(elapsed, bool) or not isinstance(elapsed, (int, float)) or not (
            -1e300 < elapsed < 1e300):  # comparisons, not float(): an integer of 400 digits does not overflow
        return f"elapsed_s must be a finite number, got {_show(elapsed)}"
    return None


def generator_settings(meta: dict, path, weights: dict[str, torch.Tensor] | None = None
                       ) -> tuple[ModelConfig, Skeleton, Normalizer]:
    """A generator checkpoint's (config, skeleton, normalisation statistics) from its metadata
    (CheckpointError naming ``path`` for a missing or malformed one). With ``weights`` (the file's
    generator state, ``g_ema.`` prefix removed) the config's sizes are checked against them too, so
    that building its generator allocates no more than the file holds."""
    parts = []
    for key, parse in (("config", ModelConfig.from_dict), ("skeleton", Skeleton.from_dict),
                       ("normalizer", Normalizer.from_dict)):
        if key not in meta:
            raise CheckpointError(f"{path}: checkpoint lacks {key!r}")
        try:
            parts.append(parse(meta[key]))
        except (TypeError, ValueError, AttributeError, LookupError, ArithmeticError, ModiError) as exc:
            raise CheckpointError(f"{path}: checkpoint metadata is malformed: {key}: {type(exc).__name__}: "
                                  f"{_one_line(exc)}") from exc
    cfg, skeleton, normalizer = parts
    problem = _config_problem(cfg) or _statistics_problem(cfg, skeleton, normalizer) or _progress_problem(meta)
    if problem:
        raise CheckpointError(f"{path}: checkpoint metadata is malformed: {problem}")
    problem = _size_problem(cfg, weights) if weights is not None else None
    if problem:
        raise CheckpointError(f"{path}: weights do not fit the stored config/skeleton: {problem}")
    return cfg, skeleton, normalizer


def _size_problem(cfg: ModelConfig, state: dict[str, torch.Tensor]) -> str | None:
    """The config's sizes (latent width, mapping depth, levels, channels, in-place convs, output
    features, constant) against the stored weights that carry them, or None: checked before the
    generator is built, so that nothing is allocated from a size written in the metadata alone."""
    d, chans = cfg.latent_dim, cfg.level_channels()
    t0 = cfg.frames // 2 ** (len(chans) - 1)
    need = {f"style.net.{i + 1}.weight": (d, d) for i in range(cfg.n_mlp)}
    need.update({f"to_motion.{lv}.affine.weight": (c, d) for lv, c in enumerate(chans)})
    need.update({f"convs.{lv - 1}.{k}.affine.weight": (c, d) for lv, c in enumerate(chans) if lv
                 for k in range(cfg.n_inplace)})
    for k, shape in need.items():
        if k not in state:
            return f"g_ema.{k} is missing"
        if tuple(state[k].shape) != shape:
            return f"g_ema.{k} has shape {tuple(state[k].shape)}, the config needs {shape}"
    beyond = (f"style.net.{cfg.n_mlp + 1}.weight", f"to_motion.{len(chans)}.affine.weight",
              f"convs.0.{cfg.n_inplace}.affine.weight")
    extra = next((k for k in beyond if k in state), None)
    if extra:
        return f"unexpected g_ema.{extra} (the config has fewer layers)"
    const = state.get("const")
    if const is None or const.dim() != 4 or tuple(const.shape[2:]) != (chans[0], t0):
        return f"g_ema.const must have shape (1, entities, {chans[0]}, {t0})"
    for lv in range(len(chans)):
        bias = state.get(f"to_motion.{lv}.bias")
        if bias is None or bias.dim() != 3 or tuple(bias.shape[1:]) != (cfg.features, 1):
            return f"g_ema.to_motion.{lv}.bias must have shape (entities, {cfg.features}, 1)"
    return None


def _weights_key(tensors) -> tuple:
    """Changes whenever one of ``tensors`` is written to or moved."""
    return tuple((t.data_ptr(), t._version) for t in tensors)


class Model:
    """A trained generator (EMA weights) with its skeleton, statistics and w̄."""

    def __init__(self, generator: Generator, skeleton: Skeleton, normalizer: Normalizer, w_avg: torch.Tensor,
                 meta: dict | None = None, path: str | None = None):
        self.G = generator.eval().requires_grad_(False)
        self.skeleton = skeleton
        self.normalizer = normalizer
        self.w_avg = w_avg
        self.meta = meta or {}
        self.path = path
        self._hash = None
        self._fast = None  # (G, its tensors, their key, InferenceGenerator), built on first use
        self._fast_lock = threading.Lock()

    # --- loading -------------------------------------------------------------------------------
    @classmethod
    def load(cls, path, device: str = "cpu") -> "Model":
        tensors, meta = load_checkpoint(path, device)
        state = unprefixed(tensors, "g_ema")
        if not state:
            raise CheckpointError(f"{path}: checkpoint holds no generator weights")
        cfg, skeleton, normalizer = generator_settings(meta, path, weights=state)  # sizes checked before building
        try:
            G = build_generator(cfg, skeleton).to(device)
        except (ValueError, TypeError, IndexError, RuntimeError, ModiError) as exc:
            raise CheckpointError(f"{path}: the stored config/skeleton make no generator: {_one_line(exc)}") from exc
        problem = weights_problem(G.state_dict(), state, "g_ema")
        if problem:
            raise CheckpointError(f"{path}: weights do not fit the stored config/skeleton: {problem}")
        try:
            G.load_state_dict({k: v.float() for k, v in state.items()})
        except RuntimeError as exc:
            raise CheckpointError(f"{path}: weights do not fit the stored config/skeleton: {_one_line(exc)}") from exc
        w_avg = tensors.get("w_avg")
        if w_avg is not None and (tuple(w_avg.shape) != (cfg.latent_dim,) or not w_avg.is_floating_point()):
            raise CheckpointError(f"{path}: w_avg is {str(w_avg.dtype).replace('torch.', '')} of shape "
                                  f"{tuple(w_avg.shape)}, expected floating-point ({cfg.latent_dim},)")
        bad = nonfinite_tensor({**{f"g_ema.{k}": v for k, v in G.state_dict().items()},
                                **({"w_avg": w_avg.float()} if w_avg is not None else {})})
        if bad:
            raise CheckpointError(f"{path}: weight {bad} contains NaN or Inf (a damaged file or a diverged run)")
        if w_avg is None:
            w_avg = G.mean_latent()
        return cls(G, skeleton, normalizer, w_avg.float().to(device), meta, str(path))

    @property
    def hash(self) -> str:
        if self._hash is None:
            self._hash = file_hash(self.path) if self.path else "unsaved"
        return self._hash

    @property
    def device(self):
        return self.G.const.device

    @property
    def n_latent(self) -> int:
        return self.G.n_latent

    @property
    def latent_dim(self) -> int:
        return self.G.cfg.latent_dim

    # --- latents -------------------------------------------------------------------------------
    def z(self, seeds) -> torch.Tensor:
        return z_from_seeds(seeds, self.latent_dim).to(self.device)

    @torch.no_grad()
    def map(self, z: torch.Tensor, batch: int = 1024) -> torch.Tensor:
        """z (B, D) -> w (B, D)."""
        return torch.cat([self.G.mapping(z[i:i + batch].to(self.device)) for i in range(0, len(z), batch)])

    def truncate(self, w: torch.Tensor, psi: float) -> torch.Tensor:
        """w̄ + psi (w - w̄) for W (B, D) or W+ (B, L, D)."""
        return self.w_avg + psi * (w - self.w_avg)

    def sample_w(self, seeds, truncation: float = 1.0) -> torch.Tensor:
        return self.truncate(self.map(self.z(seeds)), truncation)

    def mix(self, w_coarse: torch.Tensor, w_fine: torch.Tensor, crossover: int) -> torch.Tensor:
        """W+ taking slots [0, crossover) from w_coarse and the rest from w_fine."""
        return self.G.mix(w_coarse.to(self.device), w_fine.to(self.device), crossover)

    def broadcast(self, w: torch.Tensor) -> torch.Tensor:
        return self.G.broadcast(w.to(self.device))

    # --- synthesis -----------------------------------------------------------------------------
    def fast_generator(self, compile: bool = False, mode: str | None = None):
        """The fused inference copy of G (:class:`modi.nn.inference.InferenceGenerator`): equal
        output within float rounding, 1.7x faster at batch 1 on one CPU thread. Built on first use
        (a few tenths of a second) and again after G's weights change; thread-safe. ``compile`` turns on
        ``torch.compile`` for it (``mode`` as there): each new batch size then compiles on its first
        call, which takes minutes on a small CPU, so only ask for it where a caller can wait."""
        from modi.nn.inference import InferenceGenerator

        with self._fast_lock:
            built = self._fast
            if built is None or built[0] is not self.G or built[2] != _weights_key(built[1]):
                tensors = [*self.G.parameters(), *self.G.buffers()]
                built = self._fast = (self.G, tensors, _weights_key(tensors), InferenceGenerator(self.G))
            gen = built[3]
        if compile:
            gen.compile(mode)
        return gen

    def latent_synthesis(self, w: torch.Tensor) -> torch.Tensor:
        """W+ (B, L, D) -> normalised motion (B, E, K, T) with gradients to ``w`` only, through the
        fused copy (:meth:`fast_generator`): what fits on W+ (inversion, clip fits, pins) step
        through. Equal to ``G.synthesis`` within float rounding, gradients included."""
        return self.fast_generator().latent_synthesis(w.to(self.device))

    @torch.no_grad()
    def synthesize_raw(self, w: torch.Tensor, batch: int = 64, fast: bool = False) -> torch.Tensor:
        """W (B, D) or W+ (B, L, D) -> un-normalised representation (B, E, 4, T) float32.
        ``fast``: through :meth:`fast_generator` (same result within float rounding; no autograd)."""
        gen = self.fast_generator() if fast else None
        outs = []
        for i in range(0, len(w), batch):
            chunk = w[i:i + batch].to(self.device)
            motion = gen.synthesis(chunk) if fast else self.G.synthesis(self.G.broadcast(chunk))
            outs.append(self.normalizer.denormalize(motion))
        return torch.cat(outs) if outs else torch.zeros(0)

    def decode(self, raw: torch.Tensor) -> MotionBatch:
        """Representation (B, E, 4, T) -> MotionBatch (FK in float64 for accuracy)."""
        raw = torch.as_tensor(raw).double().cpu()
        j = self.skeleton.num_joints
        quats, root, _ = split_representation(raw, j)
        contacts = contact_probability(raw, j)
        joints = clip_fk(quats, root, self.skeleton) * self.skeleton.unit_to_metre
        return MotionBatch(raw.float().numpy(), quats.numpy(), root.numpy(), contacts.numpy(),
                           joints.float().numpy())

    def synthesize(self, w: torch.Tensor, fast: bool = False) -> MotionBatch:
        """W (B, D) or W+ (B, L, D) -> MotionBatch; ``fast`` as in :meth:`synthesize_raw`."""
        return self.decode(self.synthesize_raw(w, fast=fast))

    def clip(self, batch: MotionBatch, i: int) -> Clip:
        return Clip(batch.quats[i], batch.root[i], (batch.contacts[i] > 0.5).astype(np.float64))

    def to_bvh(self, batch: MotionBatch, i: int):
        return clip_to_bvh(self.clip(batch, i), self.skeleton)


def load_model(path=None, device: str = "cpu") -> Model:
    """The generator at ``path``, else $MODI_CKPT, else the shipped default (see
    :func:`modi.io.assets.resolve_checkpoint`)."""
    from modi.io.assets import resolve_checkpoint

    return Model.load(resolve_checkpoint(path), device)
