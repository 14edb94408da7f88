"""Per-entity, per-feature normalisation statistics stored with the data and the checkpoint."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

STD_FLOOR = 1e-4


@dataclass
class Normalizer:
    """mean, std: (E, K). Contact entities keep mean 0 / std 1 so they stay raw 0/1."""

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(cls, windows: np.ndarray, n_joints: int) -> "Normalizer":
        """windows (N, E, K, T) -> stats over samples and frames."""
        w = windows.astype(np.float64)
        mean = w.mean(axis=(0, 3))
        std = w.std(axis=(0, 3))
        std = np.where(std < STD_FLOOR, 1.0, std)  # constant features (padding): leave as is
        mean[n_joints + 1:] = 0.0
        std[n_joints + 1:] = 1.0
        return cls(mean.astype(np.float32), std.astype(np.float32))

    def _stats(self, x):
        if isinstance(x, torch.Tensor):
            m = torch.as_tensor(self.mean, dtype=x.dtype, device=x.device)
            s = torch.as_tensor(self.std, dtype=x.dtype, device=x.device)
            return m[..., None], s[..., None]
        return self.mean[..., None], self.std[..., None]

    def normalize(self, x):
        """(..., E, K, T) raw -> normalised."""
        m, s = self._stats(x)
        return (x - m) / s

    def denormalize(self, x):
        m, s = self._stats(x)
        return x * s + m

    def to_dict(self) -> dict:
        return {"mean": self.mean.tolist(), "std": self.std.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "Normalizer":
        return cls(np.asarray(d["mean"], np.float32), np.asarray(d["std"], np.float32))
