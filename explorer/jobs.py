"""The worker's jobs: load a checkpoint (and the directions beside it), synthesise motions, build
the latent map, export BVH, import a BVH (encode it into W+), response curves of edit directions,
fit directions for a checkpoint that has none.

``Session`` owns the Model (only worker threads touch it) and the embedding server process.
``make_worker(session)`` wires the jobs into a ``Worker``: lanes ``fast`` (load, motion, export),
``slow`` (map), ``import``, ``edit`` (curves) and ``directions``, so a slow inversion or direction
fit never holds up a motion.

Map pipeline (``map`` job): disk cache hit -> done (≤ 1 s).  Otherwise sample N latents (seeds
0..N−1, W = map(z(seed)), untruncated), post a PCA view at once (numpy, no sklearn import), post
it again with K-means clusters, then run the chosen embedding in the embedding server (progress is
forwarded) and cache the result keyed by checkpoint hash + (N, method, k, space).  Then synthesise
the N motions in batches and measure them (predicted action, classifier features, attribute
scores: ``MapMotion``, cached beside the map as ``map-motion-n<N>-<digest>.npz``) for the map's
colourings; a map of the motions' classifier features or attribute scores needs them first.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from modi import CheckpointError, MapData, ModiError, asset_dir, load_cached_map, map_cache_key, save_cached_map

from .latents import compute_motion
from .requests import (
    CurveRequest,
    CurveResult,
    DirectionSet,
    DirectionsRequest,
    ExportRequest,
    ExtendRequest,
    ExtendResult,
    ImportRequest,
    ImportResult,
    LoadRequest,
    MapRequest,
    MapResult,
    ModelInfo,
    MotionRequest,
    MotionResult,
    PinJobResult,
    PinRequest,
    PreviewRequest,
    PreviewResult,
    expect,
)
from .worker import Worker, cancelled_marker


def rest_pose(model) -> np.ndarray:
    """(J, 3) metres: the first frame of the average motion (W = w̄), root over the origin.

    A fixed per-checkpoint reference for bone sizes and the mannequin, so the picture never
    depends on what was shown before (zero rotations are not a standing pose on every skeleton)."""
    import torch

    j = model.synthesize(torch.as_tensor(model.w_avg).reshape(1, -1)).joints[0, 0].astype(np.float32)
    j[:, [0, 2]] -= j[0, [0, 2]]
    return j


def cache_dirs(ckpt_path: str | None) -> list[Path]:
    """Where map caches are read (in order): assets/ for a checkpoint inside assets/, then
    $MODI_EXPLORER_CACHE or ~/.cache/modi-explorer. New caches go to the last (``write_dirs``)."""
    user = Path(os.environ.get("MODI_EXPLORER_CACHE") or Path.home() / ".cache" / "modi-explorer")
    dirs = []
    shipped = asset_dir()
    if ckpt_path and Path(ckpt_path).resolve().parent == shipped.resolve():
        dirs.append(shipped)
    return dirs + [user]


def write_dirs(dirs: list[Path], shipped: bool = False) -> list[Path]:
    """Where a new cache may go: the user's cache, and assets/ only when ``shipped`` (what
    ``explorer.build_cache`` asks for), so a session never writes into the installed package."""
    return dirs if shipped else [d for d in dirs if d.resolve() != asset_dir().resolve()]


def writable_cache_dir(dirs: list[Path]) -> Path:
    for d in dirs:
        try:
            d.mkdir(parents=True, exist_ok=True)
            if os.access(d, os.W_OK):
                return d
        except OSError:
            continue
    raise ModiError(f"no writable map cache directory among {', '.join(map(str, dirs))}")


def quick_pca(w: np.ndarray, margin: float = 0.05) -> np.ndarray:
    """(N, D) -> (N, 2) in [margin, 1 − margin]² via the top-2 eigenvectors of the covariance."""
    x = np.asarray(w, np.float64)
    x = x - x.mean(0)
    _, vecs = np.linalg.eigh(x.T @ x)
    xy = x @ vecs[:, ::-1][:, :2]
    lo, hi = xy.min(0), xy.max(0)
    span = float((hi - lo).max())
    if not span > 0:
        return np.full((len(x), 2), 0.5, np.float32)
    return (0.5 + (xy - 0.5 * (lo + hi)) / span * (1 - 2 * margin)).astype(np.float32)


# ----------------------------------------------------------------------------- map: what the samples' motions do
_MOTION_VERSION = 1
_CLASSIFIERS: dict = {}  # (path, mtime, size) -> (classifier, file digest); one entry
_MOTION_PARTIAL: dict = {}  # motion key -> batches done before a newer request cancelled the job (resumed)


def map_classifier(path: str, names) -> tuple[object | None, str, str]:
    """(classifier, '', file digest) for a skeleton with joint ``names``, or (None, why, '') when the
    file ('' = the shipped one) is missing, unreadable or trained on another skeleton."""
    import hashlib

    from modi import load_classifier

    p = Path(path) if path else asset_dir() / "classifier.safetensors"
    try:
        st = p.stat()
    except OSError:
        return None, f"no classifier file {p}", ""
    key = (str(p.resolve()), st.st_mtime_ns, st.st_size)
    if key not in _CLASSIFIERS:
        try:
            clf = load_classifier(p)
        except ModiError as exc:
            return None, str(exc), ""
        _CLASSIFIERS.clear()
        _CLASSIFIERS[key] = (clf, hashlib.sha256(p.read_bytes()).hexdigest()[:16])
    clf, digest = _CLASSIFIERS[key]
    want = clf.meta.get("input", {}).get("joints")
    if clf.cfg.n_joints != len(names) or (want is not None and list(want) != list(names)):
        return None, (f"no classifier for this skeleton ({p.name} was trained on {clf.cfg.n_joints} joints, "
                      f"the model has {len(names)}" + ("" if clf.cfg.n_joints != len(names) else " named differently")
                      + ")"), ""
    return clf, "", digest


def motion_cache_key(ckpt_hash: str, n: int, classifier: str) -> str:
    """'motion-n<n>-<digest>': the map's motions for a checkpoint, N and classifier digest (the map's
    seeds 0..N−1, ψ = 1; independent of the embedding method, k and space)."""
    import hashlib

    spec = f"m{_MOTION_VERSION}|{ckpt_hash}|{int(n)}|0|1.0|{classifier}"
    return f"motion-n{int(n)}-{hashlib.sha256(spec.encode()).hexdigest()[:16]}"


def save_map_motion(cache_dir, key: str, mm) -> Path:
    """<cache_dir>/map-<key>.npz, atomically (features as float16: 2 MB for 4,096 samples)."""
    from modi import atomic_path

    path = Path(cache_dir) / f"map-{key}.npz"
    arrays = {f"score_{a}": np.asarray(v, np.float32) for a, v in mm.scores.items()}
    if mm.pred is not None:
        arrays["pred"] = np.asarray(mm.pred, np.int32)
    if mm.features is not None:
        arrays["features"] = np.asarray(mm.features, np.float16)
    meta = {"ckpt_hash": mm.ckpt_hash, "n": mm.n, "actions": list(mm.actions), "note": mm.note,
            "classifier": mm.classifier, "seconds": mm.seconds, "key": key, "version": _MOTION_VERSION}
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, meta=np.array(json.dumps(meta)), **arrays)
    return path


def load_map_motion(cache_dir, key: str):
    """The cached MapMotion for key, or None when absent, unreadable or stale."""
    from .map_colours import MapMotion

    path = Path(cache_dir) / f"map-{key}.npz"
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if meta.get("key") != key or meta.get("version") != _MOTION_VERSION:
                return None
            feats = z["features"].astype(np.float32) if "features" in z.files else None
            return MapMotion(meta["ckpt_hash"], int(meta["n"]), list(meta["actions"]),
                             z["pred"].astype(np.int32) if "pred" in z.files else None, feats,
                             {f[6:]: z[f].astype(np.float32) for f in z.files if f.startswith("score_")},
                             meta["note"], meta["classifier"], float(meta["seconds"]))
    except Exception as e:  # noqa: BLE001 - corrupt zip, missing member: a cache miss
        import logging

        logging.getLogger(__name__).warning("ignoring unreadable map motion cache %s: %s", path, e)
        return None


def compute_map_motion(model, n: int, clf, note: str, digest: str, key: str, ctx):
    """Synthesise the map's N motions in batches and measure each (predicted action, classifier
    features, every attribute score) -> MapMotion; None when a newer request cancelled the job (the
    batches done are kept, and the next request for the same key goes on from there)."""
    from modi import ATTRIBUTES, JointRoles, score_attributes

    from . import params as P
    from .map_colours import MapMotion

    batch = P.MAP_MOTION_BATCH.default
    parts = _MOTION_PARTIAL.pop(key, [])
    _MOTION_PARTIAL.clear()
    try:
        roles = JointRoles.from_names(list(model.skeleton.names))
    except ModiError as exc:
        roles, note = None, "; ".join(x for x in (note, f"no attribute scores: {exc}") if x)
    what = "synthesised and classified" if clf is not None else "synthesised"
    for start in range(len(parts) * batch, n, batch):
        if ctx.cancelled():
            _MOTION_PARTIAL[key] = parts
            return None
        ctx.progress(start / n, f"motions of the map: {start}/{n} {what}")
        t = time.perf_counter()
        mb = model.synthesize(model.sample_w(list(range(start, min(start + batch, n))), 1.0), fast=True)
        part = {"scores": {}}
        if clf is not None:
            f, lg = clf.embed(mb.joints)
            part["features"], part["pred"] = f.astype(np.float32), lg.argmax(1).astype(np.int32)
        for a in ATTRIBUTES if roles is not None else ():
            try:
                part["scores"][a] = score_attributes(a, mb.joints, roles, mb.contacts).astype(np.float32)
            except ModiError:
                pass  # a joint role this skeleton lacks
        part["seconds"] = time.perf_counter() - t
        parts.append(part)
    ctx.progress(1.0, f"motions of the map: {n}/{n} {what}")
    names = [a for a in ATTRIBUTES if parts and all(a in p["scores"] for p in parts)]
    cat = np.concatenate
    return MapMotion(model.hash, n, list(clf.labels) if clf is not None else [],
                     cat([p["pred"] for p in parts]) if clf is not None else None,
                     cat([p["features"] for p in parts]) if clf is not None else None,
                     {a: cat([p["scores"][a] for p in parts]) for a in names}, note, digest,
                     sum(p["seconds"] for p in parts))


def space_nmi(map_data, motion, k: int, spaces=None) -> dict:
    """space -> NMI of its K-means (k) clusters with the predicted actions ({} without them); the
    map's own space uses its labels, the others are clustered here (about a second each)."""
    from threadpoolctl import threadpool_limits

    from modi import cluster_latents

    from .map_colours import SPACES, nmi

    if motion is None or not motion.has_actions or motion.n != len(map_data.w):
        return {}
    out = {map_data.space: nmi(map_data.labels, motion.pred)}
    for sp in spaces if spaces is not None else SPACES:
        x = map_data.w if sp == "w" else motion.space(sp)
        if sp not in out and x is not None:
            with threadpool_limits(1):
                out[sp] = nmi(cluster_latents(x, k), motion.pred)
    return out


