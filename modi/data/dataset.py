"""``modi data prepare``: BVH folders, files and archives -> one windowed dataset file.

The output is a single uncompressed ``.npz`` holding raw (un-normalised) windows of both splits,
the skeleton, normalisation statistics fitted on the train split, clip names and the sidecar
labels (for evaluation only; the generator never sees them).
"""
from __future__ import annotations

import hashlib
import json
import math
import multiprocessing as mp
import os
import re
import tarfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np
from tqdm import tqdm

from modi.errors import DataError, ModiError
from modi.io.atomic import atomic_path
from modi.io.bvh import read_bvh_bytes
from modi.motion.normalization import Normalizer
from modi.motion.representation import bvh_to_clip, clip_to_representation, rebase_window, windows
from modi.motion.skeleton import Skeleton

WINDOW = 64
STRIDE = 32
TEST_FRACTION = 0.2


@dataclass
class Item:
    """One BVH payload from a source: its clip name, bytes and (maybe) sidecar label."""

    name: str
    source: str
    payload: bytes


def _is_archive(p: Path) -> str | None:
    s = p.name.lower()
    if s.endswith(".zip"):
        return "zip"
    if re.search(r"\.tar(\.[a-z0-9]+)?$", s) or s.endswith((".tgz", ".txz", ".tbz2")):
        return "tar"
    return None


def iter_sources(sources: list[str], labels: dict, label_names: dict) -> Iterator[Item]:
    """Yield BVH items from folders, files and archives; fills ``labels`` (clip -> dict) and
    ``label_names`` (prefix -> content label list) from sidecar JSON and cfg files as met."""
    for src in sources:
        p = Path(src)
        if not p.exists():
            raise DataError(f"{src}: no such file or folder")
        kind = _is_archive(p) if p.is_file() else None
        if p.is_dir():
            for f in sorted(p.rglob("*")):
                if f.suffix.lower() == ".json" and f.is_file():
                    _note_label(f.stem, f.read_bytes(), labels)
                elif f.name == "content_label.txt":
                    label_names[str(f.parent.parent)] = f.read_text(errors="replace").split()
            for f in sorted(p.rglob("*.bvh")):
                yield Item(f.stem, str(f), f.read_bytes())
        elif kind == "zip":
            with zipfile.ZipFile(p) as zf:
                for info in zf.infolist():
                    yield from _archive_member(info.filename, lambda i=info: zf.read(i), str(p), labels, label_names)
        elif kind == "tar":
            with tarfile.open(p, mode="r:*") as tf:
                for m in tf:
                    if m.isfile():
                        yield from _archive_member(m.name, lambda m=m: tf.extractfile(m).read(), str(p), labels,
                                                   label_names)
        elif p.suffix.lower() == ".bvh":
            side = p.with_suffix(".json")
            if side.exists():
                _note_label(p.stem, side.read_bytes(), labels)
            yield Item(p.stem, str(p), p.read_bytes())
        else:
            raise DataError(f"{src}: not a folder, .bvh file, .zip or .tar.* archive")


def _archive_member(name: str, read, archive: str, labels: dict, label_names: dict) -> Iterator[Item]:
    base = name.rsplit("/", 1)[-1]
    low = base.lower()
    if low.endswith(".bvh"):
        yield Item(base[:-4], f"{archive}:{name}", read())
    elif low.endswith(".json"):
        _note_label(base[:-5], read(), labels)
    elif base == "content_label.txt":
        label_names[f"{archive}:{name.rsplit('/', 2)[0]}"] = read().decode("utf-8", "replace").split()


def _note_label(stem: str, raw: bytes, labels: dict) -> None:
    try:
        d = json.loads(raw)
        labels[stem] = {"content": int(d["content"]), "style": int(d.get("style", -1))}
    except (ValueError, KeyError, TypeError):
        pass  # a sidecar we cannot read only costs the label


