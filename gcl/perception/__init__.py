"""gcl.perception: deep spatial autoencoder feature points from camera frames (Finn et al. 2016).

Public API: :class:`SpatialSoftmax`, :class:`SpatialAutoencoder`, :func:`train_autoencoder`,
:func:`g_slow`, :func:`prune_points`, :class:`FeatureEncoder`, :func:`save_encoder`,
:func:`load_feature_encoder` (alias :func:`load_encoder`), :class:`FeatureTracker`, and the
``features`` stage body :func:`extract_features` with :func:`read_features`.

A features directory holds ``encoder.safetensors`` (all autoencoder weights), ``config.json``
(``format``, ``autoencoder`` settings, ``image_size`` [H, W] the encoder takes, ``frame_size`` of the
dataset frames, ``camera``, ``fps``, ``dt``, ``kept`` point indices, ``kept_feature_names``,
``training``: history, settings and ``pruning`` with the reason for each dropped point),
``features.parquet`` (``index``, ``episode_index``, ``frame_index``, ``feature_points`` and
``feature_velocities`` as 2K float64 (x0, y0, x1, y1, ...) in [-1, 1] and per second, ``kept`` a
(2K,) bool mask over them), ``training_curve.png`` and ``overlay.mp4``.
"""

from gcl.perception.artifacts import read_features
from gcl.perception.encoder import FeatureEncoder, load_encoder, load_feature_encoder, save_encoder
from gcl.perception.losses import g_slow, reconstruction_error
from gcl.perception.model import SpatialAutoencoder, SpatialEncoder, SpatialSoftmax
from gcl.perception.pruning import PruningResult, prune_points
from gcl.perception.settings import (
    AutoencoderSettings,
    FeatureSettings,
    PruningSettings,
    TrainSettings,
    parse_image_size,
)
from gcl.perception.stage import extract_features
from gcl.perception.tracker import FeatureTracker, finite_difference
from gcl.perception.training import TrainingHistory, train_autoencoder

__all__ = [
    "AutoencoderSettings",
    "FeatureEncoder",
    "FeatureSettings",
    "FeatureTracker",
    "PruningResult",
    "PruningSettings",
    "SpatialAutoencoder",
    "SpatialEncoder",
    "SpatialSoftmax",
    "TrainSettings",
    "TrainingHistory",
    "extract_features",
    "finite_difference",
    "g_slow",
    "load_encoder",
    "load_feature_encoder",
    "parse_image_size",
    "prune_points",
    "read_features",
    "reconstruction_error",
    "save_encoder",
    "train_autoencoder",
]