class EmbedServer:
    """The ``explorer.embedder --serve`` child process (started early so it warms up in time)."""

    def __init__(self):
        self.proc = None
        self.ready = False
        self._lock = threading.Lock()
        self._n = 0

    def start(self) -> None:
        with self._lock:
            if self.proc is None or self.proc.poll() is not None:
                env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", NUMBA_NUM_THREADS="1")
                self.proc = subprocess.Popen([sys.executable, "-m", "explorer.embedder", "--serve"],
                                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                             bufsize=1, env=env)
                self.ready = False

    def run(self, w: np.ndarray, method: str, ctx) -> np.ndarray | None:
        """Coordinates (N, 2), or None when a newer request cancelled this one."""
        self.start()
        self._n += 1
        with tempfile.TemporaryDirectory(prefix="modi-embed-") as tmp:
            src, dst = os.path.join(tmp, "w.npy"), os.path.join(tmp, "xy.npy")
            np.save(src, np.asarray(w, np.float32))
            req = {"id": self._n, "in": src, "out": dst, "method": method, "seed": 0}
            proc = self.proc
            proc.stdin.write(json.dumps(req) + "\n")
            proc.stdin.flush()
            lines: list = []
            reader = threading.Thread(target=self._read, args=(proc, lines), daemon=True)
            reader.start()
            t0 = time.perf_counter()
            while True:
                while lines:
                    msg = lines.pop(0)
                    if msg is None:
                        raise ModiError(f"{method}: the embedding process exited (code {proc.poll()})")
                    if msg.get("ready"):
                        self.ready = True
                    elif msg.get("id") == self._n:
                        if "error" in msg:
                            raise ModiError(f"{method}: {msg['error']}")
                        if msg.get("done"):
                            reader.join(0.1)
                            return np.load(dst, allow_pickle=False)
                        ctx.progress(0.3 + 0.7 * float(msg.get("p", 0)), msg.get("msg", method))
                if not self.ready:
                    ctx.progress(0.3, f"{method}: warming up the embedding process "
                                      f"({time.perf_counter() - t0:.0f} s)")
                if ctx.cancelled():
                    self.stop()  # the only way to interrupt UMAP; restarted for the next request
                    return None
                time.sleep(0.05)

    def _read(self, proc, lines: list) -> None:
        for line in proc.stdout:
            try:
                msg = json.loads(line)
            except json.JSONDecodeError:
                continue
            lines.append(msg)
            if msg.get("done") or "error" in msg:
                return
        lines.append(None)

    def stop(self) -> None:
        with self._lock:
            if self.proc is not None and self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait(5)
            self.proc = None
            self.ready = False


