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
from gcl.plots import draw_points, plot_learning_curves, upscale
from gcl.video import write_video

FEATURES_FILE = "features.parquet"
CURVE_FILE = "training_curve.png"
OVERLAY_FILE = "overlay.mp4"
COLUMNS = ("index", "episode_index", "frame_index", "feature_points", "feature_velocities", "kept")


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


CURVES = (("reconstruction", "reconstruction ||I - h_dec(f)||^2"), ("slowness", "g_slow"),
          ("validation_reconstruction", "held-out reconstruction"), ("validation_slowness", "held-out g_slow"))


def write_training_curve(path: Path, histories: dict[str, dict[str, list[float]]], title: str) -> None:
    """PNG of the per-epoch reconstruction error and g_slow on the training and the held-out
    frames (log scale where positive), per camera of ``histories`` (camera -> history)."""
    curves = {}
    for camera, history in histories.items():
        suffix = f" ({camera})" if len(histories) > 1 else ""
        for key, label in CURVES:
            values = history.get(key, [])
            curves[label + suffix] = [(epoch + 1, float(v)) for epoch, v in enumerate(values)]
    plot_learning_curves(curves, path, "loss", title, xlabel="epoch", log_y=True)


def write_overlay(
    path: Path, frames: Sequence[np.ndarray], pixels: Sequence[np.ndarray], kept: np.ndarray, fps: float
) -> int:
    """mp4 of frames upscaled to at least 192 px with the feature points drawn (pixels (K, 2) as
    (x, y) in the original frame); returns the number of frames."""
    if not frames:
        return 0
    h, w = frames[0].shape[:2]
    scale = max(1, int(np.ceil(192 / min(h, w))))
    big = np.array([w * scale - 1, h * scale - 1], dtype=np.float64)

    def drawn(frame: np.ndarray, px: np.ndarray) -> np.ndarray:
        # pixel centre x of the frame is (x + 0.5) * scale - 0.5 in the upscaled one; draw_points takes [-1, 1]
        unit = ((np.asarray(px, dtype=np.float64) + 0.5) * scale - 0.5) / big * 2.0 - 1.0
        return draw_points(upscale(frame[None], scale), unit[None], radius=max(2, scale + 1), kept=kept)[0]

    write_video(path, (drawn(f, px) for f, px in zip(frames, pixels, strict=True)), fps)
    return len(frames)