def is_test_clip(name: str) -> bool:
    """Deterministic 80/20 split by clip name (independent of file order and sources)."""
    h = int(hashlib.sha1(name.encode()).hexdigest()[:8], 16)
    return h / 0xFFFFFFFF < TEST_FRACTION


_SKELETON: Skeleton | None = None


def _init_worker(skel: dict) -> None:
    global _SKELETON
    import torch

    torch.set_num_threads(1)
    _SKELETON = Skeleton.from_dict(skel)


def convert_item(item: Item, skeleton: Skeleton | None = None):
    """Item -> (name, windows (N, E, 4, 64) float32, n_frames) or (name, None, error message)."""
    skeleton = skeleton or _SKELETON
    try:
        data = read_bvh_bytes(item.payload, item.source)
        clip = bvh_to_clip(data, skeleton)
        rep = clip_to_representation(clip)
        win = rebase_window(windows(rep, WINDOW, STRIDE), skeleton.num_joints)
        return item.name, win, clip.num_frames
    except ModiError as exc:
        return item.name, None, str(exc)
    except Exception as exc:  # a bad file must never stop the run
        return item.name, None, f"{item.source}: {type(exc).__name__}: {exc}"


@dataclass
class PrepareSummary:
    clips: dict = field(default_factory=lambda: {"train": 0, "test": 0})
    frames: dict = field(default_factory=lambda: {"train": 0, "test": 0})
    windows: dict = field(default_factory=lambda: {"train": 0, "test": 0})
    skipped: list = field(default_factory=list)

    def lines(self) -> list[str]:
        out = [f"{split:5s}: {self.clips[split]} clips, {self.frames[split]} frames, {self.windows[split]} windows"
               for split in ("train", "test")]
        out.append(f"skipped: {len(self.skipped)} files")
        out += [f"  {name}: {why}" for name, why in self.skipped[:50]]
        if len(self.skipped) > 50:
            out.append(f"  ... and {len(self.skipped) - 50} more")
        return out


def prepare_dataset(sources: list[str], out: str, workers: int | None = None, progress: bool = True,
            skeleton: Skeleton | None = None) -> PrepareSummary:
    """Read every BVH in ``sources``, window it and write the dataset file ``out`` atomically."""
    labels: dict = {}
    label_names: dict = {}
    items = iter_sources(sources, labels, label_names)
    summary = PrepareSummary()
    parts: dict[str, list] = {"train": [], "test": []}
    clip_names: list[str] = []
    clip_of: dict[str, list] = {"train": [], "test": []}
    first: list[Item] = []
    if skeleton is None:  # the first readable file defines the skeleton
        for item in items:
            first.append(item)
            try:
                skeleton = Skeleton.from_bvh(read_bvh_bytes(item.payload, item.source))
                break
            except ModiError as exc:
                summary.skipped.append((item.name, str(exc)))
                first.pop()
        if skeleton is None:
            raise DataError(f"no readable BVH file in {', '.join(sources)}")

    def all_items():
        yield from first
        yield from items

    workers = workers or min(2, os.cpu_count() or 1)
    bar = tqdm(desc="preparing", unit="clip", disable=not progress)
    if workers > 1:
        ctx = mp.get_context("fork") if hasattr(os, "fork") else mp.get_context()
        pool = ctx.Pool(workers, initializer=_init_worker, initargs=(skeleton.to_dict(),))
        results = pool.imap(convert_item, all_items(), chunksize=4)
    else:
        _init_worker(skeleton.to_dict())
        pool, results = None, map(convert_item, all_items())
    try:
        for name, win, info in results:
            bar.update(1)
            if win is None:
                summary.skipped.append((name, info))
                continue
            if len(win) == 0:
                summary.skipped.append((name, f"only {info} frames (< {WINDOW}) after resampling to 30 fps"))
                continue
            split = "test" if is_test_clip(name) else "train"
            idx = len(clip_names)
            clip_names.append(name)
            parts[split].append(win)
            clip_of[split].append(np.full(len(win), idx, np.int32))
            summary.clips[split] += 1
            summary.frames[split] += int(info)
            summary.windows[split] += len(win)
    finally:
        bar.close()
        if pool is not None:
            pool.close()
            pool.join()
    if not parts["train"]:
        raise DataError("no training windows: every clip was skipped or too short")
    e = skeleton.num_joints + 3
    arrays = {
        split: (np.concatenate(parts[split]) if parts[split] else np.zeros((0, e, 4, WINDOW), np.float32))
        for split in ("train", "test")
    }
    norm = Normalizer.fit(arrays["train"], skeleton.num_joints)
    content_names, content = _content_labels(clip_names, labels, label_names)
    meta = {
        "skeleton": skeleton.to_dict(), "normalizer": norm.to_dict(), "window": WINDOW, "stride": STRIDE,
        "fps": 30.0, "content_names": content_names, "sources": [str(s) for s in sources],
        "summary": {k: getattr(summary, k) for k in ("clips", "frames", "windows")},
    }
    save_npz_atomic(out, {
        "train": arrays["train"], "test": arrays["test"],
        "train_clip": _cat(clip_of["train"]), "test_clip": _cat(clip_of["test"]),
        "clip_names": np.array(clip_names), "clip_content": content,
        "clip_style": np.array([labels.get(n, {}).get("style", -1) for n in clip_names], np.int32),
        "meta": np.array(json.dumps(meta)),
    })
    return summary


