"""``modi generate``: sample motions -> BVH files, an npz of W and joints, a contact sheet PNG."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from modi.apps.footik import clean_batch
from modi.data.dataset import save_npz_atomic
from modi.errors import ModiError
from modi.io.assets import resolve_checkpoint
from modi.io.bvh import write_bvh
from modi.io.plots import contact_sheet
from modi.model import Model

FPS = 30.0
MAX_SECONDS = 3600.0


def seeds_for(seed: int, n: int) -> list[int]:
    """n distinct per-motion seeds derived from one run seed (same seed -> same motions)."""
    rng = np.random.default_rng(seed)
    return [int(s) for s in rng.choice(2 ** 31 - 1, size=n, replace=False)]


def sheet_paths(out_dir: Path, n: int, page: int) -> list[Path]:
    """contact_sheet.png for one page of motions, else contact_sheet_001.png, _002 ..."""
    pages = -(-n // page)
    if pages == 1:
        return [out_dir / "contact_sheet.png"]
    return [out_dir / f"contact_sheet_{i + 1:03d}.png" for i in range(pages)]


def long_motions(model: Model, w, frames: int, encoder: str | None = None, progress=None):
    """MotionBatch of ``frames`` frames continuing G(w) (``MotionStream``)."""
    from modi.apps.endless import MotionStream
    from modi.io.assets import resolve_encoder
    from modi.nn.encoder import load_encoder

    enc = load_encoder(resolve_encoder(encoder, ckpt=model.path), model)
    stream = MotionStream.from_w(model, enc, w)
    stream.extend_to(frames, progress)
    raw = model.synthesize_raw(w) if frames <= 64 else stream.raw[..., :frames]
    return model.decode(raw[..., :frames])


def generate(ckpt: str | None, out: str, n: int = 16, seed: int = 0, truncation: float = 1.0,
             clean_feet: bool = False, model: Model | None = None, sheet_page: int = 16,
             seconds: float | None = None, encoder: str | None = None, progress=None) -> dict:
    """Sample ``n`` motions into the folder ``out``: one BVH each, motions.npz (seeds, W (n, D), joints
    (n, T, J, 3) metres, contacts (n, T, 2)) and contact sheets of ``sheet_page`` motions each.
    With ``seconds`` each motion goes on for that long (``modi.apps.endless``, through the
    ``encoder`` file, default the one for the checkpoint); ``progress(done, total)`` in frames.
    Arguments are checked before anything is loaded or written."""
    if seconds is not None and not 0 < seconds <= MAX_SECONDS:
        raise ModiError(f"--seconds: must be in (0, {MAX_SECONDS:g}], got {seconds:g}")
    if n < 1:
        raise ModiError(f"--n: need at least one motion, got {n}")
    if not 0.0 <= truncation <= 2.0:
        raise ModiError(f"--truncation: ψ must be in [0, 2], got {truncation}")
    if sheet_page < 1:
        raise ModiError(f"sheet_page must be at least 1, got {sheet_page}")
    model = model or Model.load(resolve_checkpoint(ckpt))
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    seeds = seeds_for(seed, n)
    w = model.sample_w(seeds, truncation)
    if seconds is None:
        batch = model.synthesize(w)
    else:
        batch = long_motions(model, w, round(seconds * FPS), encoder, progress)
    if clean_feet:
        batch = clean_batch(model, batch)
    for i, s in enumerate(seeds):
        write_bvh(out_dir / f"motion_{i:03d}_seed{s}.bvh", model.to_bvh(batch, i))
    npz = out_dir / "motions.npz"
    save_npz_atomic(npz, {"seeds": np.array(seeds), "w": w.cpu().numpy(), "joints": batch.joints,
                          "contacts": batch.contacts, "truncation": np.array(truncation)})
    sheets = sheet_paths(out_dir, n, sheet_page)
    for k, png in enumerate(sheets):
        rows = slice(k * sheet_page, (k + 1) * sheet_page)
        contact_sheet(batch.joints[rows], model.skeleton.parents, batch.contacts[rows], model.skeleton.feet, png,
                      titles=[f"seed {s}" for s in seeds[rows]])
    return {"n": n, "npz": str(npz), "png": [str(p) for p in sheets], "seeds": seeds}
