"""Settings of the deep spatial autoencoder (Finn et al. 2016, "Deep Spatial Autoencoders for
Visuomotor Learning", Sec. IV) and of the ``features`` stage."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gcl import config
from gcl.config import check, parse_image_size, setting, table
from gcl.errors import UserError

#: Kernel sizes and the stride of the first layer, as in the paper's encoder.
CONV_KERNELS: tuple[int, int, int] = (7, 5, 5)
CONV1_STRIDE: int = 2
#: Smallest side of the last convolution's feature map: the 3x3 presence window must fit.
MIN_FEATURE_MAP: int = 3


def feature_map_size(image_size: tuple[int, int]) -> tuple[int, int]:
    """Side lengths of the last convolution's output for an input of ``image_size`` (h, w)."""
    k1, k2, k3 = CONV_KERNELS

    def side(n: int) -> int:
        return (n - k1) // CONV1_STRIDE + 1 - (k2 - 1) - (k3 - 1)

    return side(image_size[0]), side(image_size[1])


def feature_pixels(points, image_size: tuple[int, int], frame_size: tuple[int, int]):
    """Map feature points (..., 2) in [-1, 1] (cell centres of the last feature map) to pixel
    coordinates (x, y) in a frame of ``frame_size`` (h, w) that was resized to ``image_size``.

    A last-map cell m is centred on input pixel ``offset + stride * m`` (the receptive field centre).
    """
    import numpy as np

    k1, k2, k3 = CONV_KERNELS
    offset = (k1 - 1) / 2 + CONV1_STRIDE * ((k2 - 1) / 2 + (k3 - 1) / 2)
    fh, fw = feature_map_size(image_size)
    p = np.asarray(points, dtype=np.float64)
    u = offset + CONV1_STRIDE * (p[..., 0] + 1.0) / 2.0 * (fw - 1)
    v = offset + CONV1_STRIDE * (p[..., 1] + 1.0) / 2.0 * (fh - 1)
    sx, sy = frame_size[1] / image_size[1], frame_size[0] / image_size[0]
    return np.stack([(u + 0.5) * sx - 0.5, (v + 0.5) * sy - 0.5], axis=-1)


def min_image_side() -> int:
    """Smallest input side the encoder takes (its last feature map is at least MIN_FEATURE_MAP)."""
    n = 1
    while min(feature_map_size((n, n))) < MIN_FEATURE_MAP:
        n += 1
    return n


def check_image_size(image_size: tuple[int, int], where: str) -> None:
    """Raise UserError when the encoder cannot take frames of ``image_size``."""
    h, w = image_size
    if min(feature_map_size((h, w))) < MIN_FEATURE_MAP:
        raise UserError(
            f"{where}: image size {h}x{w}: too small for the encoder (each side must be at least {min_image_side()})"
        )


def downsampled_size(image_size: tuple[int, int], scale: float = 0.25) -> tuple[int, int]:
    """The decoder's target size: ``image_size * scale``, at least 4x4 (paper: 240x240 -> 60x60)."""
    return max(4, int(image_size[0] * scale)), max(4, int(image_size[1] * scale))


READOUTS = ("expectation", "peak")


@dataclass(frozen=True)
class AutoencoderSettings:
    """Architecture (``[features.autoencoder]``): conv 64@7x7/2 -> 32@5x5 -> K@5x5 (ReLU), spatial soft
    arg-max with a learned temperature, one linear decoder layer to a downsampled grayscale image
    (paper: 240x240 -> 60x60)."""

    image_size: tuple[int, int] | None = setting(None, parse=parse_image_size, metavar="HxW",
                                                 help="encoder input size (none: the dataset's frames)")
    points: int = setting(16, low=1, high=4096, help="feature points K (softmax channels) before pruning")
    channels: tuple[int, int] = setting((64, 32), low=1, help="widths of the first two convolutions")
    batch_norm: bool = setting(True, help="batch norm after each convolution (sharper points sooner on small images)")
    temperature: float = setting(0.05, above=0, help="initial value of the learned softmax temperature α; lower "
                                 "sharpens the points (a small object gets a point of its own) and keeps more of them")
    decoder_scale: float = setting(0.25, above=0, high=1, help="decoder target size / encoder input size (paper: "
                                   "240 -> 60); larger keeps small objects visible to the loss")
    readout: str = setting("peak", choices=READOUTS, help="how a trained encoder reads each point from its softmax "
                           "for the features written and the live tracker: peak (the highest cell, placed between "
                           "cells by a parabola through its neighbours' logits: it moves smoothly where a sharp "
                           "learned α makes the soft arg-max step from cell to cell; docs/tuning.md) or expectation "
                           "(the paper's soft arg-max, as trained)")

    def __post_init__(self) -> None:
        check(self)

    def resolved_decoder_size(self) -> tuple[int, int]:
        if self.image_size is None:
            raise UserError("autoencoder: image_size: not resolved (the features stage sets it from the dataset)")
        return downsampled_size(self.image_size, self.decoder_scale)

    def to_json(self) -> dict[str, Any]:
        """The settings and, for readers, the decoder size they give."""
        return config.to_dict(self) | {"decoder_size": list(self.resolved_decoder_size())}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "AutoencoderSettings":
        if "decoder_scale" not in d:
            raise UserError("autoencoder settings: decoder_scale: missing (an encoder of an older gcl-pipeline; "
                            "train it again)")
        return config.build(cls, {k: v for k, v in d.items() if k != "decoder_size"}, "autoencoder")


