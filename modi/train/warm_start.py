"""Start GAN training from a trained generator: an exported default (``modi export``, EMA weights
only) or any run's checkpoint, so a model can be trained further after its run folder is gone.

The file's EMA generator becomes both G and G_ema, the discriminator starts fresh and trains alone
for a warm-up (``TrainConfig.g_start``) before G moves, and the run goes on with the file's own
training settings, normalisation statistics and iteration count (so schedules keyed on the
iteration, such as the foot-loss warm-up, carry on where they were).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from modi.errors import CheckpointError
from modi.io.checkpoint import load_checkpoint, unprefixed
from modi.model import generator_settings
from modi.motion.normalization import Normalizer
from modi.motion.skeleton import Skeleton
from modi.nn.generator import ModelConfig
from modi.nn.losses import path_length_penalty


@dataclass
class GeneratorStart:
    model_cfg: ModelConfig
    train: dict | None          # the run's saved TrainConfig fields, where the file carries them
    normalizer: Normalizer
    g_state: dict[str, torch.Tensor]   # float32 EMA generator weights
    iteration: int
    elapsed: float


def read_generator_start(path, skeleton: Skeleton) -> GeneratorStart:
    """The generator of a checkpoint or export at ``path``, checked against the dataset's ``skeleton``
    (CheckpointError naming the file for an encoder, a file without generator weights or another
    skeleton)."""
    tensors, meta = load_checkpoint(path)
    if any(k.startswith("enc.") for k in tensors):
        raise CheckpointError(f"{path}: an encoder checkpoint, not a generator (pass it to train-encoder --init)")
    state = unprefixed(tensors, "g_ema")
    if not state:
        raise CheckpointError(f"{path}: holds no generator weights (g_ema)")
    cfg, theirs, normalizer = generator_settings(meta, path)
    if theirs.signature() != skeleton.signature():
        raise CheckpointError(f"{path}: this generator was trained on another skeleton than the dataset's "
                              f"({theirs.num_joints} joints against {skeleton.num_joints}); use its own dataset")
    return GeneratorStart(cfg, meta.get("train"), normalizer,
                          {k: v.float() for k, v in state.items()}, int(meta.get("iteration", 0)),
                          float(meta.get("elapsed_s", 0.0)))


def measured_path_length(G, batch: int = 8, rounds: int = 4) -> torch.Tensor:
    """Mean path length (the regulariser's running mean) of a trained G, so the penalty does not
    start against 0 after a fresh start."""
    total = torch.zeros((), device=G.const.device)
    for _ in range(rounds):
        w = G.broadcast(G.mapping(torch.randn(batch, G.cfg.latent_dim, device=G.const.device)))
        w = w.detach().requires_grad_(True)
        _, lengths, _ = path_length_penalty(G.synthesis(w), w, torch.zeros_like(total))
        total = total + lengths.detach().mean() / rounds
    return total.detach()
