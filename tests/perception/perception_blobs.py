"""A synthetic moving-blob video for the perception tests (numpy only)."""

from __future__ import annotations

import numpy as np


def blob_episode(length: int, phase: float, size: int = 40, sigma: float = 2.5) -> tuple[np.ndarray, np.ndarray]:
    """Frames (T,size,size,3) uint8 of a bright Gaussian blob on a dark background moving on a
    Lissajous curve, and its centre (T,2) as (x, y) in pixels."""
    t = np.arange(length)
    cx = size / 2 + 0.3 * size * np.cos(2 * np.pi * t / length + phase)
    cy = size / 2 + 0.3 * size * np.sin(4 * np.pi * t / length + phase)
    yy, xx = np.mgrid[0:size, 0:size]
    blob = np.exp(-((xx[None] - cx[:, None, None]) ** 2 + (yy[None] - cy[:, None, None]) ** 2) / (2 * sigma**2))
    gray = (blob * 255).astype(np.uint8)
    frames = np.stack([gray, gray // 2, 255 - gray], axis=-1)
    return frames, np.stack([cx, cy], axis=1)


def blob_episodes(n: int = 4, length: int = 40, size: int = 40) -> tuple[list[np.ndarray], np.ndarray]:
    """``n`` episodes with different phases: (frames per episode, centres of all frames (N,2))."""
    eps = [blob_episode(length, phase, size) for phase in range(n)]
    return [f for f, _ in eps], np.concatenate([c for _, c in eps])
