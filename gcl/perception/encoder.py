"""The trained feature encoder as used downstream: frames -> feature points, the kept set from
pruning, and its files (weights in safetensors, metadata in JSON)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from gcl.errors import UserError
from gcl.files import read_arrays, read_json, write_arrays, write_json
from gcl.perception.frames import prepare_frames, to_input
from gcl.perception.model import SpatialAutoencoder, SpatialEncoder
from gcl.perception.settings import AutoencoderSettings

WEIGHTS_FILE = "encoder.safetensors"
CONFIG_FILE = "config.json"
FORMAT = "gcl.perception/spatial-autoencoder/1"


def presence(points: torch.Tensor, attention: torch.Tensor) -> torch.Tensor:
    """Feature presence (Finn et al. 2016, Sec. IV-B): softmax mass in the 3x3 cells around the
    cell nearest each expected point. points (B,K,2) in [-1,1], attention (B,K,h,w) -> (B,K)."""
    b, k, h, w = attention.shape
    window_mass = F.avg_pool2d(attention, 3, stride=1, padding=1, count_include_pad=True) * 9.0
    col = ((points[..., 0] + 1.0) * 0.5 * (w - 1)).round().clamp(0, w - 1).long()
    row = ((points[..., 1] + 1.0) * 0.5 * (h - 1)).round().clamp(0, h - 1).long()
    flat = window_mass.reshape(b, k, h * w)
    return flat.gather(2, (row * w + col).unsqueeze(-1)).squeeze(-1)


def point_names(indices: list[int] | np.ndarray) -> list[str]:
    """Names of the coordinates of the given points, in feature-vector order: fp{i}_x, fp{i}_y."""
    return [f"fp{i}_{a}" for i in indices for a in ("x", "y")]


@dataclass
class FeatureEncoder:
    """Encoder half of a trained spatial autoencoder plus the kept point set (pruning)."""

    settings: AutoencoderSettings
    module: SpatialEncoder
    kept: np.ndarray  # (K,) bool
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.module.eval()
        self.kept = np.asarray(self.kept, dtype=bool)
        if self.kept.shape != (self.settings.points,):
            raise ValueError(f"kept mask must have shape ({self.settings.points},), got {self.kept.shape}")

    @property
    def image_size(self) -> tuple[int, int]:
        return tuple(self.settings.image_size)  # type: ignore[return-value]

    @property
    def points(self) -> int:
        return self.settings.points

    @property
    def kept_indices(self) -> list[int]:
        return [int(i) for i in np.flatnonzero(self.kept)]

    @property
    def kept_coordinates(self) -> np.ndarray:
        """(2K,) bool mask over the flattened (x0, y0, x1, y1, ...) feature vector."""
        return np.repeat(self.kept, 2)

    @torch.no_grad()
    def encode_with_attention(self, frames: np.ndarray, batch: int = 256) -> tuple[np.ndarray, np.ndarray]:
        """All K points (N,K,2) float64 and their presence (N,K) for uint8 frames (N,H,W,3)."""
        pts, pres = [], []
        for s in range(0, len(frames), batch):
            x = to_input(prepare_frames(frames[s : s + batch], self.image_size))
            p, att = self.module(x)
            pts.append(p.double().numpy())
            pres.append(presence(p, att).double().numpy())
        if not pts:
            return np.zeros((0, self.points, 2)), np.zeros((0, self.points))
        return np.concatenate(pts), np.concatenate(pres)

    def encode(self, frames: np.ndarray, batch: int = 256) -> np.ndarray:
        """All K feature points of uint8 frames (N,H,W,3), flattened to (N, 2K) float64 (x, y per point)."""
        return self.encode_with_attention(frames, batch)[0].reshape(len(frames), -1)


def encoder_from_model(model: SpatialAutoencoder, kept: np.ndarray, meta: dict[str, Any]) -> FeatureEncoder:
    """The FeatureEncoder view of a trained autoencoder."""
    return FeatureEncoder(model.settings, model.encoder, kept, meta)


def save_encoder(directory: Path, model: SpatialAutoencoder, kept: np.ndarray, meta: dict[str, Any]) -> None:
    """Write ``encoder.safetensors`` (all autoencoder weights) and ``config.json`` into an existing
    ``directory``, each through a temporary file renamed into place."""
    directory = Path(directory)
    arrays = {k: v.detach().cpu().numpy() for k, v in model.state_dict().items()}
    config = {
        "format": FORMAT,
        "autoencoder": model.settings.to_json(),
        "image_size": list(model.settings.image_size),
        "points": model.settings.points,
        "kept": [int(i) for i in np.flatnonzero(kept)],
        "kept_feature_names": point_names(np.flatnonzero(kept)),
        **meta,
    }
    write_arrays(directory / WEIGHTS_FILE, arrays)
    write_json(directory / CONFIG_FILE, config)


def read_config(directory: Path) -> dict[str, Any]:
    """config.json of a features directory, checked; UserError naming the file otherwise."""
    path = Path(directory) / CONFIG_FILE
    if not path.is_file():
        raise UserError(f"{path}: not found (not a features directory)")
    config = read_json(path)
    if not isinstance(config, dict) or config.get("format") != FORMAT:
        raise UserError(f"{path}: format: expected {FORMAT!r}")
    return config


def load_autoencoder(directory: Path) -> tuple[SpatialAutoencoder, dict[str, Any]]:
    """The full autoencoder (encoder and decoder) and its config from a features directory."""
    directory = Path(directory)
    config = read_config(directory)
    weights = directory / WEIGHTS_FILE
    if not weights.is_file():
        raise UserError(f"{weights}: not found")
    try:
        settings = AutoencoderSettings.from_json(config["autoencoder"])
    except (KeyError, TypeError, ValueError) as e:
        raise UserError(f"{directory / CONFIG_FILE}: autoencoder: invalid ({e})") from None
    model = SpatialAutoencoder(settings)
    state = {k: torch.from_numpy(v) for k, v in read_arrays(weights).items()}
    try:
        model.load_state_dict(state)
    except (RuntimeError, ValueError) as e:  # missing, unexpected or mis-shaped tensors
        raise UserError(f"{weights}: weights do not match config.json ({type(e).__name__})") from None
    model.eval()
    return model, config


def load_feature_encoder(directory: Path) -> FeatureEncoder:
    """Load a trained encoder (and its kept point set) from a features directory."""
    model, config = load_autoencoder(directory)
    return encoder_from_model(model, kept_mask(config, model.settings.points, directory), config)


def kept_mask(config: dict[str, Any], points: int, directory: Path) -> np.ndarray:
    """(K,) bool mask of the kept points listed in a features config."""
    indices = config.get("kept")
    if not isinstance(indices, list) or not all(isinstance(i, int) and 0 <= i < points for i in indices):
        raise UserError(f"{Path(directory) / CONFIG_FILE}: kept: expected a list of indices in 0..{points - 1}")
    kept = np.zeros(points, dtype=bool)
    kept[indices] = True
    return kept
