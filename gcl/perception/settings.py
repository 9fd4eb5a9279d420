"""Settings of the deep spatial autoencoder (Finn et al. 2016, "Deep Spatial Autoencoders for
Visuomotor Learning", Sec. IV) and of the ``features`` stage."""

from __future__ import annotations

import math
import re
from dataclasses import MISSING, asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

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


def parse_image_size(text: str | tuple[int, int] | list[int] | None) -> tuple[int, int] | None:
    """Parse ``"HxW"`` (or a pair) into (h, w); ``None`` stays ``None``."""
    if text is None:
        return None
    if isinstance(text, (tuple, list)):
        if len(text) != 2:
            raise UserError(f"--image-size: expected HxW, got {text!r}")
        h, w = int(text[0]), int(text[1])
    else:
        m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", str(text))
        if m is None:
            raise UserError(f"--image-size: expected HxW (e.g. 64x64), got {text!r}")
        h, w = int(m.group(1)), int(m.group(2))
    if h <= 0 or w <= 0:
        raise UserError(f"--image-size: sides must be positive, got {h}x{w}")
    return h, w


def downsampled_size(image_size: tuple[int, int], scale: float = 0.25) -> tuple[int, int]:
    """The decoder's target size: ``image_size * scale``, at least 4x4 (paper: 240x240 -> 60x60)."""
    return max(4, int(image_size[0] * scale)), max(4, int(image_size[1] * scale))


@dataclass(frozen=True)
class AutoencoderSettings:
    """Architecture: conv 64@7x7/2 -> 32@5x5 -> K@5x5 (ReLU), spatial soft arg-max with a learned
    temperature, one linear decoder layer to a downsampled grayscale image (paper: 240x240 -> 60x60)."""

    image_size: tuple[int, int]
    points: int = 16
    channels: tuple[int, int] = (64, 32)
    batch_norm: bool = True  # as gorosgobe/dsae-torch; sharper feature points sooner on small images
    decoder_size: tuple[int, int] | None = None  # None: image_size / 4, as 240 -> 60 in the paper
    # Initial value of the learned softmax temperature alpha. On reach_visual (demo settings, 4 demos)
    # 0.1 left no kept point on the target disk in 3 of 8 runs (best |corr| 0.76-0.85) and 0.05 kept
    # one at >= 0.993 for 8 of 8 seeds (benchmarks/reach_visual_features.py --temperature), but 0.05
    # also keeps more points (seed 0: 11 instead of 4) and the demo's GCL policy then fell from 100%
    # to 50% success (one run each), so the default stays 0.1 until the cost copes with them.
    temperature: float = 0.1

    def resolved_decoder_size(self) -> tuple[int, int]:
        if self.decoder_size is not None:
            return tuple(self.decoder_size)  # type: ignore[return-value]
        return downsampled_size(self.image_size)

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["decoder_size"] = list(self.resolved_decoder_size())
        d["image_size"] = list(self.image_size)
        d["channels"] = list(self.channels)
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "AutoencoderSettings":
        return cls(
            image_size=tuple(d["image_size"]),
            points=int(d["points"]),
            channels=tuple(d["channels"]),
            batch_norm=bool(d["batch_norm"]),
            decoder_size=tuple(d["decoder_size"]),
            temperature=float(d["temperature"]),
        )


@dataclass(frozen=True)
class TrainSettings:
    """Optimisation of L_DSAE = sum_t ||I_down,t - h_dec(f_t)||^2 + w_slow * g_slow(f_t)."""

    epochs: int = 50
    batch_size: int = 8  # frames per step: on small datasets the step count is what matters
    lr: float = 1e-3
    slowness_weight: float = 1.0
    window: int = 4  # consecutive frames of one episode per sample: g_slow needs at least 3


@dataclass(frozen=True)
class PruningSettings:
    """Which feature points to keep: present (softmax mass near the expected point) and consistent
    (the track is predicted from its past by constant velocity) on the training frames."""

    presence_threshold: float = 0.5  # softmax mass in the 3x3 cells around the expected point
    min_present_fraction: float = 0.6  # of the training frames on which a point is present
    max_prediction_error: float = 1.0  # constant-velocity prediction MSE / track variance
    min_std: float = 1e-3  # a point that never moves (in [-1, 1] units) carries no information
    min_kept: int = 1  # if fewer pass, keep the best-scoring ones and say so


