"""Semantic edits along attribute directions (the Edit panel), worker side.

Directions are InterFaceGAN-style unit normals n̂ in W fitted by ``modi.latent.analysis`` (SVM
normals, their orthogonalised '.ortho' and mean-gradient '.grad' variants; '.path' ones are in W+,
one vector per synthesis slot: ``direction_kind``) and cached beside the checkpoint as ``<ckpt stem>.directions.safetensors`` (the shipped default:
``assets/default.directions.safetensors``).  An edit moves W+ slots ``[lo, hi]`` of every shown
character by ``Σ step_k n̂_k`` *after* truncation, so a step is in the same W units as the
direction's fitted edit radius whatever ψ is, and step 0 leaves W+ bit-identical.

The response curve of a direction is the attribute score of the shown main motion edited by
``α n̂`` for ``α`` in ``linspace(−r, r, CURVE_STEPS)`` (the direction's own step replaced, the other edits
kept).  Computing directions for a checkpoint that has none runs ``modi.fit_directions`` on N
latents, with progress and cancellation while it scores them.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from modi import ModiError

from .params import CURVE_STEPS, DIRECTIONS_N
from .requests import CurveResult, DirectionSet

DEFAULT_RADIUS = 3.0


def directions_file(ckpt: str) -> Path:
    """<ckpt stem>.directions.safetensors beside the checkpoint (the latent_eval cache)."""
    from modi import directions_path

    return directions_path(ckpt)


def _radius(d) -> float:
    r = d.metadata.get("edit_radius")
    try:
        r = float(r)
    except (TypeError, ValueError):
        return DEFAULT_RADIUS
    return r if np.isfinite(r) and r > 0 else DEFAULT_RADIUS


def _suggested(d) -> list | None:
    """The calibrated W+ slot range ([lo, hi) in the file) as inclusive [lo, hi], or None."""
    sl = d.metadata.get("edit_slots")
    try:
        lo, hi = int(sl[0]), int(sl[1])
    except (TypeError, ValueError, IndexError):
        return None
    return [lo, hi - 1] if 0 <= lo < hi else None


def direction_kind(name: str, d) -> str:
    """How a ``modi.Direction`` was made, from its metadata's ``method`` (written by
    ``modi.latent.analysis``), else its name's suffix and shape: 'ortho' (an SVM normal
    orthogonalised against the others), 'path' (W+, one vector per synthesis slot), 'gradient'
    (the mean gradient in W) or 'svm' (the linear-SVM boundary normal in W)."""
    method = str(d.metadata.get("method", ""))
    if name.endswith(".ortho") or d.metadata.get("orthogonal_to"):
        return "ortho"
    if method == "path" or name.endswith(".path") or np.ndim(d.normal) == 2:
        return "path"
    if method == "gradient" or name.endswith(".grad"):
        return "gradient"
    return "svm"


def load_direction_set(path, model_hash: str = "", latent_dim: int | None = None,
                       n_latent: int | None = None) -> DirectionSet:
    """Read a directions file (ModiError naming it when unreadable or for another latent size).
    Normals are (D,) directions in W or (L, D) directions in W+ (one vector per slot)."""
    from modi import ATTRIBUTE_ALIASES, cosine_matrix, load_directions

    dirs = load_directions(path)
    if not dirs:
        raise ModiError(f"{path}: holds no directions")
    names = sorted(dirs, key=lambda n: (n.endswith(".ortho"), n))
    for n in names:
        shape = dirs[n].normal.shape
        fits = latent_dim is None or shape == (latent_dim,) or (
            len(shape) == 2 and shape[1] == latent_dim and (n_latent is None or shape[0] == n_latent))
        if not fits:
            slots = f" and {n_latent} W+ slots" if n_latent is not None else ""
            raise ModiError(f"{path}: direction {n!r} has shape {shape}, this model's W has {latent_dim} values"
                            f"{slots} (a file for another model?)")
    hashes = {str(dirs[n].metadata.get("params", {}).get("ckpt_hash", "")) for n in names} - {""}
    note = ""
    if model_hash and hashes and model_hash not in hashes:
        note = f"fitted for checkpoint {', '.join(sorted(hashes))}, not {model_hash}: recompute for exact directions"
    attrs = {}
    for n in names:
        base = dirs[n].attr or n.removesuffix(".ortho")
        attrs[n] = ATTRIBUTE_ALIASES.get(base, base)
    return DirectionSet(
        path=str(path), names=names, attrs=attrs, radius={n: _radius(dirs[n]) for n in names},
        val_accuracy={n: float(dirs[n].val_accuracy) for n in names},
        remaining_accuracy={n: float(dirs[n].remaining_accuracy) for n in names},
        n_train={n: int(dirs[n].n_train) for n in names},
        cosine=cosine_matrix([dirs[n] for n in names]),
        normals={n: np.asarray(dirs[n].normal, np.float32) for n in names}, note=note,
        suggested_slots={n: sl for n in names if (sl := _suggested(dirs[n])) is not None},
        kinds={n: direction_kind(n, dirs[n]) for n in names})


def find_directions(model) -> tuple[DirectionSet | None, str]:
    """The directions beside ``model``'s checkpoint, or (None, why not)."""
    path = directions_file(model.path)
    if not path.is_file():
        return None, f"no directions file for this checkpoint ({path.name})"
    try:
        return load_direction_set(path, model.hash, model.latent_dim, model.n_latent), ""
    except ModiError as exc:
        return None, str(exc)