def _cat(lst):
    return np.concatenate(lst) if lst else np.zeros(0, np.int32)


def _content_labels(clip_names, labels, label_names):
    """Map per-dataset content indices to one global vocabulary of names (prefix 'dataset-N_' dropped)."""
    vocab: list[str] = []
    out = np.full(len(clip_names), -1, np.int32)
    for i, name in enumerate(clip_names):
        lab = labels.get(name)
        if lab is None:
            continue
        prefix = name.split("_", 1)[0]
        names = next((v for k, v in label_names.items() if prefix and prefix in k), None)
        c = lab["content"]
        text = names[c] if names and 0 <= c < len(names) else f"{prefix}:{c}"
        text = re.sub(r"^dataset-\d+_", "", text)
        if text not in vocab:
            vocab.append(text)
        out[i] = vocab.index(text)
    return vocab, out


def save_npz_atomic(path, arrays: dict) -> None:
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **arrays)


@dataclass
class Dataset:
    """A prepared dataset: raw windows (N, E, 4, 64) per split plus skeleton and statistics."""

    train: np.ndarray
    test: np.ndarray
    skeleton: Skeleton
    normalizer: Normalizer
    meta: dict
    train_clip: np.ndarray
    test_clip: np.ndarray
    clip_names: np.ndarray
    clip_content: np.ndarray
    clip_style: np.ndarray

    @property
    def content_names(self) -> list[str]:
        return list(self.meta.get("content_names", []))

    def labels(self, split: str) -> np.ndarray:
        clips = self.train_clip if split == "train" else self.test_clip
        return self.clip_content[clips] if len(clips) else np.zeros(0, np.int32)


_ARRAYS = ("train", "test", "train_clip", "test_clip", "clip_names", "clip_content", "clip_style", "meta")


def _oversized_member(path) -> str | None:
    """The first array whose .npy header claims more bytes than its zip member holds (read before
    numpy allocates an array of the claimed shape), or None."""
    with zipfile.ZipFile(path) as zf:
        for info in zf.infolist():
            with zf.open(info) as fh:
                version = np.lib.format.read_magic(fh)
                if version not in ((1, 0), (2, 0)):
                    continue  # numpy reports it
                read = np.lib.format.read_array_header_1_0 if version == (1, 0) else \
                    np.lib.format.read_array_header_2_0
                shape, _, dtype = read(fh)
                need = math.prod(shape) * dtype.itemsize
                if need > info.file_size - fh.tell():
                    return f"array {info.filename!r} claims {need} bytes, the file holds {info.file_size - fh.tell()}"
    return None


