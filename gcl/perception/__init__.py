"""gcl.perception: deep spatial autoencoder feature points from camera frames (Finn et al. 2016).

Public API: :class:`SpatialSoftmax`, :class:`SpatialAutoencoder`, :func:`train_autoencoder`,
:func:`g_slow`, :func:`prune_points`, :class:`FeatureEncoder`, :func:`save_encoder`,
:func:`load_feature_encoder`, :class:`ConstantVelocityKalman`, :class:`FeatureTracker` and
:func:`read_features`. The ``features`` stage body that writes a features directory is
:func:`gcl.pipelines.features.extract_features`.

A features directory holds ``encoder.safetensors`` (all autoencoder weights, camera c's under
``camera{c}.``), ``config.json`` (``format``, ``cameras`` in point order and ``camera`` the first,
``autoencoder`` settings, ``image_size`` [H, W] the encoder takes, ``frame_size`` / ``frame_sizes``
of the dataset frames, ``fps``, ``dt``, ``kept`` point indices (camera c's point i is c*K + i),
``kept_feature_names``, ``tracking``: the Kalman filter settings, ``training``: per-camera history
(training and held-out losses), settings and ``pruning`` with the reason for each dropped point),
``features.parquet`` (``index``, ``episode_index``, ``frame_index``, ``feature_points`` and
``feature_velocities`` as 2CK float64 (x0, y0, x1, y1, ...) in [-1, 1] and per second, Kalman
filtered, ``kept`` a (2CK,) bool mask over them), ``training_curve.png`` and ``overlay.mp4``.

Names load on first use (PEP 562), so importing :mod:`gcl.perception.settings` does not import torch.
"""

from __future__ import annotations

from gcl.lazy import lazy_names

_WHERE = {
    "read_features": "gcl.perception.artifacts",
    **dict.fromkeys(("FeatureEncoder", "load_feature_encoder", "save_encoder"),
                    "gcl.perception.encoder"),
    **dict.fromkeys(("g_slow", "reconstruction_error"), "gcl.perception.losses"),
    **dict.fromkeys(("SpatialAutoencoder", "SpatialEncoder", "SpatialSoftmax"), "gcl.perception.model"),
    **dict.fromkeys(("PruningResult", "prune_points"), "gcl.perception.pruning"),
    **dict.fromkeys(("AutoencoderSettings", "AutoencoderTraining", "FeatureSettings", "PruningSettings",
                     "TrackingSettings"), "gcl.perception.settings"),
    **dict.fromkeys(("ConstantVelocityKalman", "FeatureTracker", "finite_difference"), "gcl.perception.tracker"),
    **dict.fromkeys(("TrainingHistory", "train_autoencoder"), "gcl.perception.training"),
}

__all__ = sorted(_WHERE)
__getattr__, __dir__ = lazy_names(__name__, _WHERE)
