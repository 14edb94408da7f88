"""Data parallelism under ``torchrun``: explicit gradient all-reduce (DDP's reducer does not support
the double-backward passes of the lazy R1 and path-length regularisers), as StyleGAN2-ADA does.

Every rank draws the same global batch (the same seed, the same RNG stream) and trains its shard
(``shard``), so a run equals one process training the whole batch, and a checkpoint's RNG state
(rank 0's) is every rank's. A collective that fails (a rank died, or did not answer within
``$MODI_DIST_TIMEOUT`` seconds) raises ``RanksLost``.

A rank ends through ``leave_process``: Python's own teardown would run while gloo's worker threads
still release the last collective's tensors, which needs the GIL, and abort the rank in a few runs
out of a hundred ("terminate called without an active exception", SIGABRT)."""
from __future__ import annotations

import os
import sys
from datetime import timedelta

import torch

from modi.errors import ModiError

TIMEOUT_ENV = "MODI_DIST_TIMEOUT"
DEFAULT_TIMEOUT_S = 600.0  # longer than rank 0 ever spends writing a checkpoint and samples


class RanksLost(ModiError):
    """A collective failed: another rank of the run died or stopped answering."""


class Distributed:
    """torchrun environment (WORLD_SIZE/RANK/LOCAL_RANK) or a single process."""

    def __init__(self, device: torch.device):
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        self.local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        self.timeout = float(os.environ.get(TIMEOUT_ENV) or DEFAULT_TIMEOUT_S)
        self.device = device
        if self.world > 1 and device.type == "cuda" and device.index is None:
            self.device = torch.device("cuda", self.local_rank)  # one GPU per rank of a node
            torch.cuda.set_device(self.device)
        if self.world > 1 and not torch.distributed.is_initialized():
            backend = "nccl" if device.type == "cuda" else "gloo"
            torch.distributed.init_process_group(backend, timeout=timedelta(seconds=self.timeout))

    @property
    def main(self) -> bool:
        return self.rank == 0

    def _collective(self, fn, *args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except RuntimeError as exc:  # gloo / NCCL: peer closed the connection, or the timeout passed
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise RanksLost(f"rank {self.rank} of {self.world} lost the other ranks (one died, or did not answer "
                            f"within {self.timeout:g} s, ${TIMEOUT_ENV}): {first}") from exc

    def shard(self, x: torch.Tensor, group: int = 1) -> torch.Tensor:
        """This rank's rows of ``x``, a global batch the same on every rank. With ``group`` g the
        rows are dealt as the discriminator's minibatch-stddev groups them (row i is in group
        i mod B/g), so each rank holds whole groups; otherwise (or when they do not divide
        among the ranks) a contiguous block."""
        if self.world == 1:
            return x
        b = len(x)
        if b % self.world:
            raise ValueError(f"a batch of {b} does not divide among {self.world} ranks")
        cols = b // group if b % group == 0 else b
        if cols % self.world:
            cols = b
        per = cols // self.world
        rows = x.reshape(b // cols, cols, *x.shape[1:])[:, self.rank * per:(self.rank + 1) * per]
        return rows.reshape(-1, *x.shape[1:])

    def average_grads(self, module: torch.nn.Module) -> None:
        if self.world == 1:
            return
        grads = [p.grad for p in module.parameters() if p.grad is not None]
        if not grads:
            return
        flat = torch.cat([g.reshape(-1) for g in grads])
        self._collective(torch.distributed.all_reduce, flat)
        flat /= self.world
        offset = 0
        for g in grads:
            g.copy_(flat[offset:offset + g.numel()].view_as(g))
            offset += g.numel()

    def average(self, t: torch.Tensor) -> torch.Tensor:
        """Mean of a (detached) tensor over the ranks."""
        if self.world == 1:
            return t
        t = t.detach().clone()
        self._collective(torch.distributed.all_reduce, t)
        return t / self.world

    def broadcast(self, module: torch.nn.Module) -> None:
        if self.world > 1:
            for t in list(module.parameters()) + list(module.buffers()):
                self._collective(torch.distributed.broadcast, t.data, 0)

    def check_in_sync(self, module: torch.nn.Module) -> None:
        """Raise if replicas drifted apart (they must stay identical under gradient averaging)."""
        if self.world == 1:
            return
        total = torch.stack([p.detach().double().sum() for p in module.parameters()]).sum().reshape(1)
        lo, hi = total.clone(), total.clone()
        self._collective(torch.distributed.all_reduce, lo, op=torch.distributed.ReduceOp.MIN)
        self._collective(torch.distributed.all_reduce, hi, op=torch.distributed.ReduceOp.MAX)
        if float(hi - lo) > 1e-6 * max(1.0, abs(float(hi))):
            raise RuntimeError(f"data-parallel replicas diverged (parameter sums {float(lo)} vs {float(hi)})")

    def mean(self, value: float) -> float:
        if self.world == 1:
            return value
        t = torch.tensor([value], dtype=torch.float64, device=self.device)
        self._collective(torch.distributed.all_reduce, t)
        return float(t) / self.world

    def agree(self, *values: float) -> list[float]:
        """The largest of each value over the ranks (a stop flag any rank raised, the longest elapsed time)."""
        if self.world == 1:
            return [float(v) for v in values]
        t = torch.tensor([float(v) for v in values], dtype=torch.float64, device=self.device)
        self._collective(torch.distributed.all_reduce, t, op=torch.distributed.ReduceOp.MAX)
        return t.tolist()

    def any(self, flag: bool) -> bool:
        """Whether any rank raised ``flag`` (every rank then stops at the same iteration)."""
        return self.agree(flag)[0] > 0


def leave_process(code: int) -> int:
    """A process's last act (``modi.cli.run`` calls it). A torchrun rank takes its process group down, flushes its
    output and exits with ``code`` at once, skipping the interpreter teardown that races gloo's
    threads; any other process gets ``code`` back."""
    if not torch.distributed.is_initialized():
        return code
    torch.distributed.destroy_process_group()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
