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
from gcl.datasets.lerobot_io import IMAGE_PREFIX, load_dataset
from gcl.errors import UserError
from gcl.files import staged_directory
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
    save_encoder,
)
from gcl.perception.model import SpatialAutoencoder
from gcl.perception.pruning import prune_points
from gcl.perception.settings import FeatureSettings, check_image_size, feature_pixels
from gcl.perception.tracker import FeatureTracker
from gcl.perception.training import train_autoencoder


def resolve_camera(root: Path, cameras: list[str], info: dict[str, Any], wanted: str | None, preferred: str | None) -> str:
    """The camera to use: ``wanted`` (with or without the observation.images. prefix), else
    ``preferred`` if the dataset has it, else the first; UserError listing the cameras."""
    if not cameras:
        images = [k for k, v in info.get("features", {}).items() if v.get("dtype") == "image"]
        extra = f" (image features {', '.join(images)} are not supported; store frames as video)" if images else ""
        raise UserError(f"{root}: meta/info.json: features: no video camera feature{extra}")
    if wanted is None:
        return preferred if preferred in cameras else cameras[0]
    name = wanted[len(IMAGE_PREFIX):] if wanted.startswith(IMAGE_PREFIX) else wanted
    if name not in cameras:
        raise UserError(f"{root}: --camera {wanted}: no such camera (have {', '.join(cameras)})")
    return name


def _check_encoder_takes(directory: Path, encoder_size: tuple[int, int], frame_size: tuple[int, int],
                         requested: tuple[int, int] | None, where: str) -> None:
    """With --encoder the input size is the encoder's: a different --image-size or frame aspect
    ratio is a UserError."""
    if requested is not None and tuple(requested) != tuple(encoder_size):
        raise UserError(
            f"{directory}: features.autoencoder.image_size {requested[0]}x{requested[1]}: the encoder takes "
            f"{encoder_size[0]}x{encoder_size[1]}"
        )
    r_enc, r_frame = encoder_size[1] / encoder_size[0], frame_size[1] / frame_size[0]
    if abs(r_enc / r_frame - 1.0) > 0.01:
        raise UserError(
            f"{where}: frame size {frame_size[0]}x{frame_size[1]}: aspect ratio differs from the encoder's "
            f"{encoder_size[0]}x{encoder_size[1]} ({directory})"
        )


def extract_features(dataset: Path | str, output: Path | str, settings: FeatureSettings, *,
                     in_place: bool = False) -> dict[str, Any]:
    """Run the features stage: ``output`` must not exist; it is created complete or not at all
    (``in_place`` as in :func:`gcl.files.staged_directory`).

    Returns a summary dict (camera, image size, kept points and reasons for dropped ones, losses).
    """
    with staged_directory(output, in_place=in_place) as target:
        return _extract(Path(dataset), target, settings)


