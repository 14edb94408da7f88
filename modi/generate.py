"""``modi generate``: sample motions -> BVH files, an npz of W and joints, a contact sheet PNG."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .assets import resolve_checkpoint
from .bvh import write_bvh
from .data import save_npz_atomic
from .footik import clean_batch
from .model import Model
from .plots import contact_sheet


def seeds_for(seed: int, n: int) -> list[int]:
    """n distinct per-motion seeds derived from one run seed (same seed -> same motions)."""
    rng = np.random.default_rng(seed)
    return [int(s) for s in rng.choice(2 ** 31 - 1, size=n, replace=False)]


def generate(ckpt: str | None, out: str, n: int = 16, seed: int = 0, truncation: float = 1.0,
             clean_feet: bool = False, model: Model | None = None) -> dict:
    model = model or Model.load(resolve_checkpoint(ckpt))
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    seeds = seeds_for(seed, n)
    w = model.sample_w(seeds, truncation)
    batch = model.synthesize(w)
    if clean_feet:
        batch = clean_batch(model, batch)
    for i, s in enumerate(seeds):
        write_bvh(out_dir / f"motion_{i:03d}_seed{s}.bvh", model.to_bvh(batch, i))
    npz = out_dir / "motions.npz"
    save_npz_atomic(npz, {"seeds": np.array(seeds), "w": w.cpu().numpy(), "joints": batch.joints,
                          "contacts": batch.contacts, "truncation": np.array(truncation)})
    png = out_dir / "contact_sheet.png"
    contact_sheet(batch.joints, model.skeleton.parents, batch.contacts, model.skeleton.feet, png,
                  titles=[f"seed {s}" for s in seeds])
    return {"n": n, "npz": str(npz), "png": str(png), "seeds": seeds}
