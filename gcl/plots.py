"""Figures and frame markings: learning-curve PNGs (matplotlib Agg), feature points drawn on frames and
a small frame set into a corner of a large one (eval videos: the policy's input inside the view for people).

Feature points f_t of the spatial autoencoder (paper §6.2; Finn et al. 2016) are (x, y) pairs in
[-1, 1], x to the right, y down.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from gcl.files import replacing

#: Colour of point k (RGB), k modulo its length.
PALETTE = np.array(
    [[230, 25, 75], [60, 180, 75], [255, 225, 25], [0, 130, 200], [245, 130, 48], [145, 30, 180],
     [70, 240, 240], [240, 50, 230], [210, 245, 60], [250, 190, 212], [0, 128, 128], [170, 110, 40]],
    dtype=np.uint8,
)
DROPPED = np.array([160, 160, 160], dtype=np.uint8)


def upscale(frames: np.ndarray, factor: int) -> np.ndarray:
    """Nearest-neighbour upscaling of (T, H, W, 3) frames by an integer factor."""
    if factor <= 1:
        return frames
    return frames.repeat(factor, axis=1).repeat(factor, axis=2)


def _disc(radius: int) -> tuple[np.ndarray, np.ndarray]:
    yy, xx = np.mgrid[-radius : radius + 1, -radius : radius + 1]
    inside = xx**2 + yy**2 <= radius**2
    return yy[inside], xx[inside]


def draw_points(frames: np.ndarray, points: np.ndarray, radius: int = 2,
                kept: np.ndarray | None = None) -> np.ndarray:
    """A copy of (T, H, W, 3) frames with feature points (T, 2K) or (T, K, 2) marked.

    Coordinates are in [-1, 1], ±1 the centres of the edge pixels. Point k is a disc of ``radius``
    in ``PALETTE[k]``; where ``kept`` (K,) is False, a small grey dot instead.
    """
    T, H, W = np.shape(frames)[:3]
    P = np.asarray(points, dtype=np.float64).reshape(T, -1, 2)
    pixels = np.stack([(P[..., 0] + 1.0) * 0.5 * (W - 1), (P[..., 1] + 1.0) * 0.5 * (H - 1)], axis=-1)
    return draw_pixels(frames, pixels, radius, kept)


def draw_pixels(frames: np.ndarray, pixels: np.ndarray, radius: int = 2,
                kept: np.ndarray | None = None, colours: np.ndarray | None = None,
                outline: np.ndarray | None = None) -> np.ndarray:
    """:func:`draw_points` with the points (T, K, 2) given as pixel coordinates (x, y) of the frames.

    ``colours`` (K,) are the points' ``PALETTE`` indices (default 0..K−1: the encoder's point numbers
    when every point is given); ``outline`` an RGB ring one pixel wide around each kept point's disc,
    so it stands out on a picture of its own colour.
    """
    out = np.array(frames, copy=True)
    T, H, W, _ = out.shape
    P = np.asarray(pixels, dtype=np.float64).reshape(T, -1, 2)
    K = P.shape[1]
    kept = np.ones(K, dtype=bool) if kept is None else np.asarray(kept, dtype=bool)
    colours = np.arange(K) if colours is None else np.asarray(colours, dtype=int).reshape(K)
    cols = np.rint(P[..., 0]).astype(int)
    rows = np.rint(P[..., 1]).astype(int)
    big, small = _disc(max(1, radius)), _disc(max(1, radius // 3))
    ring = _disc(max(1, radius) + 1)

    def paint(t: int, k: int, disc: tuple[np.ndarray, np.ndarray], colour: np.ndarray) -> None:
        ys, xs = rows[t, k] + disc[0], cols[t, k] + disc[1]
        ok = (ys >= 0) & (ys < H) & (xs >= 0) & (xs < W)
        out[t, ys[ok], xs[ok]] = colour

    for k in range(K):
        colour = PALETTE[colours[k] % len(PALETTE)] if kept[k] else DROPPED
        for t in range(T):
            if outline is not None and kept[k]:
                paint(t, k, ring, np.asarray(outline, dtype=np.uint8))
            paint(t, k, big if kept[k] else small, colour)
    return out


def resize_nearest(frames: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(T, H, W, 3) frames resized to ``size`` (h, w) by nearest neighbour: output pixel (r, c) is input
    pixel (⌊r H / h⌋, ⌊c W / w⌋), so an integer factor repeats every pixel as :func:`upscale` does."""
    frames = np.asarray(frames)
    H, W = frames.shape[1:3]
    rows = np.arange(int(size[0])) * H // int(size[0])
    cols = np.arange(int(size[1])) * W // int(size[1])
    return frames[:, rows][:, :, cols]