def _number(value: Any, name: str) -> float:
    """``value`` as a float; UserError naming the setting for a non-number (e.g. a TOML string)."""
    flag = name if name == "temperature" else f"--{name}"  # temperature has no flag (TOML only)
    if isinstance(value, bool):
        raise UserError(f"{flag}: expected a number, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise UserError(f"{flag}: expected a number, got {value!r}") from None


@dataclass(frozen=True)
class FeatureSettings:
    """Settings of the ``features`` stage (``gcl-pipeline features``)."""

    camera: str | None = None
    points: int = 16
    epochs: int = 50
    batch_size: int = 8  # frames per step: on small datasets the step count is what matters
    image_size: tuple[int, int] | None = None
    encoder: Path | None = None
    seed: int = 0
    slowness_weight: float = 1.0
    lr: float = 1e-3
    channels: tuple[int, int] = (64, 32)
    batch_norm: bool = True
    temperature: float = 0.1  # initial softmax temperature (see AutoencoderSettings)
    decoder_scale: float = 0.25  # decoder target size / encoder image size (paper: 240 -> 60)
    pruning: PruningSettings = field(default_factory=PruningSettings)
    overlay_max_frames: int = 600

    def __post_init__(self) -> None:
        for f in fields(self):  # a None from an unset flag means the default
            if getattr(self, f.name) is None and f.default is not None and f.default is not MISSING:
                object.__setattr__(self, f.name, f.default)
        object.__setattr__(self, "image_size", parse_image_size(self.image_size))
        if self.encoder is not None:
            object.__setattr__(self, "encoder", Path(self.encoder))
        object.__setattr__(self, "channels", tuple(int(c) for c in self.channels))
        if self.pruning is None:
            object.__setattr__(self, "pruning", PruningSettings())
        elif isinstance(self.pruning, dict):
            object.__setattr__(self, "pruning", PruningSettings(**self.pruning))
        if not 0.0 < _number(self.decoder_scale, "decoder-scale") <= 1.0:
            raise UserError(f"--decoder-scale: must be in (0, 1], got {self.decoder_scale}")
        lr, slow = _number(self.lr, "lr"), _number(self.slowness_weight, "slowness-weight")
        if not (math.isfinite(lr) and lr > 0.0):
            raise UserError(f"--lr: must be a positive number, got {self.lr}")
        if not (math.isfinite(slow) and slow >= 0.0):
            raise UserError(f"--slowness-weight: must be a finite number >= 0, got {self.slowness_weight}")
        temperature = _number(self.temperature, "temperature")
        if not (math.isfinite(temperature) and temperature > 0.0):
            raise UserError(f"temperature: must be a positive number, got {self.temperature}")
        for name in ("points", "epochs", "batch_size"):
            if int(getattr(self, name)) < 1:
                raise UserError(f"--{name.replace('_', '-')}: must be at least 1, got {getattr(self, name)}")

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "FeatureSettings":
        """Build from a settings dict (CLI / TOML); unknown keys are a UserError."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise UserError(f"features settings: unknown key(s) {', '.join(unknown)}")
        return cls(**{k: v for k, v in d.items() if v is not None})  # None: the default

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["encoder"] = None if self.encoder is None else str(self.encoder)
        d["image_size"] = None if self.image_size is None else list(self.image_size)
        d["channels"] = list(self.channels)
        return d

    def autoencoder_settings(self, image_size: tuple[int, int]) -> AutoencoderSettings:
        return AutoencoderSettings(
            image_size=image_size,
            points=self.points,
            channels=self.channels,
            batch_norm=self.batch_norm,
            temperature=self.temperature,
            decoder_size=downsampled_size(image_size, self.decoder_scale),
        )

    def train_settings(self) -> TrainSettings:
        return TrainSettings(
            epochs=self.epochs, batch_size=self.batch_size, lr=self.lr, slowness_weight=self.slowness_weight
        )
