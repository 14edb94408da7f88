"""``modi train``: MoDi GAN training (reference §5) with exact resume, atomic checkpoints,
JSONL logs, loss curves, sample BVHs and contact sheets; data-parallel under ``torchrun``.

Data parallelism all-reduces gradients explicitly (as StyleGAN2-ADA does) instead of wrapping
the networks in DistributedDataParallel: DDP's reducer does not support the double-backward
passes of the lazy R1 and path-length regularisers.
"""
from __future__ import annotations

import copy
import json
import math
import signal
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from modi.data.dataset import Dataset, load_dataset
from modi.errors import CheckpointError, ModiError, SkeletonError
from modi.io.checkpoint import (
    generator_export,
    load_checkpoint,
    optimizer_from_flat,
    optimizer_to_flat,
    prefixed,
    save_checkpoint,
    unprefixed,
)
from modi.model import Model, generator_settings, topology_for
from modi.motion.mirror import mirror_representation
from modi.motion.normalization import Normalizer
from modi.motion.representation import clip_to_bvh
from modi.nn.discriminator import Discriminator
from modi.nn.generator import Generator, ModelConfig
from modi.nn.losses import (
    d_logistic,
    foot_losses,
    foot_skate_per_sample,
    g_nonsaturating,
    path_length_penalty,
    r1_penalty,
    soft_contacts,
)
from modi.train.distributed import Distributed, RanksLost
from modi.train.runs import missing_run_error


@dataclass
class TrainConfig:
    batch: int = 16
    iters: int = 80_000
    g_lr: float = 0.002
    d_lr: float = 0.002
    r1: float = 10.0
    d_reg_every: int = 16
    g_reg_every: int = 4
    path_regularize: float = 2.0
    path_batch_shrink: int = 2
    mixing: float = 0.9
    foot_weight: float = 1.0
    encourage_weight: float = 0.01
    d_contacts: str = "raw"        # "prob": D sees σ(12(c − 0.5)) of real and fake contacts, not the
                                   # raw channel (real ones are exactly 0/1, a tell G cannot match)
    foot_start: int = 0            # foot losses off before this iteration ...
    foot_ramp: int = 0             # ... then ramped linearly to full weight over this many
    g_start: int = 0               # D trains alone before this iteration (a fresh D's warm-up, --init-gen)
    ema_decay: float = 0.5 ** (32 / 10_000)
    ckpt_every: int = 2000
    snapshot_every: int = 1000     # keep the EMA generator of every this many iterations (0: none)
    sample_every: int = 2000
    log_every: int = 10
    seed: int = 0
    device: str = "auto"
    minutes: float | None = None   # stop (and checkpoint) after this wall time
    mirror: bool = True            # train on every window and its left/right mirror image

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        """A saved config; runs saved before mirroring existed trained without it, and keep so."""
        return cls(**{"mirror": False, **{k: v for k, v in d.items() if k in cls.__dataclass_fields__}})


RESUME_OVERRIDABLE = ("foot_weight", "foot_start", "foot_ramp", "d_contacts", "g_lr", "d_lr", "ckpt_every",
                      "snapshot_every", "sample_every", "log_every", "mirror")
MODEL_OVERRIDABLE = ("output_blur",)  # ModelConfig settings a resume may change (no weights depend on them)


def apply_overrides(cfg: TrainConfig, overrides: dict) -> TrainConfig:
    """The saved config of a resumed run with the loss-schedule settings in ``overrides`` changed
    (fine-tuning a run with, say, a lower foot weight); anything else is refused."""
    bad = sorted(set(overrides) - set(RESUME_OVERRIDABLE))
    if bad:
        raise CheckpointError(f"cannot change {', '.join(bad)} when resuming (only {', '.join(RESUME_OVERRIDABLE)})")
    return replace(cfg, **overrides)