def _extract(dataset: Path, output: Path, settings: FeatureSettings) -> dict[str, Any]:
    start = time.perf_counter()
    ds = load_dataset(dataset)
    source = load_autoencoder(settings.encoder) if settings.encoder is not None else None
    camera = resolve_camera(dataset, ds.cameras, ds.info, settings.camera,
                            source[1].get("camera") if source else None)
    where = f"{dataset}: {IMAGE_PREFIX}{camera}"
    shape = ds.info["features"][IMAGE_PREFIX + camera]["shape"]
    frame_size = (int(shape[0]), int(shape[1]))
    if source is not None:
        _check_encoder_takes(settings.encoder, source[0].settings.image_size, frame_size,
                             settings.autoencoder.image_size, where)
    else:
        check_image_size(settings.autoencoder.image_size or frame_size, where)
    frames = ds.load_frames(camera)
    lengths = [len(f) for f in frames]
    if sum(lengths) == 0:
        raise UserError(f"{where}: no frames")
    dt = 1.0 / ds.fps

    if source is None:
        architecture = dataclasses.replace(settings.autoencoder,
                                           image_size=settings.autoencoder.image_size or frame_size)
        model, history = train_autoencoder(frames, architecture, settings.seed, settings.training)
        history_json = history.to_json()
    else:
        model, history_json = source[0], source[1].get("training", {}).get("history", {})
    all_points = encoder_from_model(model, np.ones(model.settings.points, dtype=bool), {})
    stacked = np.concatenate(frames)
    points, presence = all_points.encode_with_attention(stacked)
    pruning = prune_points(points, presence, lengths, settings.pruning)
    if source is None:
        kept = pruning.kept
        training = {"history": history_json, "settings": config.to_dict(settings), "dataset": str(dataset),
                    "pruning": pruning.to_json(), "frames": int(sum(lengths)), "episodes": len(frames)}
    else:
        kept = kept_mask(source[1], model.settings.points, settings.encoder)
        training = source[1].get("training", {})
    meta = {
        "camera": camera, "fps": ds.fps, "dt": dt, "frame_size": list(frame_size), "training": training,
        "applied_to": {"dataset": str(dataset), "encoder": None if source is None else str(settings.encoder),
                       "statistics": pruning.to_json(), "frames": int(sum(lengths))},
        "package_version": gcl.__version__,
    }
    encoder = encoder_from_model(model, kept, meta)

    output.mkdir()
    _write_outputs(output, ds, frames, stacked, model, encoder, history_json, points, settings, camera)
    dropped = {int(i): r for i, r in pruning.reasons.items() if not pruning.kept[i]}
    return {
        "camera": camera,
        "image_size": list(model.settings.image_size),
        "points": model.settings.points,
        "kept": encoder.kept_indices,
        "kept_feature_names": point_names(encoder.kept_indices),
        "dropped": dropped if source is None else {},
        "trained": source is None,
        "encoder": None if source is None else str(settings.encoder),
        "episodes": len(frames),
        "frames": int(sum(lengths)),
        "fps": ds.fps,
        "reconstruction_first_epoch": history_json["reconstruction"][0] if history_json.get("reconstruction") else None,
        "reconstruction_last_epoch": history_json["reconstruction"][-1] if history_json.get("reconstruction") else None,
        "seconds": time.perf_counter() - start,
    }


def _write_outputs(directory: Path, ds: Any, frames: list[np.ndarray], stacked: np.ndarray,
                   model: SpatialAutoencoder, encoder: FeatureEncoder, history: dict[str, list[float]],
                   points: np.ndarray, settings: FeatureSettings, camera: str) -> None:
    """encoder.safetensors + config.json, features.parquet (through FeatureTracker), the curve, the overlay."""
    save_encoder(directory, model, encoder.kept, encoder.meta)
    dt = 1.0 / ds.fps
    tracker = FeatureTracker(encoder, dt)
    cols: dict[str, list[np.ndarray]] = {k: [] for k in ("index", "ep", "frame", "pts", "vel")}
    for i, ep_frames in enumerate(tqdm(frames, desc="features: episodes", unit="ep", leave=False)):
        tracker.reset()
        p, v = tracker.track_all(ep_frames)
        row = ds.episode_index[i]
        cols["index"].append(int(row["dataset_from_index"]) + np.arange(len(ep_frames)))
        cols["ep"].append(np.full(len(ep_frames), int(row["episode_index"])))
        cols["frame"].append(np.arange(len(ep_frames)))
        cols["pts"].append(p)
        cols["vel"].append(v)
    table = features_table(*(np.concatenate(cols[k]) for k in ("index", "ep", "frame", "pts", "vel")),
                           encoder.kept_coordinates)
    import pyarrow.parquet as pq

    pq.write_table(table, directory / FEATURES_FILE)
    write_training_curve(directory / CURVE_FILE, history, f"spatial autoencoder, camera {camera}")
    n = min(settings.overlay_max_frames, len(points))
    pixels = feature_pixels(points[:n], model.settings.image_size, stacked.shape[1:3])
    write_overlay(directory / OVERLAY_FILE, list(stacked[:n]), list(pixels), encoder.kept, ds.fps)
