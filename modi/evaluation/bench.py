"""``modi bench``: generator latency/throughput and training-iteration cost on this machine."""
from __future__ import annotations

import platform
import resource
import tempfile
import time

import numpy as np
import torch


def _cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def device_string(device: torch.device) -> str:
    if device.type == "cuda":
        return f"cuda: {torch.cuda.get_device_name(device)}"
    return f"cpu: {_cpu_name()}, {torch.get_num_threads()} threads"


def _timed(fn, repeats: int, warmup: int = 2) -> float:
    """Median wall time (s) of fn over ``repeats`` runs."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def run_model_bench(ckpt: str | None = None, quick: bool = False, device: str = "auto", config=None) -> dict:
    """Times the generator (mapping + synthesis, no grad) and one full training iteration.

    Without ``ckpt`` a default-size model is built on the synthetic humanoid (same skeleton shape
    as the Bandai-Namco data), so the numbers do not depend on any file.
    """
    from modi.data.synthetic import synthetic_dataset
    from modi.model import Model, build_generator
    from modi.nn.generator import ModelConfig
    from modi.train.gan import TrainConfig, Trainer, resolve_device

    dev = resolve_device(device)
    ds = synthetic_dataset()
    if ckpt:
        model = Model.load(ckpt, device=str(dev))
        cfg = model.G.cfg
    else:
        cfg = config or ModelConfig()
        torch.manual_seed(0)
        G = build_generator(cfg, ds.skeleton).to(dev)
        model = Model(G, ds.skeleton, ds.normalizer, G.mean_latent(512))
    G = model.G
    sync = (lambda: torch.cuda.synchronize()) if dev.type == "cuda" else (lambda: None)
    reps = 5 if quick else 20

    def gen(b):
        z = torch.randn(b, cfg.latent_dim, device=dev)

        def run():
            with torch.no_grad():
                G.synthesis(G.broadcast(G.mapping(z)))
            sync()
        return run

    lat1 = _timed(gen(1), reps * 2)
    f16 = _timed(gen(16), reps)
    f64 = _timed(gen(64), max(3, reps // 4))
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(ds, tmp, cfg, TrainConfig(batch=16, device=str(dev)), progress=False)
        for _ in range(2):
            trainer.step()
        n_iter = 16 if quick else 32  # covers the lazy R1 (every 16) and path-length (every 4) steps
        sync()
        t = time.perf_counter()
        for _ in range(n_iter):
            trainer.step()
        sync()
        it_s = (time.perf_counter() - t) / n_iter
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return {
        "device": device_string(dev),
        "g_latency_b1_ms": lat1 * 1000,
        "g_forward_b16_ms": f16 * 1000,
        "g_throughput_b64_per_s": 64 / f64,
        "train_iter_b16_s": it_s,
        "train_iters_per_hour": 3600 / it_s,
        "peak_rss_mb": peak,
    }
