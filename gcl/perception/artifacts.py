"""Files of the ``features`` stage besides the encoder: features.parquet, the training curve PNG
and the overlay video (feature points drawn on the frames)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from gcl.errors import UserError

FEATURES_FILE = "features.parquet"
CURVE_FILE = "training_curve.png"
OVERLAY_FILE = "overlay.mp4"
COLUMNS = ("index", "episode_index", "frame_index", "feature_points", "feature_velocities", "kept")

#: Colours of the kept points in the overlay (RGB).
PALETTE = np.array(
    [[230, 25, 75], [60, 180, 75], [255, 225, 25], [0, 130, 200], [245, 130, 48], [145, 30, 180],
     [70, 240, 240], [240, 50, 230], [210, 245, 60], [250, 190, 212], [0, 128, 128], [170, 110, 40]],
    dtype=np.uint8,
)


def features_table(
    index: np.ndarray, episode_index: np.ndarray, frame_index: np.ndarray,
    points: np.ndarray, velocities: np.ndarray, kept_coordinates: np.ndarray,
) -> pa.Table:
    """One row per frame: all 2K points and velocities (float64) and the (2K,) kept mask."""
    d = points.shape[1]
    fixed = pa.list_(pa.float64(), d)
    mask = np.tile(np.asarray(kept_coordinates, dtype=bool), (len(points), 1))
    return pa.table({
        "index": pa.array(index, pa.int64()),
        "episode_index": pa.array(episode_index, pa.int64()),
        "frame_index": pa.array(frame_index, pa.int64()),
        "feature_points": pa.FixedSizeListArray.from_arrays(pa.array(points.reshape(-1), pa.float64()), type=fixed),
        "feature_velocities": pa.FixedSizeListArray.from_arrays(
            pa.array(velocities.reshape(-1), pa.float64()), type=fixed
        ),
        "kept": pa.FixedSizeListArray.from_arrays(pa.array(mask.reshape(-1), pa.bool_()), d),
    })


def _matrix(table: pa.Table, column: str, path: Path) -> np.ndarray:
    col = table.column(column).combine_chunks()
    if not pa.types.is_fixed_size_list(col.type) and not pa.types.is_list(col.type):
        raise UserError(f"{path}: {column}: expected a list column, got {col.type}")
    values = np.asarray(col.flatten().to_numpy(zero_copy_only=False))
    n = len(table)
    if n and values.size % n:
        raise UserError(f"{path}: {column}: rows have different lengths")
    return values.reshape(n, -1) if n else values.reshape(0, 0)


def read_features(
    directory: Path | str, episode: int | None = None
) -> dict[int, tuple[np.ndarray, np.ndarray]] | tuple[np.ndarray, np.ndarray]:
    """Kept feature points and their velocities, each (T, 2 K_kept) float64, frames in order:
    for every episode as {episode_index: (points, velocities)}, or for one ``episode``."""
    path = Path(directory) / FEATURES_FILE
    if not path.is_file():
        raise UserError(f"{path}: not found (run gcl-pipeline features first)")
    try:
        table = pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as e:
        raise UserError(f"{path}: not a parquet file ({e})") from None
    missing = [c for c in COLUMNS if c not in table.column_names]
    if missing:
        raise UserError(f"{path}: {missing[0]}: column missing")
    ep = table.column("episode_index").to_numpy()
    if episode is not None:
        if not (ep == episode).any():
            raise UserError(f"{path}: episode {episode}: episode_index: not in the file")
        table = table.filter(pc.equal(table.column("episode_index"), episode))
        ep = table.column("episode_index").to_numpy()
    points = _matrix(table, "feature_points", path)
    velocities = _matrix(table, "feature_velocities", path)
    kept = _matrix(table, "kept", path).astype(bool)
    if len(table) and not (kept == kept[0]).all():
        raise UserError(f"{path}: kept: mask differs between rows")
    if points.shape != velocities.shape or points.shape != kept.shape:
        raise UserError(f"{path}: feature_velocities: shape {velocities.shape} differs from feature_points {points.shape}")
    if not np.isfinite(points).all() or not np.isfinite(velocities).all():
        raise UserError(f"{path}: feature_points: contains NaN or inf")
    mask = kept[0] if len(table) else np.zeros(0, dtype=bool)
    fr = table.column("frame_index").to_numpy()
    out: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for e in np.unique(ep):
        rows = np.flatnonzero(ep == e)
        rows = rows[np.argsort(fr[rows], kind="stable")]
        if not np.array_equal(fr[rows], np.arange(len(rows))):
            raise UserError(f"{path}: episode {int(e)}: frame_index: not 0..{len(rows) - 1}")
        out[int(e)] = (points[rows][:, mask], velocities[rows][:, mask])
    return out[int(episode)] if episode is not None else out


def write_training_curve(path: Path, history: dict[str, list[float]], title: str) -> None:
    """PNG of the per-epoch reconstruction error and g_slow (log scale)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 3.2), dpi=100)
    FigureCanvasAgg(fig)
    for i, (key, label) in enumerate((("reconstruction", "reconstruction ||I - h_dec(f)||^2"),
                                      ("slowness", "g_slow"))):
        ax = fig.add_subplot(1, 2, i + 1)
        values = np.asarray(history.get(key, []), dtype=float)
        epochs = np.arange(1, len(values) + 1)
        if len(values):
            ax.plot(epochs, values, marker="." if len(values) < 40 else None)
            if (values > 0).all():
                ax.set_yscale("log")
        ax.set_xlabel("epoch")
        ax.set_title(label, fontsize=9)
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, format="png")


def _disc_offsets(radius: int) -> tuple[np.ndarray, np.ndarray]:
    yy, xx = np.mgrid[-radius : radius + 1, -radius : radius + 1]
    inside = xx**2 + yy**2 <= radius**2
    return yy[inside], xx[inside]


def draw_points(frame: np.ndarray, pixels: np.ndarray, kept: np.ndarray, scale: int) -> np.ndarray:
    """Frame upscaled by ``scale`` (nearest) with kept points as coloured discs, dropped ones as
    small grey dots; pixels (K,2) as (x, y) in the original frame."""
    img = np.repeat(np.repeat(frame, scale, axis=0), scale, axis=1).copy()
    h, w = img.shape[:2]
    big = _disc_offsets(max(2, scale + 1))
    small = _disc_offsets(max(1, scale // 2))
    for i, (x, y) in enumerate(pixels):
        cx, cy = int(round((x + 0.5) * scale - 0.5)), int(round((y + 0.5) * scale - 0.5))
        dy, dx = big if kept[i] else small
        colour = PALETTE[i % len(PALETTE)] if kept[i] else np.array([160, 160, 160], dtype=np.uint8)
        ys, xs = cy + dy, cx + dx
        ok = (ys >= 0) & (ys < h) & (xs >= 0) & (xs < w)
        img[ys[ok], xs[ok]] = colour
    return img


def write_overlay(
    path: Path, frames: Sequence[np.ndarray], pixels: Sequence[np.ndarray], kept: np.ndarray, fps: float
) -> int:
    """mp4 (h264, PyAV) of frames with the feature points drawn; returns the number of frames."""
    from gcl.datasets.reproducible_video import write_mp4

    if not frames:
        return 0
    h, w = frames[0].shape[:2]
    scale = max(1, int(np.ceil(192 / min(h, w))))
    drawn = (draw_points(frame, px, kept, scale) for frame, px in zip(frames, pixels, strict=True))
    return write_mp4(path, drawn, fps)
