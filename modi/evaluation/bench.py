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


def run_model_bench(ckpt: str | None = None, quick: bool = False, device: str = "auto", config=None,
                    compile: bool = False) -> dict:
    """Times the generator (mapping + synthesis, no grad) on the training path (``g_*``) and the
    fused inference path (``g_fused_*``, with its one-off build ``g_fused_setup_s``), and one full
    training iteration. ``compile`` also times ``torch.compile`` of the fused path (``g_compile_*``:
    minutes on a small CPU).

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

    t = time.perf_counter()
    fast = model.fast_generator()
    setup = time.perf_counter() - t

    def gen_fast(b):
        z = torch.randn(b, cfg.latent_dim, device=dev)

        def run():
            fast.synthesis(fast.mapping(z))
            sync()
        return run

    lat1 = _timed(gen(1), reps * 2)
    fast1 = _timed(gen_fast(1), reps * 2)
    f16 = _timed(gen(16), reps)
    fast16 = _timed(gen_fast(16), reps)
    f64 = _timed(gen(64), max(3, reps // 4))
    fast64 = _timed(gen_fast(64), max(3, reps // 4))
    compiled = {}
    if compile:  # one graph per batch size, built by its first call
        fast.compile()
        for b, name, n in ((1, "latency_b1", reps * 2), (16, "forward_b16", reps)):
            run = gen_fast(b)
            t = time.perf_counter()
            run()
            compiled[f"g_compile_b{b}_s"] = time.perf_counter() - t
            compiled[f"g_compiled_{name}_ms"] = _timed(run, n) * 1000
        fast.compile(enabled=False)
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
        "g_fused_setup_s": setup,
        "g_fused_latency_b1_ms": fast1 * 1000,
        "g_fused_forward_b16_ms": fast16 * 1000,
        "g_fused_throughput_b64_per_s": 64 / fast64,
        **compiled,
        "train_iter_b16_s": it_s,
        "train_iters_per_hour": 3600 / it_s,
        "peak_rss_mb": peak,
    }
