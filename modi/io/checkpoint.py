"""Self-contained checkpoints: one safetensors file (no pickled code) whose header metadata holds
the config, skeleton, normalisation statistics and training state as JSON."""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from modi.errors import CheckpointError
from modi.io.atomic import atomic_path

FORMAT = "modi-checkpoint/1"


def save_checkpoint(path, tensors: dict[str, torch.Tensor], meta: dict) -> None:
    """Write atomically (temp file in the same folder + rename)."""
    flat = {k: v.detach().contiguous().cpu() for k, v in tensors.items()}
    with atomic_path(path) as tmp:
        save_file(flat, str(tmp), metadata={"format": FORMAT, "meta": json.dumps(meta)})


def load_checkpoint(path, device: str | torch.device = "cpu") -> tuple[dict[str, torch.Tensor], dict]:
    """-> (tensors, meta). Raises CheckpointError naming the file for anything unreadable."""
    meta = read_meta(path)
    try:
        tensors = load_file(str(path), device=str(device))
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{path}: not a readable checkpoint (truncated or not safetensors): {exc}") from exc
    return tensors, meta


def read_meta(path) -> dict:
    """A checkpoint's metadata (its header only; no tensor is read). CheckpointError as load_checkpoint."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        from safetensors import safe_open

        with safe_open(str(path), framework="pt") as fh:
            header = fh.metadata() or {}
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{path}: not a readable checkpoint (truncated or not safetensors): {exc}") from exc
    if header.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a MoDi checkpoint (format {header.get('format')!r})")
    if "meta" not in header:
        raise CheckpointError(f"{path}: checkpoint metadata is damaged: its header has no 'meta' entry")
    try:
        meta = json.loads(header["meta"])
    except (ValueError, RecursionError) as exc:
        raise CheckpointError(f"{path}: checkpoint metadata is damaged: {type(exc).__name__}: {exc}") from exc
    if not isinstance(meta, dict):
        raise CheckpointError(f"{path}: checkpoint metadata is damaged: a JSON {type(meta).__name__}, not an object")
    return meta


def show_value(v, limit: int = 40) -> str:
    """A value read from a file, for a one-line message: its repr, cut to ``limit`` characters."""
    text = repr(v)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _name(key: str) -> str:
    return key if key.isprintable() and len(key) <= 80 else show_value(key)


def weights_problem(own: dict[str, torch.Tensor], state: dict[str, torch.Tensor], prefix: str) -> str | None:
    """The first difference between a module's weights (its ``state_dict()``) and ``state`` read from a
    file: a wrong shape, a missing or unexpected name, an integer or bool tensor for a floating-point
    weight; or None."""
    wrong = [k for k in own if k in state and state[k].shape != own[k].shape]
    missing = [k for k in own if k not in state]
    extra = [k for k in state if k not in own]
    dtype = [k for k in own if k in state and own[k].is_floating_point() and not state[k].is_floating_point()]
    for keys, say in ((wrong, lambda k: f"{prefix}.{k} has shape {tuple(state[k].shape)}, expected "
                                        f"{tuple(own[k].shape)}"),
                      (missing, lambda k: f"{prefix}.{k} is missing"),
                      (extra, lambda k: f"unexpected {prefix}.{_name(k)}"),
                      (dtype, lambda k: f"{prefix}.{k} has dtype {str(state[k].dtype).replace('torch.', '')}, "
                                        "expected a floating-point type")):
        if keys:
            return say(keys[0]) + (f" (and {len(keys) - 1} more)" if len(keys) > 1 else "")
    return None


def nonfinite_tensor(tensors: dict[str, torch.Tensor]) -> str | None:
    """The name of the first of ``tensors`` holding NaN or an infinity, or None. A finite sum proves a
    tensor finite (NaN and Inf propagate through it) in one cheap pass; only a non-finite sum, which
    finite values can also reach by overflow, is checked element by element."""
    for k, t in tensors.items():
        if t.is_floating_point() and not bool(torch.isfinite(t.sum())) and not bool(torch.isfinite(t).all()):
            return k
    return None


def prefixed(state: dict[str, torch.Tensor], prefix: str) -> dict[str, torch.Tensor]:
    return {f"{prefix}.{k}": v for k, v in state.items()}


def unprefixed(tensors: dict[str, torch.Tensor], prefix: str) -> dict[str, torch.Tensor]:
    p = prefix + "."
    return {k[len(p):]: v for k, v in tensors.items() if k.startswith(p)}


def file_hash(path, n_bytes: int = 1 << 20) -> str:
    """Short content hash (size + first/last MiB) identifying a checkpoint for caches."""
    path = Path(path)
    h = hashlib.sha1(str(path.stat().st_size).encode())
    with open(path, "rb") as fh:
        h.update(fh.read(n_bytes))
        if path.stat().st_size > n_bytes:
            fh.seek(-n_bytes, os.SEEK_END)
            h.update(fh.read(n_bytes))
    return h.hexdigest()[:16]


def optimizer_to_flat(opt: torch.optim.Optimizer, prefix: str) -> tuple[dict[str, torch.Tensor], dict]:
    """Optimizer state -> (tensors, JSON-able rest)."""
    sd = opt.state_dict()
    tensors, scalars = {}, {}
    for pid, st in sd["state"].items():
        for k, v in st.items():
            if isinstance(v, torch.Tensor):
                tensors[f"{prefix}.{pid}.{k}"] = v
            else:
                scalars[f"{pid}.{k}"] = v
    return tensors, {"param_groups": sd["param_groups"], "scalars": scalars}


def optimizer_from_flat(opt: torch.optim.Optimizer, tensors: dict, info: dict, prefix: str) -> None:
    state: dict = {}
    p = prefix + "."
    for key, v in tensors.items():
        if key.startswith(p):
            pid, name = key[len(p):].split(".", 1)
            state.setdefault(int(pid), {})[name] = v
    for key, v in info.get("scalars", {}).items():
        pid, name = key.split(".", 1)
        state.setdefault(int(pid), {})[name] = v
    opt.load_state_dict({"state": state, "param_groups": info["param_groups"]})


def export_generator(src, dst, half: bool = True, extra_meta: dict | None = None) -> dict:
    """Write a small inference checkpoint: EMA generator weights (fp16 by default), w̄ and the
    config/skeleton/statistics metadata; training state (D, optimisers, RNG) is dropped.
    An encoder file (``enc.*`` weights) is copied whole, in half precision when ``half``."""
    tensors, meta = load_checkpoint(src)
    if any(k.startswith("enc.") for k in tensors):
        keep, out_meta = dict(tensors), dict(meta)
        if half:
            keep = {k: (v.half() if v.is_floating_point() else v) for k, v in keep.items()}
        out_meta["precision"] = "float16" if half else "float32"
    else:
        if not any(k.startswith("g_ema.") for k in tensors):
            raise CheckpointError(f"{src}: holds neither generator (g_ema) nor encoder (enc) weights")
        keep, out_meta = generator_export(tensors, meta, half)
    out_meta["exported_from"] = str(src)
    out_meta.update(extra_meta or {})
    save_checkpoint(dst, keep, out_meta)
    return out_meta


def generator_export(tensors: dict[str, torch.Tensor], meta: dict, half: bool = True):
    """(tensors, meta) of an inference checkpoint from a training one's: the EMA generator (fp16
    when ``half``), w̄ and the metadata a generator needs."""
    keep = {k: v for k, v in tensors.items() if k.startswith("g_ema.") or k == "w_avg"}
    if half:
        keep = {k: (v.half() if v.is_floating_point() and k != "w_avg" else v) for k, v in keep.items()}
    out_meta = {k: meta[k] for k in ("config", "skeleton", "normalizer", "iteration", "elapsed_s", "data",
                                     "n_latent", "train") if k in meta}
    out_meta["precision"] = "float16" if half else "float32"
    return keep, out_meta