def _layout_problem(arrays: dict, skeleton: Skeleton, normalizer: Normalizer) -> str | None:
    """What is inconsistent between the arrays, skeleton and statistics of a dataset file, or None."""
    e = skeleton.num_joints + 3
    train, test = arrays["train"], arrays["test"]
    for split, win in (("train", train), ("test", test)):
        if win.ndim != 4 or win.shape[1:3] != (e, 4) or win.shape[3] != train.shape[-1] \
                or not np.issubdtype(win.dtype, np.floating):
            return f"{split} windows must be float (N, {e}, 4, T), got {win.dtype} {win.shape}"
    names = arrays["clip_names"]
    if names.ndim != 1 or names.dtype.kind not in "US":
        return f"clip_names must be a list of names, got {names.dtype} {names.shape}"
    for key in ("clip_content", "clip_style"):
        if arrays[key].shape != names.shape or not np.issubdtype(arrays[key].dtype, np.integer):
            return f"{key} must be {len(names)} integers, got {arrays[key].dtype} {arrays[key].shape}"
    for split, win in (("train", train), ("test", test)):
        clips = arrays[f"{split}_clip"]
        if clips.shape != (len(win),) or not np.issubdtype(clips.dtype, np.integer):
            return f"{split}_clip must be {len(win)} integers, got {clips.dtype} {clips.shape}"
        if len(clips) and not (0 <= clips.min() and clips.max() < len(names)):
            return f"{split}_clip indices outside 0..{len(names) - 1}"
    for name in ("mean", "std"):
        if getattr(normalizer, name).shape != (e, 4):
            return f"normalizer {name} has shape {getattr(normalizer, name).shape}, the skeleton needs ({e}, 4)"
    return None


def load_dataset(path) -> Dataset:
    """Load a file written by :func:`prepare_dataset` (raises DataError with the path on any problem)."""
    try:
        problem = _oversized_member(path)
        if problem:
            raise DataError(f"{path}: not a readable dataset file ({problem})")
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(str(arrays["meta"])) if "meta" in arrays else {}
    except FileNotFoundError:
        raise DataError(f"{path}: no such dataset file (create it with `modi data prepare`)") from None
    except DataError:
        raise
    except Exception as exc:  # numpy's zip/.npy parsing raises many types on a damaged file
        why = " ".join(str(exc).split())[:300]
        raise DataError(f"{path}: not a readable dataset file ({type(exc).__name__}: {why})") from exc
    missing = [k for k in _ARRAYS if k not in arrays]
    if missing:
        raise DataError(f"{path}: dataset file lacks {', '.join(missing)}")
    if not isinstance(meta, dict):
        raise DataError(f"{path}: dataset metadata is not a JSON object")
    parts = []
    for key, parse in (("skeleton", Skeleton.from_dict), ("normalizer", Normalizer.from_dict)):
        if key not in meta:
            raise DataError(f"{path}: dataset file lacks {key!r}")
        try:
            parts.append(parse(meta[key]))
        except (TypeError, ValueError, AttributeError, LookupError, ArithmeticError, ModiError) as exc:
            why = " ".join(str(exc).split())[:300]
            raise DataError(f"{path}: dataset metadata is malformed: {key}: {type(exc).__name__}: {why}") from exc
    skeleton, normalizer = parts
    problem = _layout_problem(arrays, skeleton, normalizer)
    if problem:
        raise DataError(f"{path}: dataset file is inconsistent: {problem}")
    return Dataset(arrays["train"], arrays["test"], skeleton, normalizer, meta, arrays["train_clip"],
                   arrays["test_clip"], arrays["clip_names"], arrays["clip_content"], arrays["clip_style"])