class Session:
    """Model + last motion + embedding server, shared by the worker's jobs."""

    def __init__(self, model=None, embed_server: bool = True, write_shipped_cache: bool = False):
        from .imports import ClipCache, EncoderCache

        self.model = model
        self.last_motion: MotionResult | None = None
        self.embedder = EmbedServer() if embed_server else None
        self._lock = threading.Lock()
        self.directions: DirectionSet | None = None  # of the loaded model
        self.clips = ClipCache()
        self.encoders = EncoderCache()
        self.pin_pace = None  # explorer.pin_jobs.RefitPace, made by the first pin job
        self.write_shipped_cache = write_shipped_cache  # maps of a checkpoint in assets/ go there

    def require_model(self):
        if self.model is None:
            raise CheckpointError("no checkpoint is loaded")
        return self.model

    # --- jobs -------------------------------------------------------------------------------
    def load(self, req: LoadRequest, ctx) -> ModelInfo:
        from modi import Model

        path = req.path
        ctx.progress(0.1, f"loading {Path(path).name}")
        model = Model.load(path)
        from .edits import find_directions

        dset, why = find_directions(model)
        self.model, self.last_motion, self.directions = model, None, dset
        ctx.tag = model.hash
        sk = model.skeleton
        return ModelInfo(str(path), model.hash, list(sk.names), np.asarray(sk.parents), tuple(sk.feet),
                         model.n_latent, model.latent_dim, model.meta.get("iteration"), rest_pose(model),
                         dset, why, np.asarray(sk.offsets, np.float64), float(sk.unit_to_metre))

    def _score_attrs(self) -> list:
        d = self.directions
        return sorted(set(d.attrs.values())) if d is not None else []

    def motion(self, req: MotionRequest, ctx) -> MotionResult:
        model = self.require_model()
        ctx.tag = model.hash
        res = compute_motion(model, req.spec, progress=ctx.progress, directions=self.directions,
                             original=lambda path, start: self.clips.original(model, path, start),
                             score_attrs=self._score_attrs())
        res.version = ctx.version
        self.last_motion = res
        return res

    def extend(self, req: ExtendRequest, ctx) -> ExtendResult:
        """Continuous playback: predict the frames after ``req.tail`` (modi.MotionStream)."""
        from modi import MotionStream

        from .imports import find_encoder

        model = self.require_model()
        ctx.tag = model.hash
        t0 = time.perf_counter()
        enc, _, note = find_encoder(model, self.encoders)
        if enc is None:
            raise ModiError(f"continuous playback needs an encoder: {note}")
        stream = MotionStream(model, enc, req.tail, anchor=req.anchor, target_speed=req.target_speed)
        new = stream.extend()
        batch = model.decode(new)
        joints = np.asarray(batch.joints, np.float32).copy()
        joints[..., 0] += np.asarray(req.root_xz, np.float32)[:, None, None, 0] * model.skeleton.unit_to_metre
        joints[..., 2] += np.asarray(req.root_xz, np.float32)[:, None, None, 1] * model.skeleton.unit_to_metre
        contacts, feet = np.asarray(batch.contacts, np.float32), None
        if req.feet is not None:  # clean feet: the planting goes on from where the shown frames left it
            from modi import plant_feet

            joints, feet = plant_feet(joints, contacts, model.skeleton, state=req.feet)
        return ExtendResult(req.spec, int(req.start), new.astype(np.float32), joints, contacts,
                            stream.target_speed, time.perf_counter() - t0, feet)

    def pin(self, req: PinRequest, ctx) -> PinJobResult:
        """Direct manipulation: refit the shown W+ to the joint pins (explorer.pin_jobs.run_pin); a
        request without pins warms the refit up and times it (``RefitPace``)."""
        from .pin_jobs import RefitPace, run_pin, warm_up

        model = self.require_model()
        ctx.tag = model.hash
        self.pin_pace = self.pin_pace or RefitPace()
        if not req.pins:  # the controller's warm-up after a load: no result
            warm_up(model, self.pin_pace)
            return cancelled_marker()
        return run_pin(model, req, self.directions, self.pin_pace)

    def preview(self, req: PreviewRequest, ctx) -> PreviewResult:
        """Synthesise the requested W / W+ as they are (no truncation, no foot clean-up): joints only."""
        import torch

        model = self.require_model()
        ctx.tag = model.hash
        t0 = time.perf_counter()
        ws = np.asarray(req.ws, np.float32)
        if ws.ndim not in (2, 3) or ws.shape[-1] != model.latent_dim or len(ws) != len(req.keys):
            raise ModiError(f"preview: expected (N, {model.latent_dim}) or (N, L, {model.latent_dim}) W for "
                            f"{len(req.keys)} keys, got {ws.shape}")
        joints = np.asarray(model.synthesize(torch.as_tensor(ws), fast=True).joints, np.float32)
        return PreviewResult(tuple(req.keys), joints[:, :int(req.n_frames)].copy(),
                             np.asarray(model.skeleton.parents), time.perf_counter() - t0)

    def import_clip(self, req: ImportRequest, ctx) -> ImportResult:
        """Read a BVH, cut the window, encode it (or with ``encode=False`` only read the clip's length)."""
        from .imports import encode_window, fit_errors

        model = self.require_model()
        ctx.tag = model.hash
        t0 = time.perf_counter()
        ctx.progress(0.02, f"reading {Path(req.path).name}")
        raw, info, start = self.clips.window(model, req.path, int(req.start))
        if not req.encode:
            return ImportResult(info, start, None, seconds=time.perf_counter() - t0)
        ctx.progress(0.1, "encoding into W+")
        w, method, file, note = encode_window(
            model, raw, req.method, self.encoders, req.encoder or None, int(req.steps),
            progress=lambda f, m: ctx.progress(0.1 + 0.9 * f, m), cancelled=ctx.cancelled)
        if w is None:
            return cancelled_marker()
        seconds = time.perf_counter() - t0
        self.clips.original(model, req.path, start)  # warm: the motion job shows it next
        return ImportResult(info, start, w, method, file, note, seconds, fit_errors(model, raw, w))

    def curve(self, req: CurveRequest, ctx) -> CurveResult:
        """Response curve of one direction around the shown motion (see explorer.edits)."""
        from .edits import response_curve, slot_range
        from .latents import plan

        model = self.require_model()
        ctx.tag = model.hash
        dset = self.directions
        if dset is None:
            raise ModiError("no directions are loaded")
        name, spec = req.name, req.spec
        w_plus, *_ = plan(model, spec, dset)  # the shown main W+, this direction's own step removed
        lo, hi = slot_range(spec["edit"].get("slots"), model.n_latent)
        out = response_curve(model, dset, name, w_plus[0], lo, hi, float(req.radius or dset.radius[name]),
                             int(req.steps), bool(spec.get("clean_feet")), ctx.progress)
        return replace(out, key=req.key)

    def fit_directions(self, req: DirectionsRequest, ctx) -> DirectionSet:
        from .edits import compute_directions

        model = self.require_model()
        ctx.tag = model.hash
        dset = compute_directions(model, int(req.n), progress=ctx.progress, cancelled=ctx.cancelled)
        if dset is None:
            return cancelled_marker()
        self.directions = dset
        return dset

    def build_map(self, req: MapRequest, ctx) -> MapResult:
        """The map of ``req.space`` (W, classifier features or attribute scores) and what its samples'
        motions do (``MapMotion``: predicted actions, features, attribute scores), both cached on disk.
        A map of W is posted before its motions are synthesised; a map of the motions needs them
        first (the shown map stays meanwhile).  The result carries the NMI of each space's clusters."""
        model = self.require_model()
        ctx.tag = model.hash
        n, method, k, space = int(req.n), req.method, int(req.k), req.space
        dirs = cache_dirs(model.path)
        clf, note, digest = map_classifier(req.classifier, model.skeleton.names)
        mkey = motion_cache_key(model.hash, n, digest)
        key = map_cache_key(model.hash, n, 0, method, k, 1.0, space=space, extra=digest if space == "classifier" else "")
        motion = next((m for m in (load_map_motion(d, mkey) for d in dirs) if m is not None), None)
        data, where = None, ""
        for d in dirs:
            data = load_cached_map(d, key)
            if data is not None:
                where = str(d)
                break
        from_cache = data is not None
        if data is None and space != "w" and motion is None:  # the old map stays while the motions are made
            motion = self._map_motion(model, n, clf, note, digest, mkey, dirs, ctx)
            if motion is None:
                return cancelled_marker()
        if data is None:
            data = self._embed_map(model, n, method, k, space, motion, ctx)
            if data is None:
                return cancelled_marker()
            where = str(writable_cache_dir(write_dirs(dirs, self.write_shipped_cache)))
            save_cached_map(where, key, data)
        if motion is None:
            ctx.post(MapResult(data, "final", True, from_cache, where, motion_pending=True), "map")  # usable now
            motion = self._map_motion(model, n, clf, note, digest, mkey, dirs, ctx)
            if motion is None:
                return cancelled_marker()
        done = {"stage": "final", "clustered": True, "from_cache": from_cache, "cache_path": where, "motion": motion}
        ctx.post(MapResult(data, nmi=space_nmi(data, motion, k, ()), **done), "map")  # the others' NMI: seconds
        return MapResult(data, nmi=space_nmi(data, motion, k), **done)

    def _map_motion(self, model, n, clf, note, digest, mkey, dirs, ctx):
        """compute_map_motion, then cache it (None when cancelled)."""
        motion = compute_map_motion(model, n, clf, note, digest, mkey, ctx)
        if motion is not None:
            save_map_motion(writable_cache_dir(write_dirs(dirs, self.write_shipped_cache)), mkey, motion)
        return motion

    def _embed_map(self, model, n: int, method: str, k: int, space: str, motion, ctx) -> MapData | None:
        """Sample the N latents, post a PCA view of the space at once, then with K-means clusters, then
        run the chosen embedding in the embedding server (None when cancelled)."""
        ctx.progress(0.02, f"sampling {n} latents")
        seeds = np.arange(n, dtype=np.int64)
        w = model.map(model.z(seeds.tolist())).cpu().numpy().astype(np.float32)
        x = w if space == "w" else motion.space(space)
        if x is None:
            raise ModiError(f"no map of {space}: {motion.note or 'the motions have no ' + space}")
        pca = MapData(w, seeds, quick_pca(x), np.zeros(n, np.int32), "pca", k, space)
        ctx.post(MapResult(pca, "pca", False, motion=motion), "pca")
        if ctx.cancelled():
            return None
        if self.embedder is not None and method != "pca":
            self.embedder.start()  # it warms up (numba) while we cluster
        ctx.progress(0.2, f"k-means, k={k}")
        from threadpoolctl import threadpool_limits

        from modi import cluster_latents
        with threadpool_limits(1):
            labels = cluster_latents(x, k)
        pca = MapData(w, seeds, pca.coords, labels, "pca", k, space)
        if method == "pca":
            return pca
        ctx.post(MapResult(pca, "clusters", True, motion=motion), "clusters")
        if ctx.cancelled():
            return None
        if self.embedder is None:
            from modi import embed_latents
            coords = embed_latents(x, method, progress=lambda f, m: ctx.progress(0.3 + 0.7 * f, m))
        else:
            coords = self.embedder.run(x, method, ctx)
            if coords is None:
                return None
        return MapData(w, seeds, coords, labels, method, k, space)

    def export_bvh(self, req: ExportRequest, ctx) -> str:
        from modi import clean_feet, clip_to_bvh, write_bvh

        model = self.require_model()
        batch = req.batch if req.batch is not None else getattr(self.last_motion, "batch", None)
        if req.raw is not None:  # endless playback: the whole continued motion, not its first window
            batch = model.decode(req.raw)
        if batch is None:
            raise ModiError("nothing to export yet (no motion has been generated)")
        i = int(req.index)
        if not 0 <= i < len(batch):
            raise ModiError(f"export: agent {i} does not exist (0..{len(batch) - 1})")
        path = Path(req.path)
        if path.suffix.lower() != ".bvh":
            raise ModiError(f"{path}: BVH export needs a .bvh file name")
        path.parent.mkdir(parents=True, exist_ok=True)
        clip = model.clip(batch, i)
        if req.clean_feet:
            clip = clean_feet(clip, model.skeleton)
        write_bvh(path, clip_to_bvh(clip, model.skeleton))
        return str(path)

    def close(self) -> None:
        if self.embedder is not None:
            self.embedder.stop()


