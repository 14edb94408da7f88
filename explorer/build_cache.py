"""Precompute the latent-map cache for a checkpoint (what the explorer would compute on first start):
``python -m explorer.build_cache --ckpt assets/default.safetensors [--n 4096] [--method umap] [--k 8]``.
For a checkpoint inside ``assets/`` the cache is written there, so the app opens with its map ready."""
from __future__ import annotations

import argparse
import sys
import time

from modi import ModiError


class _Ctx:
    """The slice of a worker job context that Session.build_map uses, printing progress."""

    version = 0
    tag = ""

    def progress(self, fraction: float, message: str) -> None:
        print(f"  {fraction * 100:5.1f}%  {message}", flush=True)

    def post(self, value, kind) -> None:
        pass

    def cancelled(self) -> bool:
        return False


def main(argv=None) -> int:
    from modi import Model, resolve_checkpoint

    from .jobs import Session
    from .requests import MapRequest

    p = argparse.ArgumentParser(prog="python -m explorer.build_cache", description=__doc__)
    p.add_argument("--ckpt", default=None)
    p.add_argument("--n", type=int, default=4096)
    p.add_argument("--method", choices=["umap", "tsne", "pca"], default="umap")
    p.add_argument("--k", type=int, default=8)
    p.add_argument("--space", choices=["w", "classifier", "attributes"], default="w",
                   help="what the map embeds: W, or what the motions do (classifier features, attribute scores)")
    args = p.parse_args(argv)
    try:
        t = time.perf_counter()
        session = Session(Model.load(resolve_checkpoint(args.ckpt)), embed_server=False, write_shipped_cache=True)
        res = session.build_map(MapRequest(args.n, args.method, args.k, args.space), _Ctx())
        print(f"map cache ({args.method}, n={args.n}, k={args.k}) in {res.cache_path or '?'} "
              f"after {time.perf_counter() - t:.1f} s{' (already cached)' if res.from_cache else ''}")
    except ModiError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
