"""Matplotlib figures (headless Agg): motion contact sheets and training loss curves."""
from __future__ import annotations

import json

import numpy as np

from modi.io.atomic import atomic_path


def pyplot():
    """matplotlib.pyplot on the headless Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path) -> None:
    """Write ``fig`` to the PNG ``path`` atomically."""
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=80)


def contact_sheet(joints: np.ndarray, parents, contacts: np.ndarray | None, feet, path, n_frames: int = 8,
                  titles: list[str] | None = None) -> None:
    """joints (N, T, J, 3) metres Y-up -> PNG: one row per motion, ``n_frames`` poses side by side
    (seen from the front, x-y), feet with a filled circle when in contact, hollow otherwise."""
    plt = pyplot()
    n, t = joints.shape[:2]
    frames = np.linspace(0, t - 1, n_frames).round().astype(int)
    fig, axes = plt.subplots(n, 1, figsize=(n_frames * 1.3, n * 1.9), squeeze=False)
    for i in range(n):
        ax = axes[i, 0]
        root0 = joints[i, 0, 0]
        for k, f in enumerate(frames):
            pose = joints[i, f] - np.array([root0[0], 0.0, root0[2]])
            dx = k * 1.2
            x, y = pose[:, 0] + dx, pose[:, 1]
            for j, p in enumerate(parents):
                if p >= 0:
                    ax.plot([x[p], x[j]], [y[p], y[j]], color="#2b5d8a", lw=1.6)
            ax.plot(x[0], y[0], "o", color="#c44", ms=3)
            if contacts is not None:
                for side, foot in enumerate(feet):
                    on = contacts[i, f, side] > 0.5
                    ax.plot(x[foot], y[foot], "o", ms=5, mfc="#e08a00" if on else "none", mec="#e08a00")
        ax.axhline(0.0, color="#999", lw=0.8)
        ax.set_aspect("equal")
        ax.set_xlim(-0.8, (n_frames - 1) * 1.2 + 0.8)
        ax.set_ylim(-0.1, 2.0)
        ax.axis("off")
        if titles:
            ax.set_title(titles[i], fontsize=8, loc="left")
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


def loss_curves(log_path, png_path, keys=("d", "g", "r1", "path", "foot", "encourage")) -> None:
    """JSONL training log -> PNG with one panel per loss (smoothed)."""
    rows = []
    with open(log_path) as fh:
        for line in fh:
            try:
                rows.append(json.loads(line))
            except ValueError:
                continue
    if not rows:
        return
    plt = pyplot()
    present = [k for k in keys if any(k in r for r in rows)]
    if not present:
        return
    fig, axes = plt.subplots(1, len(present), figsize=(3.2 * len(present), 2.6), squeeze=False)
    for ax, k in zip(axes[0], present):
        pts = [(r["iter"], r[k]) for r in rows if k in r]
        it, v = np.array(pts).T
        ax.plot(it, v, color="#bbb", lw=0.6)
        if len(v) > 10:
            w = max(1, len(v) // 30)
            sm = np.convolve(v, np.ones(w) / w, mode="valid")
            ax.plot(it[w - 1:], sm, color="#1f5f99", lw=1.4)
        ax.set_title(k, fontsize=9)
        ax.tick_params(labelsize=7)
    fig.tight_layout()
    save_figure(fig, png_path)
    plt.close(fig)