#: Where :func:`with_inset` puts the small frames: this many pixels from the top and left edges,
#: inside a border of ``INSET_BORDER`` pixels in ``INSET_BORDER_RGB``.
INSET_MARGIN = 8
INSET_BORDER = 2
INSET_BORDER_RGB = np.array([30, 30, 30], dtype=np.uint8)


def inset_box(inset_size: tuple[int, int]) -> tuple[slice, slice]:
    """(rows, cols) of the frame that :func:`with_inset` fills with an inset of ``inset_size`` (h, w)."""
    top = INSET_MARGIN + INSET_BORDER
    return slice(top, top + int(inset_size[0])), slice(top, top + int(inset_size[1]))


def with_inset(frames: np.ndarray, inset: np.ndarray) -> np.ndarray:
    """A copy of (T, H, W, 3) ``frames`` with (T, h, w, 3) ``inset`` set into the top left corner
    (:func:`inset_box`), framed by a dark border so it stands apart from the picture around it."""
    out = np.array(frames, dtype=np.uint8, copy=True)
    inset = np.asarray(inset, dtype=np.uint8)
    rows, cols = inset_box(inset.shape[1:3])
    b = INSET_BORDER
    if rows.stop + b > out.shape[1] or cols.stop + b > out.shape[2]:
        raise ValueError(f"inset {inset.shape[1:3]} does not fit in frames {out.shape[1:3]}")
    out[:, rows.start - b : rows.stop + b, cols.start - b : cols.stop + b] = INSET_BORDER_RGB
    out[:, rows, cols] = inset
    return out


def moving_band(ys: Sequence[float], window: int) -> tuple[np.ndarray, np.ndarray]:
    """Centred moving mean and standard deviation of ``ys`` over ``window`` points (fewer at the ends)."""
    y = np.asarray(ys, dtype=np.float64)
    half = max(0, int(window) // 2)
    mean = np.array([y[max(0, i - half): i + half + 1].mean() for i in range(len(y))])
    std = np.array([y[max(0, i - half): i + half + 1].std() for i in range(len(y))])
    return mean, std


def smoothing_window(n: int) -> int:
    """The moving window of a noisy curve of ``n`` points: about a tenth of them, odd, at least 3."""
    return max(3, (n // 10) | 1)


def plot_learning_curves(curves: Mapping[str, Sequence[tuple[float, float]]], path: Path | str, ylabel: str,
                         title: str, reference: float | None = None, reference_label: str = "", *,
                         xlabel: str = "samples", log_y: bool = False, smooth: Sequence[str] = ()) -> Path:
    """One line per label of (x, y) points, like paper Fig. 2; a PNG written atomically.

    ``reference`` adds a dashed horizontal line; ``log_y`` a log scale when every value is positive.
    The labels in ``smooth`` are noisy estimates (a few samples each): their points are drawn faint,
    with a centred moving mean and a ±1 standard deviation band over :func:`smoothing_window` points.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.0, 3.6), dpi=100)
    FigureCanvasAgg(fig)  # a figure of its own: no pyplot state shared between threads
    ax = fig.add_subplot(1, 1, 1)
    values: list[float] = []
    for label, points in curves.items():
        if not points:
            continue
        xs, ys = zip(*points, strict=True)
        values += ys
        if label in smooth and len(xs) > 2:
            mean, std = moving_band(ys, smoothing_window(len(ys)))
            (line,) = ax.plot(xs, mean, label=f"{label} (moving mean ± sd)")
            ax.fill_between(xs, mean - std, mean + std, color=line.get_color(), alpha=0.2, linewidth=0)
            ax.plot(xs, ys, linestyle="none", marker="o", markersize=2, alpha=0.35, color=line.get_color())
        else:
            ax.plot(xs, ys, marker="o" if len(xs) < 40 else None, markersize=3, label=label)
    if reference is not None:
        ax.axhline(reference, color="k", linestyle="--", linewidth=1, label=reference_label or None)
    if log_y and values and min(values) > 0:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    with replacing(path) as tmp:
        fig.savefig(tmp, format="png")
    return path