@dataclass(frozen=True)
class AutoencoderTraining:
    """Optimisation (``[features.training]``) of L_DSAE = sum_t ||I_down,t - h_dec(f_t)||^2 + w_slow g_slow(f_t)."""

    epochs: int = setting(50, low=1, high=100_000, help="training epochs")
    batch_size: int = setting(8, low=1, high=65_536, help="frames per step (on small datasets the step count "
                              "is what matters)")
    lr: float = setting(1e-3, above=0, help="Adam learning rate of the autoencoder")
    slowness_weight: float = setting(1.0, low=0, help="weight of g_slow, the penalty on feature-point "
                                     "accelerations (0 turns it off)")
    window: int = setting(4, low=3, high=1024, help="consecutive frames of one episode per sample (g_slow needs 3)")
    validation_fraction: float = setting(0.1, low=0, high=0.5, help="fraction of the frames held out of training "
                                         "(whole windows, chosen by the seed) for the validation loss; 0: none")

    def __post_init__(self) -> None:
        check(self)


@dataclass(frozen=True)
class PruningSettings:
    """Which feature points to keep (``[features.pruning]``; Finn et al. 2016, Sec. IV-B): present
    (softmax mass near the expected point) and consistent (the track is predicted from its past by
    constant velocity) on the training frames, at most ``max_kept`` of them (docs/design.md §3)."""

    presence_threshold: float = setting(0.5, low=0, high=1, help="softmax mass in the 3x3 cells around the "
                                        "expected point that counts as present")
    min_present_fraction: float = setting(0.6, low=0, high=1, help="of the training frames on which a point is present")
    max_prediction_error: float = setting(1.0, above=0, help="constant-velocity prediction MSE / track variance")
    min_std: float = setting(1e-3, low=0, help="a point that moves less (in [-1, 1] units) carries no information")
    max_duplicate_distance: float = setting(0.05, low=0, help="two kept points whose tracks stay this close "
                                            "(RMS distance over the training frames, in [-1, 1] units) are one: "
                                            "the more consistent is kept; 0 keeps duplicates")
    min_kept: int = setting(1, low=0, help="if fewer pass, keep the best-scoring ones and say so")
    max_kept: int = setting(4, low=0, help="keep at most this many of the points that pass (per camera): "
                            "first those that carry the condition (min_start_ratio), then the least noisy; 0: no cap")
    min_start_ratio: float = setting(1.0, low=0, help="a point whose first-frame position spreads over the demos by "
                                     "at least this many times its frame-to-frame noise (variance over the "
                                     "episodes / constant-velocity prediction MSE) carries the condition: "
                                     "ranked first and never dropped as absent; 0: no such point")

    def __post_init__(self) -> None:
        check(self)
        if 0 < self.max_kept < self.min_kept:
            raise UserError(f"pruning: max_kept {self.max_kept} < min_kept {self.min_kept}")


@dataclass(frozen=True)
class TrackingSettings:
    """The Kalman filter over the feature points (``[features.tracking]``; Finn et al. 2016, Sec. IV-B):
    per coordinate a constant-velocity state (position, velocity) with white-noise acceleration,
    the encoder's point as the measurement, skipped while the point's presence is below the gate.
    The same filter gives the demo features and the live ones."""

    kalman: bool = setting(True, help="filter the points (off: raw points, finite-difference velocities)")
    process_noise: float = setting(4.0, above=0, help="std of the white-noise acceleration σ_a ([-1, 1] units/s²); "
                                   "larger follows fast motion sooner, smaller smooths more")
    measurement_noise: float = setting(0.01, above=0, help="std σ_z of a measured point ([-1, 1] units)")
    initial_velocity_std: float = setting(0.5, low=0, help="std of the velocity before the first update "
                                          "([-1, 1] units/s; the first frame sets the position)")
    presence_gate: float = setting(0.5, low=0, high=1, help="presence below which a point counts as absent: its "
                                   "measurement is skipped and the prediction held (0: never)")

    def __post_init__(self) -> None:
        check(self)


@dataclass(frozen=True)
class FeatureSettings:
    """Settings of the ``features`` stage (``gcl-pipeline features``)."""

    cameras: list[str] | None = setting(None, flag="camera", repeat=True, metavar="NAME",
                                        help="camera to use (repeatable: points per camera, concatenated in the "
                                        "order given; none: the dataset's first)")
    encoder: Path | None = setting(None, metavar="DIR", help="apply the encoder of this features folder, no training")
    write_dataset: Path | None = setting(None, metavar="OUT", help="also write a copy of the dataset with "
                                         "the kept points and their velocities as observation.environment_state "
                                         "(lerobot's ENV feature), with lerobot's dataset tools")
    seed: int = setting(0, help="random seed of the autoencoder's weights and batches")
    overlay_max_frames: int = setting(600, low=1, high=1_000_000, help="frames in overlay.mp4")
    autoencoder: AutoencoderSettings = table(AutoencoderSettings, help="the autoencoder")
    training: AutoencoderTraining = table(AutoencoderTraining, help="its training")
    pruning: PruningSettings = table(PruningSettings, help="which points to keep")
    tracking: TrackingSettings = table(TrackingSettings, help="the Kalman filter over the kept points")

    def __post_init__(self) -> None:
        check(self)