# ------------------------------------------------------------------------------- applying
def slot_range(slots, n_latent: int) -> tuple[int, int]:
    """Inclusive [lo, hi] clipped to the model's W+ slots (None = all)."""
    if slots is None:
        return 0, n_latent - 1
    lo = int(np.clip(slots[0], 0, n_latent - 1))
    return lo, int(np.clip(slots[1], lo, n_latent - 1))


def edit_offset(dset: DirectionSet | None, steps: dict, latent_dim: int, notes: list | None = None,
                skip: str | None = None) -> np.ndarray | None:
    """Σ step · n̂ float32 over the non-zero steps (None when nothing moves): (D,) while every moved
    direction is in W, (L, D) once one is in W+."""
    total = np.zeros(latent_dim, np.float64)
    moved = False
    for name, step in sorted(steps.items()):
        if name == skip or float(step) == 0.0:
            continue
        n = None if dset is None else dset.normals.get(name)
        if n is None:
            if notes is not None:
                notes.append(f"edit: direction {name!r} is not loaded: ignored")
            continue
        total = total + float(step) * n.astype(np.float64)   # broadcasts (D,) to (L, D) for W+
        moved = True
    return total.astype(np.float32) if moved else None


def apply_edit(w_plus: np.ndarray, offset: np.ndarray | None, lo: int, hi: int, rows=None) -> np.ndarray:
    """w_plus (B, L, D): add offset (D,) or per slot (L, D) to slots lo..hi of the given rows (default
    all), in place."""
    if offset is None:
        return w_plus
    rows = slice(None) if rows is None else rows
    w_plus[rows, lo:hi + 1] += slot_part(offset, lo, hi)
    return w_plus


def slot_part(vector: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """What a (D,) W vector or (L, D) W+ vector adds to slots lo..hi: (1, D) or (hi − lo + 1, D)."""
    v = np.asarray(vector)
    return v[None] if v.ndim == 1 else v[lo:hi + 1]


# ------------------------------------------------------------------------------- scores
def roles_for(names):
    """JointRoles of the model's skeleton, or None when the attribute scores cannot name it."""
    from modi import JointRoles

    try:
        return JointRoles.from_names(list(names))
    except ModiError:
        return None


def live_scores(attrs, joints: np.ndarray, contacts: np.ndarray, roles) -> dict:
    """{attr: float} for one motion (T, J, 3) metres (modi.latent.attributes.score on the shown joints)."""
    from modi import score_attributes

    out = {}
    for a in sorted(set(attrs)):
        try:
            out[a] = float(score_attributes(a, joints[None], roles, contacts=contacts[None])[0])
        except ModiError:
            continue
    return out


def response_curve(model, dset: DirectionSet, name: str, base_w_plus: np.ndarray, lo: int, hi: int,
                   radius: float, steps: int = CURVE_STEPS.default, clean_feet: bool = False,
                   progress=None) -> CurveResult:
    """Score of G(base + α n̂ on slots lo..hi) for α in linspace(−radius, radius, steps)."""
    import torch

    if name not in dset.normals:
        raise ModiError(f"no direction {name!r}")
    roles = roles_for(model.skeleton.names)
    if roles is None:
        raise ModiError("the attribute scores cannot find the body parts of this skeleton")
    alphas = np.linspace(-float(radius), float(radius), int(steps)).astype(np.float64)
    w = np.repeat(np.asarray(base_w_plus, np.float32)[None], len(alphas), 0)
    w[:, lo:hi + 1] += (alphas[:, None, None] * slot_part(dset.normals[name], lo, hi)).astype(np.float32)
    if progress is not None:
        progress(0.1, f"response curve of {name}: synthesising {len(alphas)} motions")
    batch = model.synthesize(torch.as_tensor(w))
    if clean_feet:
        from modi import clean_batch

        batch = clean_batch(model, batch)
    from modi import score_attributes

    s = score_attributes(dset.attrs[name], batch.joints, roles, contacts=batch.contacts)
    return CurveResult(name, dset.attrs[name], alphas, np.asarray(s, np.float64), [lo, hi])


# ------------------------------------------------------------------------------- computing
def compute_directions(model, n: int = DIRECTIONS_N.default, progress=None, cancelled=None) -> DirectionSet | None:
    """Fit one direction per attribute on n latents with :func:`modi.fit_directions` (which
    writes the directions and the score cache beside the checkpoint) and return the loaded set
    (None if cancelled). ``progress(fraction, message)`` follows the scoring."""
    import torch

    from modi import ATTRIBUTES, Cancelled, fit_directions

    if not model.path:
        raise ModiError("the model has no checkpoint file to store directions beside")
    t0 = time.perf_counter()

    def scoring(fraction, message):
        if progress is not None:
            progress(0.9 * fraction, message)

    try:
        with torch.no_grad():
            dirs, _, failed = fit_directions(model, model.path, list(ATTRIBUTES), n=n, seed=0,
                                             progress=scoring, cancelled=cancelled)
    except Cancelled:
        return None
    if not dirs:
        raise ModiError("no direction could be fitted: " + "; ".join(f"{k}: {v}" for k, v in failed.items()))
    out = load_direction_set(directions_file(model.path), model.hash, model.latent_dim, model.n_latent)
    out.seconds = time.perf_counter() - t0
    if failed:
        out.note = "not fitted: " + "; ".join(f"{k} ({v})" for k, v in sorted(failed.items()))
    return out