# kind -> (lane, the Session method that runs it)
JOBS = {"load": ("fast", "load"), "motion": ("fast", "motion"), "export": ("fast", "export_bvh"),
        "map": ("slow", "build_map"), "import": ("import", "import_clip"), "curve": ("edit", "curve"),
        "directions": ("directions", "fit_directions"), "extend": ("stream", "extend"),
        "preview": ("preview", "preview"), "pin": ("pin", "pin")}


def session_jobs(session: Session) -> dict:
    """kind -> (lane, fn(request, ctx)): every job of the explorer, each checking its request type."""
    return {kind: (lane, typed_job(kind, getattr(session, name))) for kind, (lane, name) in JOBS.items()}


def make_worker(session: Session | None = None, rest: dict | None = None) -> Worker:
    """The explorer's worker (threads of this process); rest e.g. {"motion": 0.6} paces back-to-back
    motions (see Worker); response curves are always paced (1.0) so a slider drag never hands the
    CPU to them.  Each job takes its typed request (explorer.requests); any other payload is an
    error result naming both.  The window runs the same jobs in a child process instead:
    ``explorer.process_worker.ProcessWorker(rest=worker_rest(rest))``."""
    return Worker(session_jobs(session or Session()), rest=worker_rest(rest))


def worker_rest(rest: dict | None = None) -> dict:
    return {"curve": 1.0, **(rest or {})}


def typed_job(kind: str, fn):
    """fn(request, ctx) that first checks the request is job ``kind``'s type (requests.expect)."""
    return lambda payload, ctx: fn(expect(kind, payload), ctx)
