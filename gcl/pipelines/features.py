"""The ``features`` stage body: train the deep spatial autoencoder on a dataset's camera frames (or
apply a trained one), prune the feature points, and write the encoder, per-frame features,
training curve and overlay video (Finn et al. 2016; GCL paper Sec. 6.2)."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

import gcl
from gcl import config
from gcl.datasets.reader import DemoDataset, load_dataset
from gcl.datasets.schema import IMAGE_PREFIX
from gcl.errors import UserError
from gcl.datasets.feature_dataset import ENV_STATE_KEY
from gcl.files import log
from gcl.perception.artifacts import (
    CURVE_FILE,
    FEATURES_FILE,
    OVERLAY_FILE,
    features_table,
    write_overlay,
    write_training_curve,
)
from gcl.perception.encoder import (
    FeatureEncoder,
    encoder_from_model,
    kept_mask,
    load_autoencoder,
    point_names,
    read_config,
    save_encoder,
)
from gcl.perception.model import SpatialAutoencoder
from gcl.perception.pruning import prune_points
from gcl.perception.settings import FeatureSettings, check_image_size, feature_pixels
from gcl.perception.tracker import FeatureTracker
from gcl.perception.training import train_autoencoder


def resolve_cameras(root: Path, cameras: list[str], info: dict[str, Any], wanted: list[str] | None,
                    preferred: list[str] | None) -> list[str]:
    """The cameras to use, in order: ``wanted`` (each with or without the observation.images.
    prefix), else ``preferred`` if the dataset has them all, else its first; UserError listing the cameras."""
    if not cameras:
        images = [k for k, v in info.get("features", {}).items() if v.get("dtype") == "image"]
        extra = f" (image features {', '.join(images)} are not supported; store frames as video)" if images else ""
        raise UserError(f"{root}: meta/info.json: features: no video camera feature{extra}")
    if not wanted:
        return list(preferred) if preferred and all(c in cameras for c in preferred) else [cameras[0]]
    names = []
    for w in wanted:
        name = w[len(IMAGE_PREFIX):] if w.startswith(IMAGE_PREFIX) else w
        if name not in cameras:
            raise UserError(f"{root}: --camera {w}: no such camera (have {', '.join(cameras)})")
        if name in names:
            raise UserError(f"{root}: --camera {w}: given twice")
        names.append(name)
    return names


def _check_aspect(encoder_size: tuple[int, int], frame_size: tuple[int, int], where: str, whose: str) -> None:
    r_enc, r_frame = encoder_size[1] / encoder_size[0], frame_size[1] / frame_size[0]
    if abs(r_enc / r_frame - 1.0) > 0.01:
        raise UserError(
            f"{where}: frame size {frame_size[0]}x{frame_size[1]}: aspect ratio differs from the encoder's "
            f"{encoder_size[0]}x{encoder_size[1]} ({whose})"
        )


def _check_encoder_takes(directory: Path, encoder_size: tuple[int, int], requested: tuple[int, int] | None,
                         n_cameras: int, n_encoder: int, root: Path) -> None:
    """With --encoder the input size and the camera count are the encoder's."""
    if requested is not None and tuple(requested) != tuple(encoder_size):
        raise UserError(
            f"{directory}: features.autoencoder.image_size {requested[0]}x{requested[1]}: the encoder takes "
            f"{encoder_size[0]}x{encoder_size[1]}"
        )
    if n_cameras != n_encoder:
        raise UserError(f"{root}: --camera: {n_cameras} camera(s) given, the encoder of {directory} has {n_encoder}")


