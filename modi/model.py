"""``Model``: the one API the rest of the project (CLI apps, evaluation, explorer) uses.

    model = Model.load("assets/default.safetensors")
    w = model.sample_w([1, 2, 3], truncation=0.7)        # (3, 512)
    batch = model.synthesize(w)                          # MotionBatch: joints in metres, contacts...
    model.to_bvh(batch, 0)                               # BVHData at 30 fps
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from modi.errors import CheckpointError
from modi.io.checkpoint import file_hash, load_checkpoint, unprefixed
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


def generator_settings(meta: dict, path) -> tuple[ModelConfig, Skeleton, Normalizer]:
    """A generator checkpoint's (config, skeleton, normalisation statistics) from its metadata
    (CheckpointError naming ``path`` for a missing one)."""
    try:
        return (ModelConfig.from_dict(meta["config"]), Skeleton.from_dict(meta["skeleton"]),
                Normalizer.from_dict(meta["normalizer"]))
    except KeyError as exc:
        raise CheckpointError(f"{path}: checkpoint lacks {exc}") from exc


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

    # --- loading -------------------------------------------------------------------------------
    @classmethod
    def load(cls, path, device: str = "cpu") -> "Model":
        tensors, meta = load_checkpoint(path, device)
        cfg, skeleton, normalizer = generator_settings(meta, path)
        G = build_generator(cfg, skeleton).to(device)
        state = unprefixed(tensors, "g_ema")
        if not state:
            raise CheckpointError(f"{path}: checkpoint holds no generator weights")
        try:
            G.load_state_dict({k: v.float() for k, v in state.items()})
        except RuntimeError as exc:
            raise CheckpointError(f"{path}: weights do not fit the stored config/skeleton: {exc}") from exc
        w_avg = tensors.get("w_avg")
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
    @torch.no_grad()
    def synthesize_raw(self, w: torch.Tensor, batch: int = 64) -> torch.Tensor:
        """W (B, D) or W+ (B, L, D) -> un-normalised representation (B, E, 4, T) float32."""
        outs = []
        for i in range(0, len(w), batch):
            motion = self.G.synthesis(self.G.broadcast(w[i:i + batch].to(self.device)))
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

    def synthesize(self, w: torch.Tensor) -> MotionBatch:
        return self.decode(self.synthesize_raw(w))

    def clip(self, batch: MotionBatch, i: int) -> Clip:
        return Clip(batch.quats[i], batch.root[i], (batch.contacts[i] > 0.5).astype(np.float64))

    def to_bvh(self, batch: MotionBatch, i: int):
        return clip_to_bvh(self.clip(batch, i), self.skeleton)


def load_model(path=None, device: str = "cpu") -> Model:
    """The generator at ``path``, else $MODI_CKPT, else the shipped default (see
    :func:`modi.io.assets.resolve_checkpoint`)."""
    from modi.io.assets import resolve_checkpoint

    return Model.load(resolve_checkpoint(path), device)