def continued_settings(model_cfg: ModelConfig, saved: TrainConfig, given: TrainConfig | None,
                       overrides: dict | None) -> tuple[ModelConfig, TrainConfig]:
    """The settings of a run that goes on from saved ones (a resume, or --init-gen): the saved
    config with ``given``'s iteration / time budget and the ``overrides`` applied."""
    if given is not None:
        saved = replace(saved, iters=given.iters, minutes=given.minutes)
    overrides = dict(overrides or {})
    model_changes = {k: overrides.pop(k) for k in MODEL_OVERRIDABLE if k in overrides}
    # none of the model settings that may change has weights: the saved ones fit
    return replace(model_cfg, **model_changes), apply_overrides(saved, overrides)


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def training_windows(ds: Dataset, mirror: bool) -> tuple[np.ndarray, str]:
    """(raw train windows (N, E, 4, T) followed by their mirror images when ``mirror``, why not
    mirrored: '' or the reason the skeleton cannot be mirrored)."""
    if not mirror:
        return ds.train, ""
    try:
        return np.concatenate([ds.train, mirror_representation(ds.train, ds.skeleton)]), ""
    except SkeletonError as exc:
        return ds.train, str(exc)


class Trainer:
    def __init__(self, data_path, out_dir: str, model_cfg: ModelConfig | None = None,
                 train_cfg: TrainConfig | None = None, resume: bool = False, progress: bool = True,
                 overrides: dict | None = None, init_gen: str | None = None, d_warmup: int = 500):
        """``init_gen``: start a new run from that file's generator (see ``train_init``), with its
        saved settings (``overrides`` change them, as on a resume) and a fresh D trained alone for
        ``d_warmup`` iterations first."""
        self.out = Path(out_dir)
        self.progress = progress
        ckpt = self.out / "checkpoint.safetensors"
        resume_state = start = None
        self.resumed_meta: dict = {}  # the checkpoint's metadata on a resume
        saved_norm = None  # the statistics a generator from a file was trained with: its output space
        if resume and init_gen:
            raise CheckpointError("--init-gen starts a new run from a generator; it cannot be combined with --resume")
        ds = data_path if isinstance(data_path, Dataset) else load_dataset(data_path)
        if resume:
            if not ckpt.exists():
                raise missing_run_error(self.out)
            resume_state = load_checkpoint(ckpt)
            meta = resume_state[1]
            self.resumed_meta = meta
            saved_cfg, theirs, saved_norm = generator_settings(meta, ckpt)
            if theirs.signature() != ds.skeleton.signature():
                raise CheckpointError(f"{ckpt}: checkpoint was trained on another skeleton than {data_path}")
            model_cfg, train_cfg = continued_settings(saved_cfg, TrainConfig.from_dict(meta["train"]), train_cfg,
                                                      overrides)
        elif init_gen:
            from modi.train.warm_start import read_generator_start

            start = read_generator_start(init_gen, ds.skeleton)
            saved_norm = start.normalizer
            saved = TrainConfig.from_dict(start.train) if start.train else (train_cfg or TrainConfig())
            model_cfg, train_cfg = continued_settings(start.model_cfg, saved, train_cfg, overrides)
            train_cfg = replace(train_cfg, g_start=start.iteration + d_warmup)
        self.mcfg = model_cfg or ModelConfig()
        self.tcfg = train_cfg or TrainConfig()
        self.device = resolve_device(self.tcfg.device)
        self.dist = Distributed(self.device)
        self.device = self.dist.device
        if self.tcfg.batch % self.dist.world:
            raise ModiError(f"--batch {self.tcfg.batch} (all ranks together) must be a multiple of the "
                            f"{self.dist.world} ranks")
        self.skeleton = ds.skeleton
        train, why = training_windows(ds, self.tcfg.mirror)
        if why:
            self.tcfg = replace(self.tcfg, mirror=False)
            if self.dist.main:
                print(f"note: training without left/right mirroring: {why}", file=sys.stderr)
        # a new run normalises with the statistics of what it trains on; a continued one keeps its own
        if saved_norm is not None:
            self.normalizer = saved_norm
        else:
            self.normalizer = Normalizer.fit(train, ds.skeleton.num_joints) if self.tcfg.mirror else ds.normalizer
        self.data = torch.as_tensor(self.normalizer.normalize(train)).float().to(self.device)
        # absolute, so that a resume from another folder (a new checkout) finds the same file
        self.data_path = "<in-memory>" if isinstance(data_path, Dataset) else str(Path(data_path).resolve())
        top = topology_for(self.mcfg, self.skeleton)
        torch.manual_seed(self.tcfg.seed)
        self.G = Generator(self.mcfg, top).to(self.device)
        self.D = Discriminator(self.mcfg, top).to(self.device)
        self.G_ema = copy.deepcopy(self.G).eval().requires_grad_(False)
        self.group = min(self.tcfg.batch, self.D.stddev_group)  # D's minibatch-stddev group: whole ones per rank
        while self.tcfg.batch % self.group:
            self.group -= 1
        g_ratio = self.tcfg.g_reg_every / (self.tcfg.g_reg_every + 1)
        d_ratio = self.tcfg.d_reg_every / (self.tcfg.d_reg_every + 1)
        # foreach: multi-tensor ops, not a per-parameter Python loop (fused=True would be faster but does
        # not bump the parameters' version counters, which the inference weight caches key on)
        self.opt_g = torch.optim.Adam(self.G.parameters(), lr=self.tcfg.g_lr * g_ratio,
                                      betas=(0.0, 0.99 ** g_ratio), foreach=True)
        self.opt_d = torch.optim.Adam(self.D.parameters(), lr=self.tcfg.d_lr * d_ratio,
                                      betas=(0.0, 0.99 ** d_ratio), foreach=True)
        self.mean_path = torch.zeros((), device=self.device)
        self.iteration = 0
        self.elapsed = 0.0
        if resume_state is not None:
            self._restore(*resume_state)
            self._set_learning_rates(g_ratio, d_ratio)  # the saved Adam state carries the old ones
        elif start is not None:
            from modi.train.warm_start import measured_path_length

            self.G.load_state_dict(start.g_state)
            self.G_ema.load_state_dict(start.g_state)
            self.iteration, self.elapsed = start.iteration, start.elapsed
            torch.manual_seed(self.tcfg.seed)  # every rank alike: each draws the global batch and keeps its shard
            self.mean_path = measured_path_length(self.G)
        else:
            torch.manual_seed(self.tcfg.seed)
        self.dist.broadcast(self.G)
        self.dist.broadcast(self.D)
        self.sample_z = torch.randn(8, self.mcfg.latent_dim, generator=torch.Generator().manual_seed(1234))

    # --- one iteration ---------------------------------------------------------------------------
    def _latents(self, n: int, group: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
        """W+ (n, L, D) with style mixing (prob ``mixing``), as a leaf usable for path length; under
        torchrun this rank's shard (``Distributed.shard``) of the n, mapped whole: the path-length
        penalty's gradient jumps with the last bit of W, so every rank maps what one process would."""
        d = self.mcfg.latent_dim
        z1 = torch.randn(n, d, device=self.device)
        w = self.G.broadcast(self.G.mapping(z1))
        if torch.rand(()) < self.tcfg.mixing:
            z2 = torch.randn(n, d, device=self.device)
            cross = int(torch.randint(1, self.G.n_latent, ()))
            w = self.G.mix(w, self.G.mapping(z2), cross)
        return self.dist.shard(w, group), self.dist.shard(z1, group)

    def _real_batch(self) -> torch.Tensor:
        idx = self.dist.shard(torch.randint(0, len(self.data), (self.tcfg.batch,)), self.group)
        return self.data[idx.to(self.device)]

    def step(self) -> dict:
        c, it = self.tcfg, self.iteration
        logs: dict = {"iter": it}
        # Discriminator.
        self.G.requires_grad_(False)
        self.D.requires_grad_(True)
        real = self._real_batch()
        with torch.no_grad():
            fake = self.G.synthesis(self._latents(c.batch, self.group)[0])
        d_loss = d_logistic(self._disc(real), self._disc(fake))
        self.opt_d.zero_grad(set_to_none=True)
        d_loss.backward()
        logs["d"] = float(d_loss.detach())
        if it % c.d_reg_every == 0:
            real_r = real.detach().requires_grad_(True)
            real_logits = self._disc(real_r)
            r1 = r1_penalty(real_logits, real_r)
            (c.r1 / 2 * r1 * c.d_reg_every + 0 * real_logits[0]).backward()
            logs["r1"] = float(r1.detach())
        self.dist.average_grads(self.D)
        self.opt_d.step()
        if it < c.g_start:  # a fresh D's warm-up against a trained G (--init-gen): G waits
            self.iteration += 1
            return logs
        # Generator.
        self.G.requires_grad_(True)
        self.D.requires_grad_(False)
        fake = self.G.synthesis(self._latents(c.batch, self.group)[0])
        g_loss = g_nonsaturating(self._disc(fake))
        total = g_loss
        ramp = self.foot_ramp()
        if ramp > 0:
            skate, encourage = foot_losses(fake, self.normalizer, self.skeleton)
            total = total + ramp * (c.foot_weight * skate + c.encourage_weight * encourage)
            logs.update(foot=float(skate.detach()), encourage=float(encourage.detach()), foot_ramp=ramp)
        self.opt_g.zero_grad(set_to_none=True)
        total.backward()
        logs["g"] = float(g_loss.detach())
        if it % c.g_reg_every == 0:
            n = -(-max(1, c.batch // c.path_batch_shrink) // self.dist.world) * self.dist.world
            w, _ = self._latents(n)
            w = w.detach().requires_grad_(True)
            motion = self.G.synthesis(w)
            pl, lengths, self.mean_path = self._path_length(motion, w, n)
            self.mean_path = self.mean_path.detach()
            (c.path_regularize * c.g_reg_every * pl + 0 * motion[0, 0, 0, 0]).backward()
            logs["path"] = float(pl.detach())
            logs["path_length"] = float(lengths.detach().mean())
        self.dist.average_grads(self.G)
        self.opt_g.step()
        with torch.no_grad():
            torch._foreach_lerp_(list(self.G_ema.parameters()), list(self.G.parameters()), 1.0 - c.ema_decay)
        self.iteration += 1
        return logs

    def _path_length(self, motion: torch.Tensor, w: torch.Tensor, n: int):
        """``path_length_penalty`` of this rank's shard of n samples; across ranks as one process of
        n computes it: noise drawn for all n, the running mean fed the mean length of all n."""
        if self.dist.world == 1:
            return path_length_penalty(motion, w, self.mean_path)
        e, t = motion.shape[1], motion.shape[3]
        # randn_like(motion of all n): in motion's memory layout, which decides where each value lands
        order = sorted(range(motion.dim()), key=lambda d: -motion.stride(d))  # outermost in memory first
        full = torch.empty([n if d == 0 else motion.shape[d] for d in order], device=motion.device)
        full = full.permute(*[order.index(d) for d in range(motion.dim())]).normal_()
        noise = self.dist.shard(full) / math.sqrt(e * t)
        (grad,) = torch.autograd.grad((motion * noise).sum(), w, create_graph=True)
        lengths = torch.sqrt(grad.pow(2).sum(2).mean(1))
        mean = self.dist.average(lengths.detach().mean())
        new_mean = self.mean_path + 0.01 * (mean - self.mean_path)  # path_length_penalty's decay
        return (lengths - new_mean).pow(2).mean(), lengths, new_mean

    def _disc(self, motion: torch.Tensor) -> torch.Tensor:
        """D's logits for normalised motion (B, E, K, T), contacts shown as ``d_contacts`` says."""
        if self.tcfg.d_contacts == "prob":
            j = self.skeleton.num_joints
            motion = motion.clone()
            motion[:, j + 1:j + 3, 0] = soft_contacts(motion[:, j + 1:j + 3, 0])
        return self.D(motion)

    def foot_ramp(self) -> float:
        """Weight multiplier of the foot losses at this iteration (1 = the paper's weights)."""
        c = self.tcfg
        if self.iteration < c.foot_start:
            return 0.0
        if c.foot_ramp <= 0:
            return 1.0
        return min(1.0, (self.iteration - c.foot_start + 1) / c.foot_ramp)

    # --- checkpoints ---------------------------------------------------------------------------
    def checkpoint_meta(self) -> dict:
        return {
            "config": self.mcfg.to_dict(), "train": asdict(self.tcfg), "skeleton": self.skeleton.to_dict(),
            "normalizer": self.normalizer.to_dict(), "iteration": self.iteration, "elapsed_s": self.elapsed,
            "data": self.data_path, "n_latent": self.G.n_latent,
        }

    def snapshot(self) -> Path:
        """Keep this iteration's EMA generator (an fp16 export, ~23 MB) as
        RUN/snapshots/generator_ITER.safetensors, so a long run can be evaluated or shipped from any
        point of its history."""
        tensors = prefixed(self.G_ema.state_dict(), "g_ema")
        tensors["w_avg"] = self.G_ema.mean_latent(4096).cpu()
        keep, meta = generator_export(tensors, self.checkpoint_meta())
        path = self.out / "snapshots" / f"generator_{self.iteration:06d}.safetensors"
        path.parent.mkdir(parents=True, exist_ok=True)
        save_checkpoint(path, keep, meta | {"exported_from": str(self.out)})
        return path

    def save(self, path: Path | None = None) -> Path:
        path = path or self.out / "checkpoint.safetensors"
        tensors = {}
        tensors.update(prefixed(self.G.state_dict(), "g"))
        tensors.update(prefixed(self.D.state_dict(), "d"))
        tensors.update(prefixed(self.G_ema.state_dict(), "g_ema"))
        tg, info_g = optimizer_to_flat(self.opt_g, "opt_g")
        td, info_d = optimizer_to_flat(self.opt_d, "opt_d")
        tensors.update(tg)
        tensors.update(td)
        tensors["rng_torch"] = torch.get_rng_state()
        tensors["mean_path"] = self.mean_path.reshape(1).cpu()
        tensors["w_avg"] = self.G_ema.mean_latent(4096).cpu()
        meta = self.checkpoint_meta()
        meta["opt_g"], meta["opt_d"] = info_g, info_d
        save_checkpoint(path, tensors, meta)
        return path

    def _set_learning_rates(self, g_ratio: float, d_ratio: float) -> None:
        """Adam lr of G and D from the config (lazy-regularisation scaled), e.g. a lowered one on resume."""
        for group in self.opt_g.param_groups:
            group["lr"] = self.tcfg.g_lr * g_ratio
        for group in self.opt_d.param_groups:
            group["lr"] = self.tcfg.d_lr * d_ratio

    def _restore(self, tensors: dict, meta: dict) -> None:
        try:
            self.G.load_state_dict(unprefixed(tensors, "g"))
            self.D.load_state_dict(unprefixed(tensors, "d"))
            self.G_ema.load_state_dict(unprefixed(tensors, "g_ema"))
            optimizer_from_flat(self.opt_g, tensors, meta["opt_g"], "opt_g")
            optimizer_from_flat(self.opt_d, tensors, meta["opt_d"], "opt_d")
        except (RuntimeError, KeyError, ValueError) as exc:
            raise CheckpointError(f"checkpoint does not fit this model: {exc}") from exc
        torch.set_rng_state(tensors["rng_torch"].to(torch.uint8).cpu())
        self.mean_path = tensors["mean_path"].reshape(()).to(self.device)
        self.iteration = int(meta["iteration"])
        self.elapsed = float(meta.get("elapsed_s", 0.0))

    # --- samples -------------------------------------------------------------------------------
    @torch.no_grad()
    def write_samples(self) -> dict:
        from modi.io.bvh import write_bvh
        from modi.io.plots import contact_sheet, loss_curves

        model = Model(self.G_ema, self.skeleton, self.normalizer, self.G_ema.mean_latent(1024), {}, None)
        raw = model.synthesize_raw(model.map(self.sample_z.to(self.device)))
        batch = model.decode(raw)
        folder = self.out / "samples" / f"iter_{self.iteration:06d}"
        folder.mkdir(parents=True, exist_ok=True)
        for i in range(min(4, len(batch))):
            write_bvh(folder / f"sample_{i}.bvh", clip_to_bvh(model.clip(batch, i), self.skeleton))
        contact_sheet(batch.joints, self.skeleton.parents, batch.contacts, self.skeleton.feet,
                      self.out / "samples" / f"sheet_{self.iteration:06d}.png")
        if (self.out / "log.jsonl").exists():
            loss_curves(self.out / "log.jsonl", self.out / "losses.png")
        skate = foot_skate_per_sample(raw.double().cpu(), self.skeleton) * self.skeleton.unit_to_metre * 100
        c = batch.raw[:, self.skeleton.num_joints + 1:self.skeleton.num_joints + 3, 0]
        return {"sample_skate_cm_s": float(skate.mean()), "contact_raw_min": float(c.min()),
                "contact_raw_max": float(c.max()), "nan": bool(np.isnan(batch.raw).any())}

    # --- loop ----------------------------------------------------------------------------------
    def run(self) -> None:
        c = self.tcfg
        main = self.dist.main
        if main:
            self.out.mkdir(parents=True, exist_ok=True)
        log = open(self.out / "log.jsonl", "a") if main else None
        stop = {"flag": False}
        saved = self.iteration if self.resumed_meta else None  # iteration of the checkpoint on disk

        def on_signal(sig, frame):  # Ctrl-C; SIGTERM from a scheduler, or from torchrun when a rank died
            stop["flag"] = True

        old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        bar = tqdm(total=c.iters, initial=self.iteration, disable=not (self.progress and main), unit="it",
                   dynamic_ncols=True)
        start, start_elapsed = time.perf_counter(), self.elapsed
        lost = None
        try:
            if self.iteration == 0 and main:
                self._report(log, self.write_samples() | {"iter": 0})
            while self.iteration < c.iters:
                over = c.minutes is not None and self.elapsed - start_elapsed > c.minutes * 60
                if self.dist.any(stop["flag"] or over):  # every rank stops at the same iteration
                    break
                logs = self.step()
                self.elapsed = start_elapsed + time.perf_counter() - start
                bar.update(1)
                if main and (self.iteration % c.log_every == 0 or self.iteration == 1):
                    logs["elapsed_s"] = round(self.elapsed, 2)
                    log.write(json.dumps(logs) + "\n")
                    log.flush()
                    bar.set_postfix({k: f"{logs[k]:.3f}" for k in ("d", "g", "foot") if k in logs})
                if main and self.iteration % c.ckpt_every == 0:
                    self.save()
                    saved = self.iteration
                if main and c.snapshot_every and self.iteration % c.snapshot_every == 0:
                    self.snapshot()
                if main and self.iteration % c.sample_every == 0:
                    self._report(log, self.write_samples() | {"iter": self.iteration})
        except RanksLost as exc:  # mid-iteration: this rank's state is half a step on, keep the last checkpoint
            lost = exc
        finally:
            bar.close()
            if lost is None:
                self.dist.check_in_sync(self.G)
            if main and lost is None:
                self.save()
                self._report(log, self.write_samples() | {"iter": self.iteration})
            if log is not None:
                log.close()
            for s, handler in old.items():
                signal.signal(s, handler)
            if main and stop["flag"] and lost is None:
                print(f"interrupted: checkpoint saved at iteration {self.iteration} in {self.out}")
        if lost is not None:
            if not main:
                where = f"the last checkpoint rank 0 wrote is in {self.out}"
            elif saved is None:
                where = "no checkpoint was written yet"
            else:
                where = (f"the last checkpoint, {self.out / 'checkpoint.safetensors'} (iteration {saved}), is intact: "
                         "continue with --resume")
            raise RanksLost(f"{lost}; training stopped at iteration {self.iteration}, {where}") from lost

    def _report(self, log, stats: dict) -> None:
        stats = {"kind": "samples", **stats}
        log.write(json.dumps(stats) + "\n")
        log.flush()