def extract_features(dataset: Path | str, output: Path | str, settings: FeatureSettings) -> dict[str, Any]:
    """Run the features stage into ``output``, which must not exist. ``output`` is written in place:
    the features stage builds it in the stage cache's partial folder
    (:func:`gcl.pipelines.stages.features`), a direct caller that wants it complete or not at all
    wraps the call in :func:`gcl.files.staged_directory`. ``settings.write_dataset`` is not
    written here (see :func:`write_feature_dataset`).

    Returns a summary dict (cameras, image size, kept points and reasons for dropped ones, losses).
    """
    start = time.perf_counter()
    dataset, output = Path(dataset), Path(output)
    if output.exists():
        raise UserError(f"{output}: output exists already")
    output.parent.mkdir(parents=True, exist_ok=True)
    ds = load_dataset(dataset)
    source = load_autoencoder(settings.encoder) if settings.encoder is not None else None
    cameras = resolve_cameras(dataset, ds.cameras, ds.info, settings.cameras,
                              source[1]["cameras"] if source else None)
    frame_sizes, image_size = _sizes(ds, dataset, cameras, settings, source)
    frames, lengths = _camera_frames(ds, dataset, cameras)
    models, histories = _autoencoders(frames, cameras, image_size, settings, source)
    k = models[0].settings.points
    stacked, points, pruning = _prune(models, cameras, frames, lengths, settings)
    pruned = np.concatenate([p.kept for p in pruning])
    reasons = {c * k + i: r for c, p in enumerate(pruning) for i, r in p.reasons.items()}
    statistics = {camera: p.to_json() for camera, p in zip(cameras, pruning)}
    if source is None:
        kept = pruned
        training = _training_record(dataset, settings, histories, pruned, reasons, statistics, lengths)
    else:
        kept = kept_mask(source[1], k * len(models), settings.encoder)
        training = source[1].get("training", {})
    meta = {
        "fps": ds.fps, "dt": 1.0 / ds.fps, "frame_size": list(frame_sizes[cameras[0]]),
        "frame_sizes": {c: list(v) for c, v in frame_sizes.items()}, "training": training,
        "applied_to": {"dataset": str(dataset), "encoder": None if source is None else str(settings.encoder),
                       "statistics": statistics, "frames": int(sum(lengths))},
        "package_version": gcl.__version__,
    }
    encoder = encoder_from_model(models, kept, meta, cameras, settings.tracking)

    output.mkdir()
    _write_outputs(output, ds, frames, stacked, models, encoder, histories, points, settings, cameras)
    dropped = {i: r for i, r in reasons.items() if not pruned[i]}
    return {
        "camera": cameras[0],
        "cameras": cameras,
        "image_size": list(models[0].settings.image_size),
        "points": k * len(models),
        "kept": encoder.kept_indices,
        "kept_feature_names": point_names(encoder.kept_indices),
        "dropped": dropped if source is None else {},
        "trained": source is None,
        "encoder": None if source is None else str(settings.encoder),
        "episodes": len(lengths),
        "frames": int(sum(lengths)),
        "fps": ds.fps,
        "reconstruction_first_epoch": _mean_epoch(histories, "reconstruction", 0),
        "reconstruction_last_epoch": _mean_epoch(histories, "reconstruction", -1),
        "validation_last_epoch": _mean_epoch(histories, "validation_reconstruction", -1),
        "seconds": time.perf_counter() - start,
    }


def _mean_epoch(histories: dict[str, dict[str, Any]], key: str, index: int) -> float | None:
    values = [h[key][index] for h in histories.values() if h.get(key)]
    return float(np.mean(values)) if values else None


def _sizes(ds: DemoDataset, dataset: Path, cameras: list[str], settings: FeatureSettings,
           source: tuple[list[SpatialAutoencoder], dict[str, Any]] | None,
           ) -> tuple[dict[str, tuple[int, int]], tuple[int, int]]:
    """Each camera's frame size and the autoencoder's input size (the encoder's with ``--encoder``,
    else ``features.autoencoder.image_size`` or the first camera's frame size), checked."""
    frame_sizes = {}
    for camera in cameras:
        shape = ds.info["features"][IMAGE_PREFIX + camera]["shape"]
        frame_sizes[camera] = (int(shape[0]), int(shape[1]))
    if source is not None:
        _check_encoder_takes(settings.encoder, source[0][0].settings.image_size, settings.autoencoder.image_size,
                             len(cameras), len(source[0]), dataset)
        image_size = tuple(source[0][0].settings.image_size)
    else:
        image_size = settings.autoencoder.image_size or frame_sizes[cameras[0]]
        check_image_size(image_size, f"{dataset}: {IMAGE_PREFIX}{cameras[0]}")
    for camera in cameras:
        _check_aspect(image_size, frame_sizes[camera], f"{dataset}: {IMAGE_PREFIX}{camera}",
                      str(settings.encoder) if source is not None else f"{image_size[0]}x{image_size[1]}")
    return frame_sizes, image_size


def _camera_frames(ds: DemoDataset, dataset: Path, cameras: list[str]) -> tuple[dict[str, list[np.ndarray]], list[int]]:
    """Every episode's frames of each camera, and the episode lengths (the same for every camera)."""
    frames = {camera: ds.load_frames(camera) for camera in cameras}
    lengths = [len(f) for f in frames[cameras[0]]]
    for camera in cameras[1:]:
        other = [len(f) for f in frames[camera]]
        if other != lengths:
            e = next(i for i, (a, b) in enumerate(zip(lengths, other)) if a != b)
            raise UserError(f"{dataset}: episode {e}: {IMAGE_PREFIX}{camera}: {other[e]} frames, "
                            f"{IMAGE_PREFIX}{cameras[0]} has {lengths[e]}")
    if sum(lengths) == 0:
        raise UserError(f"{dataset}: {IMAGE_PREFIX}{cameras[0]}: no frames")
    return frames, lengths


def _autoencoders(frames: dict[str, list[np.ndarray]], cameras: list[str], image_size: tuple[int, int],
                  settings: FeatureSettings, source: tuple[list[SpatialAutoencoder], dict[str, Any]] | None,
                  ) -> tuple[list[SpatialAutoencoder], dict[str, Any]]:
    """One spatial autoencoder per camera (Sec. 6.2), trained on its frames, or the ``--encoder``'s;
    with their training histories."""
    if source is not None:
        return source[0], source[1].get("training", {}).get("history", {})
    architecture = dataclasses.replace(settings.autoencoder, image_size=image_size)
    models, histories = [], {}
    for c, camera in enumerate(cameras):
        # Camera c's autoencoder is seeded with seed + c: one camera trains exactly as alone.
        model, history = train_autoencoder(frames[camera], architecture, settings.seed + c, settings.training)
        models.append(model)
        histories[camera] = history.to_json()
    return models, histories


