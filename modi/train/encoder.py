"""``modi train-encoder``: train the encoder against a frozen generator (paper §3.4, eq. 4-8).

Same run-folder conventions as ``modi train``: exact resume from RUN/checkpoint.safetensors
(iteration-based cosine LR schedule; ``minutes`` is a total wall-time budget, counted across
resumed sessions, and the schedule then follows whichever of iterations / time runs out first), atomic
checkpoints, a tqdm bar, RUN/log.jsonl (training rows, ``"kind": "eval"`` rows with the test
split's MPJPE, ``"kind": "samples"`` rows), RUN/losses.png, RUN/samples/sheet_*.png (input /
reconstruction row pairs) and Ctrl-C saving a checkpoint. RUN/encoder.safetensors holds the
weights only (what apps load and what ships as assets/encoder.safetensors). Data-parallel under
``torchrun`` as ``modi train`` is: every rank trains a shard of each batch, rank 0 writes.
"""
from __future__ import annotations

import json
import math
import signal
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from modi.data.dataset import Dataset, load_dataset
from modi.errors import CheckpointError, DataError, ModiError
from modi.io.checkpoint import optimizer_from_flat, optimizer_to_flat, unprefixed
from modi.model import Model
from modi.nn.encoder import (
    EncoderConfig,
    build_encoder,
    check_generator,
    encoder_losses,
    parse_mask,
    read_encoder_file,
    sample_mask,
    save_encoder,
)
from modi.train.distributed import Distributed, RanksLost
from modi.train.gan import resolve_device
from modi.train.runs import missing_run_error


def init_from(enc: torch.nn.Module, path, model) -> dict:
    """Start ``enc`` from the encoder at ``path``: copy every tensor whose name and shape match.

    The source may belong to another generator of the same shape, and its head may be narrower
    or wider (other ``--reduce`` / ``--hidden``): those layers keep their fresh initialisation.
    The backbone must fit whole (CheckpointError naming the first misfit otherwise).
    -> {"copied": [names], "fresh": [names]}.
    """
    src = unprefixed(read_encoder_file(path, model.device)[0], "enc")
    own = enc.state_dict()
    copied = [k for k, v in own.items() if k in src and src[k].shape == v.shape]
    misfit = [k for k in own if k.startswith("backbone.") and k not in copied]
    if misfit:
        got = tuple(src[misfit[0]].shape) if misfit[0] in src else "missing"
        raise CheckpointError(f"{path}: no encoder weight fits this backbone (another generator shape, skeleton "
                              f"or level?): {misfit[0]} is {got}, needs {tuple(own[misfit[0]].shape)}")
    enc.load_state_dict({**own, **{k: src[k].to(own[k].dtype) for k in copied}})
    return {"copied": copied, "fresh": [k for k in own if k not in copied]}


@dataclass
class EncoderTrainConfig:
    batch: int = 16
    iters: int = 100_000        # an upper bound: by default the run is fitted to ``minutes``
    lr: float = 0.002
    lr_final: float = 0.05      # cosine decay to lr * lr_final over the run
    lambda_contact: float = 100.0
    lambda_root: float = 2.0
    lambda_pos: float = 0.1     # FK positions in cm (root trajectory removed)
    ckpt_every: int = 250
    eval_every: int = 250
    sample_every: int = 500
    log_every: int = 10
    n_eval: int = 64
    seed: int = 0
    device: str = "auto"
    minutes: float | None = 30.0  # total wall-time budget (None: iterations only, exactly reproducible)

    @classmethod
    def from_dict(cls, d: dict) -> "EncoderTrainConfig":
        return cls(**{k: v for k, v in d.items() if k in cls.__dataclass_fields__})

    def weights(self) -> dict:
        return {"contact": self.lambda_contact, "root": self.lambda_root, "pos": self.lambda_pos}


