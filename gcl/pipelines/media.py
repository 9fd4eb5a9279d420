"""Evaluation media: learning-curve PNGs (matplotlib Agg) and rollout videos (pyav h264 mp4).

Feature points f_t of the spatial autoencoder (paper §6.2; Finn et al. 2016) are drawn on the
video frames when the run used vision: coordinates in [-1, 1], pairs (x, y), x to the right.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

_COLORS = np.array([[230, 25, 75], [60, 180, 75], [255, 225, 25], [0, 130, 200], [245, 130, 48],
                    [145, 30, 180], [70, 240, 240], [240, 50, 230], [210, 245, 60], [250, 190, 212]],
                   dtype=np.uint8)


def upscale(frames: np.ndarray, factor: int) -> np.ndarray:
    """Nearest-neighbour upscaling of (T, H, W, 3) frames by an integer factor."""
    if factor <= 1:
        return frames
    return frames.repeat(factor, axis=1).repeat(factor, axis=2)


def draw_points(frames: np.ndarray, points: np.ndarray, radius: int = 2) -> np.ndarray:
    """Mark feature points (T, 2K) in [-1, 1] image coordinates on (T, H, W, 3) frames (a copy)."""
    out = np.array(frames, copy=True)
    T, H, W, _ = out.shape
    P = np.asarray(points, dtype=np.float64).reshape(T, -1, 2)
    cols = np.clip(np.rint((P[..., 0] + 1.0) * 0.5 * (W - 1)), 0, W - 1).astype(int)
    rows = np.clip(np.rint((P[..., 1] + 1.0) * 0.5 * (H - 1)), 0, H - 1).astype(int)
    for t in range(T):
        for k in range(P.shape[1]):
            r0, r1 = max(0, rows[t, k] - radius), min(H, rows[t, k] + radius + 1)
            c0, c1 = max(0, cols[t, k] - radius), min(W, cols[t, k] + radius + 1)
            out[t, r0:r1, c0:c1] = _COLORS[k % len(_COLORS)]
    return out


def write_video(path: Path, frames: np.ndarray, fps: float) -> Path:
    """Encode (T, H, W, 3) uint8 frames as a reproducible h264 mp4, atomically."""
    from gcl.datasets.reproducible_video import write_mp4

    write_mp4(path, frames, fps)
    return Path(path)


def plot_learning_curves(curves: Mapping[str, Sequence[tuple[float, float]]], path: Path, ylabel: str,
                         title: str, reference: float | None = None, reference_label: str = "") -> Path:
    """One line per method: samples (x) against a metric (y), like paper Fig. 2; PNG, atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.0, 3.6), dpi=100)
    for label, points in curves.items():
        if not points:
            continue
        xs, ys = zip(*points, strict=True)
        ax.plot(xs, ys, marker="o", markersize=3, label=label)
    if reference is not None:
        ax.axhline(reference, color="k", linestyle="--", linewidth=1, label=reference_label or None)
    ax.set_xlabel("samples")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, format="png")
    plt.close(fig)
    os.replace(tmp, path)
    return path