def _prune(models: list[SpatialAutoencoder], cameras: list[str], frames: dict[str, list[np.ndarray]],
           lengths: list[int], settings: FeatureSettings) -> tuple[dict[str, np.ndarray], np.ndarray, list[Any]]:
    """Every camera's frames stacked, all its feature points on them and their pruning, camera by camera."""
    k = models[0].settings.points
    all_points = encoder_from_model(models, np.ones(k * len(models), dtype=bool), {}, cameras)
    stacked = {camera: np.concatenate(frames[camera]) for camera in cameras}
    points, presence = all_points.encode_with_presence([stacked[c] for c in cameras])
    pruning = [prune_points(points[:, c * k : (c + 1) * k], presence[:, c * k : (c + 1) * k], lengths,
                            settings.pruning) for c in range(len(cameras))]
    return stacked, points, pruning


def _training_record(dataset: Path, settings: FeatureSettings, histories: dict[str, Any], pruned: np.ndarray,
                     reasons: dict[int, str], statistics: dict[str, Any], lengths: list[int]) -> dict[str, Any]:
    """What config.json keeps of a training run: histories, settings, data and the pruning's verdicts."""
    return {"history": histories, "settings": config.to_dict(settings), "dataset": str(dataset),
            "pruning": {"kept": [int(i) for i in np.flatnonzero(pruned)],
                        "dropped": {str(i): r for i, r in sorted(reasons.items()) if not pruned[i]},
                        "cameras": statistics},
            "frames": int(sum(lengths)), "episodes": len(lengths)}


def _write_outputs(directory: Path, ds: Any, frames: dict[str, list[np.ndarray]], stacked: dict[str, np.ndarray],
                   models: list[SpatialAutoencoder], encoder: FeatureEncoder, histories: dict[str, Any],
                   points: np.ndarray, settings: FeatureSettings, cameras: list[str]) -> None:
    """encoder.safetensors + config.json, features.parquet (through FeatureTracker), the curve, the
    overlay (the first camera's frames and points)."""
    save_encoder(directory, models, encoder.kept, encoder.meta, cameras, encoder.tracking)
    dt = 1.0 / ds.fps
    tracker = FeatureTracker(encoder, dt)
    cols: dict[str, list[np.ndarray]] = {k: [] for k in ("index", "ep", "frame", "pts", "vel")}
    for i in tqdm(range(len(frames[cameras[0]])), desc="features: episodes", unit="ep", leave=False):
        tracker.reset()
        p, v = tracker.track_all([frames[c][i] for c in cameras])
        n = len(p)
        row = ds.episode_index[i]
        cols["index"].append(int(row["dataset_from_index"]) + np.arange(n))
        cols["ep"].append(np.full(n, int(row["episode_index"])))
        cols["frame"].append(np.arange(n))
        cols["pts"].append(p)
        cols["vel"].append(v)
    table = features_table(*(np.concatenate(cols[k]) for k in ("index", "ep", "frame", "pts", "vel")),
                           encoder.kept_coordinates)
    import pyarrow.parquet as pq

    pq.write_table(table, directory / FEATURES_FILE)
    write_training_curve(directory / CURVE_FILE, histories, f"spatial autoencoder, camera {', '.join(cameras)}")
    k = models[0].settings.points
    first = stacked[cameras[0]]
    n = min(settings.overlay_max_frames, len(points))
    pixels = feature_pixels(points[:n, :k], models[0].settings.image_size, first.shape[1:3])
    write_overlay(directory / OVERLAY_FILE, list(first[:n]), list(pixels), encoder.kept[:k], ds.fps)


def write_feature_dataset(dataset: Path | str, features: Path | str, output: Path | str) -> Path:
    """``features --write-dataset OUT``: a copy of ``dataset`` with the kept points and velocities
    of the features folder as ``observation.environment_state``, its coordinates named
    ``p0_x, p0_y, p1_x, …`` then ``p0_vx, p0_vy, …`` (p<n> the n-th kept point, in the order of
    config.json ``kept``: camera by camera, as in ``--camera``)."""
    from gcl.datasets.feature_dataset import write_feature_dataset as write
    from gcl.perception.artifacts import read_features

    episodes = read_features(features)
    kept = len(read_config(Path(features))["kept"])
    points = [f"p{n}_{a}" for n in range(kept) for a in ("x", "y")]
    velocities = [f"p{n}_{a}" for n in range(kept) for a in ("vx", "vy")]
    out = write(dataset, output, episodes, points, velocities)
    log(f"features: wrote {out} ({ENV_STATE_KEY}: {2 * kept} points and {2 * kept} velocities)")
    return out