class EncoderTrainer:
    def __init__(self, gen_ckpt, data, out_dir, enc_cfg: EncoderConfig | None = None,
                 train_cfg: EncoderTrainConfig | None = None, resume: bool = False, progress: bool = True,
                 init: str | None = None):
        self.out = Path(out_dir)
        self.progress = progress
        ckpt = self.out / "checkpoint.safetensors"
        state = None
        if resume:
            if not ckpt.exists():
                raise missing_run_error(self.out)
            state = read_encoder_file(ckpt, "cpu")
            meta = state[1]
            enc_cfg = EncoderConfig.from_dict(meta["encoder"])
            saved = EncoderTrainConfig.from_dict(meta["train"])
            if train_cfg is not None:  # extend the run / change the time budget only
                saved.iters, saved.minutes = train_cfg.iters, train_cfg.minutes
            train_cfg = saved
        self.ecfg = enc_cfg or EncoderConfig()
        self.tcfg = train_cfg or EncoderTrainConfig()
        kind = parse_mask(self.ecfg.mask)[0]  # fail early on a bad spec
        if self.ecfg.unmasked and kind == "none":
            raise ValueError("an unmasked share needs a mask (e.g. --mask prefix:8-56 --unmasked 0.5)")
        sample_mask(self.ecfg.mask, 1, unmasked=self.ecfg.unmasked)  # and a share outside [0, 1)
        self.device = resolve_device(self.tcfg.device)
        self.dist = Distributed(self.device)
        self.device = self.dist.device
        if self.tcfg.batch % self.dist.world:
            raise ModiError(f"--batch {self.tcfg.batch} (all ranks together) must be a multiple of the "
                            f"{self.dist.world} ranks")
        self.model = gen_ckpt if isinstance(gen_ckpt, Model) else Model.load(gen_ckpt, str(self.device))
        if state is not None:
            check_generator(state[1], self.model, ckpt)
        ds = data if isinstance(data, Dataset) else load_dataset(data)
        self.data_path = "<in-memory>" if isinstance(data, Dataset) else str(data)
        if ds.skeleton.signature() != self.model.skeleton.signature():
            raise DataError(f"{self.data_path}: dataset skeleton differs from the generator's "
                            f"({self.model.path}); use the dataset the generator was trained on")
        norm = self.model.normalizer  # the generator's statistics define its output space
        self.train = norm.normalize(torch.as_tensor(ds.train).float()).to(self.device)
        test = ds.test if len(ds.test) else ds.train
        pick = np.linspace(0, len(test) - 1, min(self.tcfg.n_eval, len(test))).round().astype(int)
        self.test = norm.normalize(torch.as_tensor(test[pick]).float()).to(self.device)
        torch.manual_seed(self.tcfg.seed)
        self.enc = build_encoder(self.model, self.ecfg)
        self.opt = torch.optim.Adam(self.enc.parameters(), lr=self.tcfg.lr, betas=(0.9, 0.99))
        self.iteration, self.elapsed = 0, 0.0
        self.init_report: dict | None = None
        if state is not None:
            self._restore(*state)
        elif init:  # start from another encoder's weights: fine-tune a plain one for a mask, one
            self.init_report = init_from(self.enc, init, self.model)  # trained for an earlier generator, or widen its head
        self.dist.broadcast(self.enc)

    # --- one iteration ---------------------------------------------------------------------------
    def lr_at(self) -> float:
        c = self.tcfg
        progress = self.iteration / max(1, c.iters)
        if c.minutes is not None:
            progress = max(progress, self.elapsed / (60.0 * c.minutes))
        k = 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))
        return c.lr * (c.lr_final + (1 - c.lr_final) * k)

    def step(self) -> dict:
        c = self.tcfg
        self.enc.train()
        idx = self.dist.shard(torch.randint(0, len(self.train), (c.batch,)))  # every rank draws the whole batch
        target = self.train[idx.to(self.device)]
        mask = sample_mask(self.ecfg.mask, c.batch, target.shape[-1], unmasked=self.ecfg.unmasked)
        mask = self.dist.shard(mask).to(self.device)
        pred = self.model.G.synthesis(self.enc(target, mask))
        losses = encoder_losses(pred, target, self.model.normalizer, self.model.skeleton, c.weights())
        lr = self.lr_at()
        for g in self.opt.param_groups:
            g["lr"] = lr
        self.opt.zero_grad(set_to_none=True)
        losses["total"].backward()
        self.dist.average_grads(self.enc)
        self.opt.step()
        self.iteration += 1
        return {"iter": self.iteration, "lr": lr, **{k: float(v.detach()) for k, v in losses.items()}}

    @torch.no_grad()
    def evaluate(self) -> dict:
        """Losses and MPJPE (cm, root-aligned) on the fixed test subset, with the training mask (never
        whole); an encoder also trained on whole windows (``unmasked``) adds ``test_mpjpe_cm_whole``."""
        self.enc.eval()
        mask = sample_mask(self.ecfg.mask, len(self.test), self.test.shape[-1],
                           torch.Generator().manual_seed(0)).to(self.device)
        pred, err = self._test_errors(mask)
        losses = encoder_losses(pred, self.test, self.model.normalizer, self.model.skeleton, self.tcfg.weights())
        out = {"kind": "eval", "iter": self.iteration, **{f"test_{k}": float(v) for k, v in losses.items()},
               "test_mpjpe_cm": float(err["mpjpe_cm"].mean()), "test_rot_deg": float(err["rot_deg"].mean())}
        if self.ecfg.unmasked > 0:
            out["test_mpjpe_cm_whole"] = float(self._test_errors(torch.ones_like(mask))[1]["mpjpe_cm"].mean())
        return out

    def _test_errors(self, mask: torch.Tensor) -> tuple[torch.Tensor, dict]:
        from modi.apps.inversion import pose_errors

        pred = torch.cat([self._reconstruct(self.test[i:i + 32], mask[i:i + 32])
                          for i in range(0, len(self.test), 32)])
        norm = self.model.normalizer
        return pred, pose_errors(norm.denormalize(pred), norm.denormalize(self.test), self.model.skeleton)

    def _reconstruct(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """G(E(x)) of normalised x (B, E, K, T) + mask (B, T), normalised (B, E, K, T)."""
        return self.model.G.synthesis(self.enc(x, mask))

    # --- checkpoints ---------------------------------------------------------------------------
    def save(self) -> Path:
        path = self.out / "checkpoint.safetensors"
        flat, info = optimizer_to_flat(self.opt, "opt")
        meta = {"train": asdict(self.tcfg), "iteration": self.iteration, "elapsed_s": self.elapsed,
                "data": self.data_path, "opt": info}
        save_encoder(self.out / "encoder.safetensors", self.enc, self.model, extra_meta=meta | {"opt": None})
        save_encoder(path, self.enc, self.model, {**flat, "rng_torch": torch.get_rng_state()}, meta)
        return path

    def _restore(self, tensors: dict, meta: dict) -> None:
        try:
            self.enc.load_state_dict(unprefixed(tensors, "enc"))
            optimizer_from_flat(self.opt, tensors, meta["opt"], "opt")
        except (RuntimeError, KeyError, ValueError) as exc:
            raise CheckpointError(f"encoder checkpoint does not fit this model: {exc}") from exc
        torch.set_rng_state(tensors["rng_torch"].to(torch.uint8).cpu())
        self.iteration = int(meta["iteration"])
        self.elapsed = float(meta.get("elapsed_s", 0.0))

    @torch.no_grad()
    def write_samples(self) -> None:
        from modi.io.plots import contact_sheet, loss_curves

        n = min(4, len(self.test))
        mask = sample_mask(self.ecfg.mask, n, self.test.shape[-1], torch.Generator().manual_seed(0)).to(self.device)
        self.enc.eval()
        raw_in = self.model.normalizer.denormalize(self.test[:n])
        raw_out = self.model.normalizer.denormalize(self._reconstruct(self.test[:n], mask))
        a, b = self.model.decode(raw_in), self.model.decode(raw_out)
        joints = np.stack([x for pair in zip(a.joints, b.joints) for x in pair])
        contacts = np.stack([x for pair in zip(a.contacts, b.contacts) for x in pair])
        titles = [t for i in range(n) for t in (f"test {i}: input", f"test {i}: G(E(x)), mask {self.ecfg.mask}")]
        sk = self.model.skeleton
        contact_sheet(joints, sk.parents, contacts, sk.feet, self.out / "samples" / f"sheet_{self.iteration:06d}.png",
                      titles=titles)
        if (self.out / "log.jsonl").exists():
            loss_curves(self.out / "log.jsonl", self.out / "losses.png", keys=("total", "rec", "contact", "root",
                                                                               "pos", "test_mpjpe_cm"))

    # --- loop ----------------------------------------------------------------------------------
    def run(self) -> None:
        c = self.tcfg
        main = self.dist.main
        if main:
            self.out.mkdir(parents=True, exist_ok=True)
        log = open(self.out / "log.jsonl", "a") if main else None
        stop = {"flag": False}

        def on_signal(sig, frame):  # Ctrl-C; SIGTERM from a scheduler, or from torchrun when a rank died
            stop["flag"] = True

        old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        bar = tqdm(total=None if c.minutes is not None else c.iters, initial=self.iteration, unit="it",
                   disable=not (self.progress and main), dynamic_ncols=True)
        start, start_elapsed = time.perf_counter(), self.elapsed
        last_eval = {}
        lost = None
        try:
            while self.iteration < c.iters:
                # every rank takes the same time (the lr schedule follows it) and stops at the same iteration
                self.elapsed, flag = self.dist.agree(self.elapsed, stop["flag"])
                if flag or (c.minutes is not None and self.elapsed > c.minutes * 60):
                    break
                logs = self.step()
                self.elapsed = start_elapsed + time.perf_counter() - start
                bar.update(1)
                if main and (self.iteration % c.log_every == 0 or self.iteration == 1):
                    log.write(json.dumps(logs | {"elapsed_s": round(self.elapsed, 2)}) + "\n")
                    log.flush()
                    post = {k: f"{logs[k]:.3f}" for k in ("rec", "pos", "contact")}
                    if last_eval:
                        post["test_mpjpe_cm"] = f"{last_eval['test_mpjpe_cm']:.2f}"
                    if c.minutes is not None:
                        post["min_left"] = f"{max(0.0, c.minutes - self.elapsed / 60):.1f}"
                    bar.set_postfix(post)
                if main and self.iteration % c.eval_every == 0:
                    last_eval = self.evaluate()
                    log.write(json.dumps(last_eval) + "\n")
                    log.flush()
                if main and self.iteration % c.ckpt_every == 0:
                    self.save()
                if main and self.iteration % c.sample_every == 0:
                    self.write_samples()
        except RanksLost as exc:  # mid-iteration: keep the last checkpoint
            lost = exc
        finally:
            bar.close()
            if lost is None:
                self.dist.check_in_sync(self.enc)
                if main:
                    self.save()
                final = self.evaluate()  # every rank: the caller reports it
                if main:
                    log.write(json.dumps(final) + "\n")
                    log.flush()
                    self.write_samples()
            if log is not None:
                log.close()
            for s, handler in old.items():
                signal.signal(s, handler)
            if main and stop["flag"] and lost is None:
                print(f"interrupted: checkpoint saved at iteration {self.iteration} in {self.out}")
        if lost is not None:
            where = (f"the last checkpoint in {self.out} is intact: continue with --resume" if main
                     else f"the last checkpoint rank 0 wrote is in {self.out}")
            raise RanksLost(f"{lost}; training stopped at iteration {self.iteration}, {where}") from lost
        self.final_eval = final
