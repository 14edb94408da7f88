"""Latent-space analyses (paper §4.1): attribute directions by linear SVM in W with a cached file
beside the checkpoint and a monotonic-edit check, and K-means clusters of W scored against the
classifier's labels (purity, NMI).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from modi.errors import Cancelled, ModiError
from modi.latent.attributes import ATTRIBUTE_ALIASES, ATTRIBUTES, JointRoles
from modi.latent.directions import Direction, fit_direction, load_directions, orthogonalize, save_directions

GRAD = "gradual_right_arm_lift"
CHECK_SEED = 1_000_000_000   # check latents never overlap the fitting seeds 0..N-1
CALIBRATION_SEED = 1_500_000_000   # nor the calibration latents (edit setting chosen on these)


def directions_path(ckpt) -> Path:
    p = Path(ckpt)
    return p.with_name(p.stem + ".directions.safetensors")


def scores_path(ckpt) -> Path:
    p = Path(ckpt)
    return p.with_name(p.stem + ".attr_scores.npz")


def score_latents(model, w: torch.Tensor, attrs, batch: int = 64, progress=None,
                  cancelled=None) -> dict[str, np.ndarray]:
    """Synthesize W (N, D) in batches and score each attribute -> {attr: (N,) float64}.

    ``progress(fraction, message)`` is called between batches; when ``cancelled()`` turns true the
    scoring stops with :class:`modi.errors.Cancelled`."""
    roles = JointRoles.from_names(model.skeleton.names)
    out = {a: [] for a in attrs}
    for i in range(0, len(w), batch):
        if cancelled is not None and cancelled():
            raise Cancelled("scoring latents")
        if progress is not None:
            progress(i / len(w), f"scoring latents {i}/{len(w)}")
        mb = model.synthesize(w[i:i + batch])
        for a in attrs:
            out[a].append(ATTRIBUTES[a](mb.joints, roles, mb.contacts, 30.0))
    return {a: np.concatenate(v) for a, v in out.items()}


def _canonical(attrs) -> list[str]:
    names = [ATTRIBUTE_ALIASES.get(a, a) for a in (attrs or ATTRIBUTES)]
    unknown = [a for a in names if a not in ATTRIBUTES]
    if unknown:
        raise ModiError(f"unknown attribute(s) {unknown}; known: {', '.join(ATTRIBUTES)}")
    return list(dict.fromkeys(names))


def _load_scores(path: Path, params: dict) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            if json.loads(str(z["params"])) != params:
                return {}
            return {k: z[k].astype(np.float64) for k in z.files if k != "params"}
    except (OSError, ValueError, KeyError):
        return {}


def _save_scores(path: Path, params: dict, scores: dict[str, np.ndarray]) -> None:
    from modi.io.atomic import atomic_path

    with atomic_path(path, suffix=".npz") as tmp:  # float32 halves the file; scores need no more precision
        np.savez(tmp, params=np.array(json.dumps(params)),
                 **{k: np.asarray(v, dtype=np.float32) for k, v in scores.items()})


def _fit_params(model, n: int, seed: int, ratio: float) -> dict:
    """What a cached direction was fitted with (its scores share all but the ratio)."""
    return {"ckpt_hash": model.hash, "n": int(n), "seed": int(seed), "ratio": float(ratio),
            "space": "W", "truncation": 1.0}


def _score_params(params: dict) -> dict:
    return {k: v for k, v in params.items() if k != "ratio"}


def _fitting_latents(model, n: int, seed: int) -> torch.Tensor:
    """W (n, D) of the fitting seeds seed·10⁷ + [0, n), ψ = 1."""
    return model.sample_w(seed * 10_000_000 + np.arange(n), 1.0)


def fit_directions(model, ckpt, attrs=None, n: int = 10000, seed: int = 0, ratio: float = 0.2,
                   ortho: bool = False, force: bool = False, log=None, progress=None,
                   cancelled=None) -> tuple[dict[str, Direction], bool, dict]:
    """Fit (or reuse from ``<ckpt stem>.directions.safetensors``) one direction per attribute.

    Latents: W of seeds seed·10⁷ + [0, n), ψ = 1. A cached direction is reused when its stored
    params (checkpoint hash, n, seed, ratio, space) equal the current ones. Synthesis is the slow
    part, so every registered attribute is scored at once and the scores are cached too
    (``<ckpt stem>.attr_scores.npz``, same params); W is recomputed by the mapping network. With
    ``ortho`` each requested direction is also stored as '<attr>.ortho', orthogonal to all the
    other requested normals (editing it leaves their SVM distances unchanged). Returns
    (directions, reused (nothing synthesised), failed = {attr: reason}, e.g. nearly constant scores).
    ``progress`` and ``cancelled`` reach the scoring (see :func:`score_latents`).
    """
    log = log or (lambda s: None)
    attrs = _canonical(attrs)
    params = _fit_params(model, n, seed, ratio)
    path = directions_path(ckpt)
    cached: dict[str, Direction] = {}
    if path.is_file() and not force:
        try:
            cached = {k: d for k, d in load_directions(path).items()
                      if d.metadata.get("params") == params and not k.endswith(".ortho")}
        except ModiError as exc:
            log(f"ignoring unreadable cache: {exc}")
    todo = [a for a in attrs if a not in cached]
    failed: dict[str, str] = {}
    synthesised = False
    if todo:
        w = _fitting_latents(model, n, seed)
        sparams = _score_params(params)
        scores = {} if force else _load_scores(scores_path(ckpt), sparams)
        if any(a not in scores for a in todo):
            log(f"sampling {n} latents and scoring {len(ATTRIBUTES)} attributes")
            scores = score_latents(model, w, list(ATTRIBUTES), progress=progress, cancelled=cancelled)
            _save_scores(scores_path(ckpt), sparams, scores)
            synthesised = True
        wn = w.cpu().numpy().astype(np.float64)
        for a in todo:
            s = scores[a]
            try:
                d = fit_direction(wn, s, ratio=ratio, seed=seed, attr=a)
            except ModiError as exc:
                failed[a] = str(exc)
                continue
            cached[a] = _describe(d, wn, s, params)
    ok = [a for a in attrs if a in cached]
    out = {a: cached[a] for a in ok}
    if ortho and len(ok) > 1:
        for a in ok:
            out[a + ".ortho"] = orthogonalize(cached[a], [cached[b] for b in ok if b != a])
    keep = {k: v for k, v in cached.items() if k not in out}   # other attrs fitted with the same params
    if out and (todo or ortho):
        save_directions(path, {**keep, **out})
    return out, not synthesised, failed


def _describe(d: Direction, w: np.ndarray, s: np.ndarray, params: dict) -> Direction:
    """Store the fitting params, score statistics and the reference edit radius (2·max distance of
    the min/max-score samples to the boundary) in ``d.metadata``."""
    dist = d.distance(w)
    d.metadata.update(params=params, score_mean=float(s.mean()), score_std=float(s.std()),
                      score_min=float(s.min()), score_max=float(s.max()),
                      edit_radius=float(2 * max(abs(dist[np.argmin(s)]), abs(dist[np.argmax(s)]))),
                      distance_std=float(dist.std()))
    return d


def _smooth_twin_inputs(model, ckpt, attrs, n: int, seed: int, ratio: float, need_directions: bool):
    """What the '.grad' and '.path' fits share: the requested attributes with a smooth twin, the
    fitting params, their cached scores, the fitting latents (N, D) float64 and the stored
    directions -> (names, params, scores, latents, stored); names is empty when none has a twin.
    Raises ModiError when the SVM fit (scores, and with ``need_directions`` the SVM normals) is missing."""
    from modi.latent.gradient_direction import SURROGATES

    names = [a for a in _canonical(attrs) if a in SURROGATES]
    params = _fit_params(model, n, seed, ratio)
    if not names:
        return [], params, {}, None, {}
    scores = _load_scores(scores_path(ckpt), _score_params(params))
    path = directions_path(ckpt)
    stored = load_directions(path) if path.is_file() else {}
    missing = [a for a in names if a not in scores or (need_directions and a not in stored)]
    if missing:
        what = "directions and scores" if need_directions else "scores"
        raise ModiError(f"no cached {what} of {missing} for n={n}, seed={seed}: fit the SVM directions first")
    wn = _fitting_latents(model, n, seed).cpu().numpy().astype(np.float64)
    return names, params, scores, wn, stored


def fit_gradient_directions(model, ckpt, attrs=None, n: int = 10000, seed: int = 0, ratio: float = 0.2,
                            n_gradient: int = 256, log=None) -> dict[str, Direction]:
    """'<attr>.grad' for each requested attribute with a smooth twin (modi.latent.gradient_direction):
    the mean unit gradient over ``n_gradient`` latents, measured on the SVM's fitting latents and
    cached scores (run :func:`fit_directions` with the same n/seed first) and stored in the same file."""
    from modi.latent.gradient_direction import SUFFIX, gradient_direction

    log = log or (lambda s: None)
    names, params, scores, wn, _ = _smooth_twin_inputs(model, ckpt, attrs, n, seed, ratio, need_directions=False)
    if not names:
        return {}
    out = {}
    for a in names:
        log(f"mean gradient of the smooth {a} over {n_gradient} latents")
        out[a + SUFFIX] = _describe(gradient_direction(model, a, wn, scores[a], n=n_gradient, ratio=ratio, seed=seed),
                                    wn, scores[a], params)
    path = directions_path(ckpt)
    save_directions(path, {**(load_directions(path) if path.is_file() else {}), **out})
    return out


def fit_path_directions(model, ckpt, attrs=None, n: int = 10000, seed: int = 0, ratio: float = 0.2,
                        log=None, progress=None, **options) -> dict[str, Direction]:
    """'<attr>.path' for each requested attribute with a smooth twin (modi.latent.path_direction):
    a W+ direction optimised so that every step of the edit raises the score, started from the
    stored '<attr>.grad' (else the SVM normal) and measured on the SVM's fitting latents and cached
    scores (fit those first, with the same n/seed). Stored in the same file with the setting it was
    fitted for (all W+ slots, its radius) as its edit setting."""
    from modi.latent.gradient_direction import SUFFIX as GRAD_SUFFIX
    from modi.latent.path_direction import SUFFIX, path_direction

    log = log or (lambda s: None)
    names, params, scores, wn, stored = _smooth_twin_inputs(model, ckpt, attrs, n, seed, ratio, need_directions=True)
    if not names:
        return {}
    path = directions_path(ckpt)
    out = {}
    for a in names:
        init = stored.get(a + GRAD_SUFFIX) or stored[a]
        log(f"optimising the W+ path direction of {a} from its {init.metadata.get('method', 'svm')} direction")
        d = path_direction(model, a, init, wn, scores[a], ratio=ratio, seed=seed, progress=progress, **options)
        radius = d.metadata["path_radius"]
        d = _describe(d, wn, scores[a], params)
        # fitted for one setting, which it keeps: all slots at its radius (a calibration grid picks
        # among settings by noise; --check --recalibrate still runs one on request)
        d.metadata.update(edit_radius=radius, edit_radius_r0=radius, edit_slots=[0, model.n_latent])
        out[a + SUFFIX] = d
    save_directions(path, {**load_directions(path), **out})
    return out


def edit_scores(model, w: torch.Tensor, direction: Direction, attr: str, radius: float, steps: int = 7,
                slots: tuple[int, int] | None = None) -> np.ndarray:
    """Scores (N, steps) of G(w + α n̂) for α ∈ linspace(−radius, radius, steps); w (N, D) in W.
    ``slots`` = [lo, hi) moves only those W+ slots (None: all, i.e. an edit in W); a W+ normal
    (L, D) moves each slot by its own vector."""
    alphas = torch.as_tensor(np.linspace(-radius, radius, steps), dtype=w.dtype)
    n_hat = torch.as_tensor(direction.normal, dtype=w.dtype, device=w.device)
    L = model.n_latent
    lo, hi = (0, L) if slots is None else (int(slots[0]), int(slots[1]))
    on = torch.zeros(L, dtype=w.dtype)
    on[lo:hi] = 1.0
    wp = w[:, None, None, :].expand(len(w), steps, L, w.shape[1])
    edited = wp + alphas[None, :, None, None] * on[None, None, :, None] * n_hat
    return score_latents(model, edited.reshape(-1, L, w.shape[1]), [attr])[attr].reshape(len(w), steps)


def monotonic_fraction(scores: np.ndarray, tol: float) -> float:
    """Fraction of rows (N, steps) that rise monotonically: no step falls by more than ``tol``
    and the last score exceeds the first. A fall of exactly ``tol`` is allowed whatever the
    rounding (8/14 - 9/14 < -1/14 in floating point)."""
    s = np.asarray(scores, dtype=np.float64)
    slack = 1e-9 * max(1.0, float(np.abs(s).max(initial=0.0)))
    ok = (np.diff(s, axis=1) >= -tol - slack).all(axis=1) & (s[:, -1] > s[:, 0] + slack)
    return float(ok.mean())


def _tolerance(direction: Direction, attr: str) -> float:
    return 1.0 / 14 if attr == GRAD else 0.02 * max(direction.metadata.get("score_std", 1.0), 1e-9)


def check_direction(model, direction: Direction, attr: str = GRAD, n: int = 100, steps: int = 7,
                    radius: float | None = None, tol: float | None = None, seed: int = CHECK_SEED,
                    slots: tuple[int, int] | None = None) -> dict:
    """Monotonic-edit check: n fresh latents, ``steps`` edits in [−r, r] along n̂ on W+ slots
    ``slots`` = [lo, hi) (None: all).

    r defaults to the reference radius (2·max distance of the min/max-score samples to the
    boundary). tol defaults to one quantum of the grad score (1/14: one of its 14 window-to-window
    rises flipping); tolerances 0 and 2·tol are reported as ``strict`` and ``loose``.
    """
    attr = ATTRIBUTE_ALIASES.get(attr, attr)
    r = float(radius if radius is not None else direction.metadata.get("edit_radius", 3.0))
    tol = _tolerance(direction, attr) if tol is None else tol
    w = model.sample_w(seed + np.arange(n), 1.0)
    s = edit_scores(model, w, direction, attr, r, steps, slots)
    lo, hi = (0, model.n_latent) if slots is None else (int(slots[0]), int(slots[1]))
    return {"attr": attr, "n": n, "steps": steps, "radius": r, "tol": tol, "slots": [lo, hi],
            "monotonic": monotonic_fraction(s, tol), "strict": monotonic_fraction(s, 0.0),
            "loose": monotonic_fraction(s, 2 * tol),
            "mean_scores": s.mean(0).tolist()}


def calibrate_edit(model, direction: Direction, attr: str, n: int = 150, steps: int = 7,
                   seed: int = CALIBRATION_SEED, radii=None, slot_ends=None) -> dict:
    """Pick the edit setting (W+ slots [0, hi), radius) under which moving along n̂ raises the score
    monotonically for the most of ``n`` calibration latents (seeds apart from the fitting and the
    check seeds, so a check afterwards is not flattered by the choice); ties go to the larger mean
    rise. Radii default to multiples of the fitting latents' spread along n̂ (distance_std).
    -> {"slots": [0, hi), "radius", "monotonic", "rise", "grid": [[hi, r, monotonic, rise], ...]}."""
    attr = ATTRIBUTE_ALIASES.get(attr, attr)
    L = model.n_latent
    spread = float(direction.metadata.get("distance_std") or 0.0) or 0.3
    trained = direction.metadata.get("path_radius")   # a path direction was fitted for one radius
    if radii is not None:
        radii = list(radii)
    elif trained:
        radii = [round(k * float(trained), 3) for k in (0.6, 0.8, 1.0, 1.2)]
    else:
        radii = [round(k * spread, 3) for k in (5, 10, 15, 20, 30)]
    ends = sorted(set(slot_ends)) if slot_ends is not None else sorted({min(L, e) for e in (4, 6, 8, 10, 12, L)})
    tol = _tolerance(direction, attr)
    w = model.sample_w(seed + np.arange(n), 1.0)
    grid, best = [], None
    for hi in ends:
        for r in radii:
            s = edit_scores(model, w, direction, attr, r, steps, (0, hi))
            row = [int(hi), float(r), monotonic_fraction(s, tol), float((s[:, -1] - s[:, 0]).mean())]
            grid.append(row)
            if best is None or (row[2], row[3]) > (best[2], best[3]):
                best = row
    return {"attr": attr, "n": n, "slots": [0, best[0]], "radius": best[1], "monotonic": best[2],
            "rise": best[3], "grid": grid}


def store_edit_setting(ckpt, name: str, calib: dict) -> Direction:
    """Write the calibrated slots/radius into direction ``name``'s metadata in the cache file
    (``edit_slots`` [lo, hi) and ``edit_radius``; the reference radius stays as ``edit_radius_r0``)."""
    path = directions_path(ckpt)
    dirs = load_directions(path)
    d = dirs[name]
    md = d.metadata
    md.setdefault("edit_radius_r0", md.get("edit_radius"))
    md.update(edit_slots=list(calib["slots"]), edit_radius=float(calib["radius"]),
              calibration={"n": calib["n"], "monotonic": calib["monotonic"], "rise": calib["rise"],
                           "seed": CALIBRATION_SEED})
    save_directions(path, dirs)
    return d


# ------------------------------------------------------------------------------------------ clusters
def purity(clusters, labels) -> float:
    """Σ_clusters max_label |cluster ∩ label| / N (labels < 0 ignored)."""
    c, y = np.asarray(clusters), np.asarray(labels)
    m = y >= 0
    c, y = c[m], y[m]
    if not len(y):
        return float("nan")
    _, ci = np.unique(c, return_inverse=True)
    _, yi = np.unique(y, return_inverse=True)
    table = np.zeros((ci.max() + 1, yi.max() + 1), np.int64)
    np.add.at(table, (ci, yi), 1)
    return float(table.max(axis=1).sum() / len(y))


def cluster_scores(x: np.ndarray, label_sets: dict[str, np.ndarray], k: int = 8, seed: int = 0) -> dict:
    """K-means (k, n_init=10) on x (N, D); purity and NMI against each label set, plus the same for
    labels shuffled across samples (chance level)."""
    from sklearn.cluster import KMeans
    from sklearn.metrics import normalized_mutual_info_score

    if len(x) < k:
        raise ModiError(f"K-means with k={k} needs at least {k} samples, got {len(x)}")
    cl = KMeans(k, n_init=10, random_state=seed).fit_predict(np.asarray(x, dtype=np.float64))
    rng = np.random.default_rng(seed)
    out = {"k": k, "n": int(len(x)), "cluster_sizes": np.bincount(cl, minlength=k).tolist()}
    for name, y in label_sets.items():
        y = np.asarray(y)
        m = y >= 0
        shuffled = rng.permutation(y[m])
        out[name] = {"purity": purity(cl, y), "nmi": float(normalized_mutual_info_score(y[m], cl[m])),
                     "chance_purity": purity(cl[m], shuffled),
                     "chance_nmi": float(normalized_mutual_info_score(shuffled, cl[m])),
                     "majority": float(np.bincount(y[m]).max() / max(m.sum(), 1)), "n_labelled": int(m.sum())}
    return out


def encoder_invert(encoder_path, model, raw: np.ndarray):
    """Slot-averaged W+ (N, D) of real windows through ``modi.nn.encoder`` -> (w, None), or (None, why).

    Uses ``load_encoder(path, model)`` and ``invert(model, raw, encoder)`` (un-normalised windows
    (N, E, 4, T) -> W+ (N, L, D)) when the module provides them; the encoder's own errors (a missing
    file, another generator) propagate as CheckpointError.
    """
    try:
        from modi.nn import encoder as enc
    except ImportError as exc:
        return None, f"modi.nn.encoder is not importable ({exc})"
    if not (callable(getattr(enc, "invert", None)) and callable(getattr(enc, "load_encoder", None))):
        return None, "modi.nn.encoder exposes no invert/load_encoder functions"
    encoder = enc.load_encoder(encoder_path, model)
    w = torch.as_tensor(enc.invert(model, torch.as_tensor(raw), encoder)).detach().cpu().double().numpy()
    return (w.mean(axis=1) if w.ndim == 3 else w.reshape(len(w), -1)), None
