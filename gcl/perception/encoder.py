"""The trained feature encoder as used downstream: frames -> feature points, the kept set from
pruning, and its files (weights in safetensors, metadata in JSON)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from gcl.config import build as build_settings
from gcl.config import to_dict as config_dict
from gcl.errors import UserError
from gcl.files import read_arrays, read_json, write_arrays, write_json
from gcl.perception.frames import prepare_frames
from gcl.perception.model import SpatialAutoencoder, SpatialEncoder, SpatialSoftmax
from gcl.perception.settings import AutoencoderSettings, TrackingSettings

WEIGHTS_FILE = "encoder.safetensors"
CONFIG_FILE = "config.json"
FORMAT = "gcl.perception/spatial-autoencoder/2"


def presence(points: torch.Tensor, attention: torch.Tensor) -> torch.Tensor:
    """Feature presence (Finn et al. 2016, Sec. IV-B): softmax mass in the 3x3 cells around the
    cell nearest each expected point. points (B,K,2) in [-1,1], attention (B,K,h,w) -> (B,K)."""
    b, k, h, w = attention.shape
    window_mass = F.avg_pool2d(attention, 3, stride=1, padding=1, count_include_pad=True) * 9.0
    col = ((points[..., 0] + 1.0) * 0.5 * (w - 1)).round().clamp(0, w - 1).long()
    row = ((points[..., 1] + 1.0) * 0.5 * (h - 1)).round().clamp(0, h - 1).long()
    flat = window_mass.reshape(b, k, h * w)
    return flat.gather(2, (row * w + col).unsqueeze(-1)).squeeze(-1)


def presence_at_points(points: torch.Tensor, attention: torch.Tensor) -> torch.Tensor:
    """:func:`presence` from the 9 cells around each point only (no pooling of the whole map): the
    same values, for the live tracker. points (B,K,2), attention (B,K,h,w) -> (B,K)."""
    b, k, h, w = attention.shape
    padded = F.pad(attention, (1, 1, 1, 1)).reshape(b, k, (h + 2) * (w + 2))
    col = ((points[..., 0] + 1.0) * 0.5 * (w - 1)).round().clamp(0, w - 1).long()
    row = ((points[..., 1] + 1.0) * 0.5 * (h - 1)).round().clamp(0, h - 1).long()
    centre = (row + 1) * (w + 2) + (col + 1)
    offsets = torch.tensor([dr * (w + 2) + dc for dr in (-1, 0, 1) for dc in (-1, 0, 1)], dtype=torch.long)
    return padded.gather(2, centre.unsqueeze(-1) + offsets).sum(dim=-1)


def point_names(indices: list[int] | np.ndarray) -> list[str]:
    """Names of the coordinates of the given points, in feature-vector order: fp{i}_x, fp{i}_y."""
    return [f"fp{i}_{a}" for i in indices for a in ("x", "y")]


def peak_points(logits: torch.Tensor) -> torch.Tensor:
    """Each map's highest cell, refined between cells: per axis the vertex of the parabola through
    the logits of the cell and its two neighbours (a shift of at most half a cell; none at the map's
    edge or where the three do not bend down). logits (B,K,h,w) -> points (B,K,2) as (x, y) in [-1, 1].

    A sharp learned α puts nearly all of the softmax on one cell, so the expectation moves in steps
    of one cell (2 / (w − 1)) as the object moves; the refined peak moves with it between cells."""
    b, k, h, w = logits.shape
    flat = logits.reshape(b, k, h * w)
    best = flat.argmax(dim=-1)
    row, col = best // w, best % w

    def shift(prev: torch.Tensor, centre: torch.Tensor, nxt: torch.Tensor, inside: torch.Tensor) -> torch.Tensor:
        bend = prev - 2.0 * centre + nxt
        ok = inside & (bend < 0)
        return torch.where(ok, 0.5 * (prev - nxt) / torch.where(ok, bend, -torch.ones_like(bend)),
                           torch.zeros_like(bend)).clamp(-0.5, 0.5)

    def at(r: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        return flat.gather(2, (r.clamp(0, h - 1) * w + c.clamp(0, w - 1)).unsqueeze(-1)).squeeze(-1)

    centre = at(row, col)
    dx = shift(at(row, col - 1), centre, at(row, col + 1), (col > 0) & (col < w - 1))
    dy = shift(at(row - 1, col), centre, at(row + 1, col), (row > 0) & (row < h - 1))
    x = -1.0 + 2.0 * (col.to(logits.dtype) + dx) / max(w - 1, 1)
    y = -1.0 + 2.0 * (row.to(logits.dtype) + dy) / max(h - 1, 1)
    return torch.stack([x, y], dim=-1)


class InferenceEncoder:
    """A trained :class:`SpatialEncoder` folded for inference: each batch norm into its convolution,
    the 1/255 input scaling into the first and 1/α into the last (ReLU(a)/α = ReLU(a/α), α > 0),
    the soft-argmax grid computed once. Takes uint8 frames (N,H,W,3) at the encoder's input size
    straight from numpy (no copy to channels-first), returns the points and their presence: with
    ``readout`` "expectation" the same function as ``encoder(frames / 255)`` and :func:`presence` up
    to float rounding; with "peak" the points of :func:`peak_points` (presence around them)."""

    def __init__(self, module: SpatialEncoder, readout: str = "expectation") -> None:
        self.readout = readout
        layers = list(module.conv)
        self.layers: list[tuple[torch.Tensor, torch.Tensor, int]] = []
        i = 0
        with torch.no_grad():
            while i < len(layers):
                conv = layers[i]
                weight, bias = conv.weight.double(), conv.bias.double()
                i += 1
                if i < len(layers) and isinstance(layers[i], torch.nn.BatchNorm2d):
                    bn = layers[i]
                    scale = bn.weight.double() / torch.sqrt(bn.running_var.double() + bn.eps)
                    weight = weight * scale.view(-1, 1, 1, 1)
                    bias = (bias - bn.running_mean.double()) * scale + bn.bias.double()
                    i += 1
                i += 1  # the ReLU
                self.layers.append([weight, bias, int(conv.stride[0])])  # type: ignore[arg-type]
            self.layers[0][0] = self.layers[0][0] / 255.0  # type: ignore[index]
            inv_alpha = 1.0 / module.softmax.temperature.double()
            self.layers[-1][0] = self.layers[-1][0] * inv_alpha  # type: ignore[index]
            self.layers[-1][1] = self.layers[-1][1] * inv_alpha  # type: ignore[index]
        self.layers = [(w.float().contiguous(), b.float().contiguous(), s) for w, b, s in self.layers]
        self._grids: dict[tuple[int, int], torch.Tensor] = {}

    def _grid(self, h: int, w: int) -> torch.Tensor:
        if (h, w) not in self._grids:
            pos_x, pos_y = SpatialSoftmax.grid(h, w)
            self._grids[(h, w)] = torch.stack([pos_x, pos_y], dim=1)  # (h*w, 2)
        return self._grids[(h, w)]

    @torch.no_grad()
    def __call__(self, frames: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """uint8 (N,H,W,3) -> points (N,K,2) float32 as (x, y) in [-1, 1], presence (N,K)."""
        x = torch.from_numpy(frames).permute(0, 3, 1, 2).float()
        for weight, bias, stride in self.layers:
            x = F.relu(F.conv2d(x, weight, bias, stride=stride), inplace=True)
        n, k, h, w = x.shape
        attention = torch.softmax(x.reshape(n, k, h * w), dim=-1)
        points = peak_points(x) if self.readout == "peak" else attention @ self._grid(h, w)
        return points, presence_at_points(points, attention.reshape(n, k, h, w))


@dataclass
class FeatureEncoder:
    """Encoder halves of trained spatial autoencoders, one per camera, plus the kept point set
    (pruning). The points of all cameras are concatenated in camera order: camera c's point i is
    point c*K + i (K = ``settings.points``), its coordinates 2(c*K + i) and 2(c*K + i) + 1."""

    settings: AutoencoderSettings
    modules: list[SpatialEncoder]
    kept: np.ndarray  # (C*K,) bool
    meta: dict[str, Any] = field(default_factory=dict)
    cameras: tuple[str, ...] = ()
    tracking: TrackingSettings = field(default_factory=TrackingSettings)

    def __post_init__(self) -> None:
        self.modules = list(self.modules)
        for m in self.modules:
            m.eval()
        if not self.cameras:
            self.cameras = tuple(f"camera{c}" for c in range(len(self.modules)))
        if len(self.cameras) != len(self.modules):
            raise ValueError(f"{len(self.cameras)} camera names for {len(self.modules)} encoders")
        self.kept = np.asarray(self.kept, dtype=bool)
        if self.kept.shape != (self.points,):
            raise ValueError(f"kept mask must have shape ({self.points},), got {self.kept.shape}")
        self._inference = [InferenceEncoder(m, self.settings.readout) for m in self.modules]

    @property
    def image_size(self) -> tuple[int, int]:
        return tuple(self.settings.image_size)  # type: ignore[return-value]

    @property
    def points(self) -> int:
        """Feature points of all cameras, C*K."""
        return self.settings.points * len(self.modules)

    @property
    def kept_indices(self) -> list[int]:
        return [int(i) for i in np.flatnonzero(self.kept)]

    @property
    def kept_coordinates(self) -> np.ndarray:
        """(2CK,) bool mask over the flattened (x0, y0, x1, y1, ...) feature vector."""
        return np.repeat(self.kept, 2)

    def _per_camera(self, frames: np.ndarray | Sequence[np.ndarray]) -> list[np.ndarray]:
        per = [np.asarray(frames)] if isinstance(frames, np.ndarray) else [np.asarray(f) for f in frames]
        if len(per) != len(self.modules):
            raise ValueError(f"expected frames of {len(self.modules)} camera(s) ({', '.join(self.cameras)}), "
                             f"got {len(per)}")
        if len({len(f) for f in per}) > 1:
            raise ValueError(f"cameras have different frame counts: {[len(f) for f in per]}")
        return per

    def encode_with_presence(self, frames: np.ndarray | Sequence[np.ndarray],
                             batch: int = 256) -> tuple[np.ndarray, np.ndarray]:
        """All C*K points (N,CK,2) float64 and their presence (N,CK) for uint8 frames (N,H,W,3),
        one such array per camera (a single array for a one-camera encoder)."""
        per = self._per_camera(frames)
        n = len(per[0])
        pts, pres = np.zeros((n, self.points, 2)), np.zeros((n, self.points))
        k = self.settings.points
        for c, (net, cam) in enumerate(zip(self._inference, per)):
            for s in range(0, n, batch):
                chunk = cam[s : s + batch]
                if tuple(chunk.shape[1:3]) != self.image_size:
                    chunk = prepare_frames(chunk, self.image_size).permute(0, 2, 3, 1).numpy()
                elif chunk.dtype != np.uint8 or chunk.ndim != 4 or chunk.shape[-1] != 3:
                    raise ValueError(f"expected uint8 frames (N,H,W,3), got {chunk.dtype} {chunk.shape}")
                p, q = net(chunk)
                pts[s : s + len(chunk), c * k : (c + 1) * k] = p.numpy()
                pres[s : s + len(chunk), c * k : (c + 1) * k] = q.numpy()
        return pts, pres

    def encode(self, frames: np.ndarray | Sequence[np.ndarray], batch: int = 256) -> np.ndarray:
        """All C*K feature points, flattened to (N, 2CK) float64 (x, y per point)."""
        points = self.encode_with_presence(frames, batch)[0]
        return points.reshape(len(points), -1)


def _as_models(models: SpatialAutoencoder | Sequence[SpatialAutoencoder]) -> list[SpatialAutoencoder]:
    return [models] if isinstance(models, SpatialAutoencoder) else list(models)


def encoder_from_model(models: SpatialAutoencoder | Sequence[SpatialAutoencoder], kept: np.ndarray,
                       meta: dict[str, Any], cameras: Sequence[str] = (),
                       tracking: TrackingSettings | None = None) -> FeatureEncoder:
    """The FeatureEncoder view of trained autoencoders (one per camera, in camera order)."""
    models = _as_models(models)
    return FeatureEncoder(models[0].settings, [m.encoder for m in models], kept, meta, tuple(cameras),
                          tracking if tracking is not None else TrackingSettings())


def save_encoder(directory: Path, models: SpatialAutoencoder | Sequence[SpatialAutoencoder], kept: np.ndarray,
                 meta: dict[str, Any], cameras: Sequence[str] = (), tracking: TrackingSettings | None = None) -> None:
    """Write ``encoder.safetensors`` (all autoencoder weights, camera c's under ``camera{c}.``) and
    ``config.json`` into an existing ``directory``, each through a temporary file renamed into place."""
    directory = Path(directory)
    models = _as_models(models)
    cameras = list(cameras) or [f"camera{c}" for c in range(len(models))]
    if len(cameras) != len(models):
        raise ValueError(f"{len(cameras)} camera names for {len(models)} autoencoders")
    arrays = {f"camera{c}.{k}": v.detach().cpu().numpy()
              for c, m in enumerate(models) for k, v in m.state_dict().items()}
    settings = models[0].settings
    config = {
        "format": FORMAT,
        "autoencoder": settings.to_json(),
        "image_size": list(settings.image_size),
        "cameras": cameras,
        "camera": cameras[0],
        "points": settings.points,
        "kept": [int(i) for i in np.flatnonzero(kept)],
        "kept_feature_names": point_names(np.flatnonzero(kept)),
        "tracking": config_dict(tracking if tracking is not None else TrackingSettings()),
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
        raise UserError(f"{path}: format: expected {FORMAT!r} (a features folder of another gcl-pipeline "
                        "version: run features again)")
    cameras = config.get("cameras")
    if not isinstance(cameras, list) or not cameras or not all(isinstance(c, str) for c in cameras):
        raise UserError(f"{path}: cameras: expected a list of camera names")
    return config


def load_autoencoder(directory: Path) -> tuple[list[SpatialAutoencoder], dict[str, Any]]:
    """The full autoencoders (encoder and decoder), one per camera, and their config from a features directory."""
    directory = Path(directory)
    config = read_config(directory)
    weights = directory / WEIGHTS_FILE
    if not weights.is_file():
        raise UserError(f"{weights}: not found")
    try:
        settings = AutoencoderSettings.from_json(config["autoencoder"])
    except (KeyError, TypeError, ValueError) as e:
        raise UserError(f"{directory / CONFIG_FILE}: autoencoder: invalid ({e})") from None
    arrays = read_arrays(weights)
    models = []
    for c in range(len(config["cameras"])):
        model = SpatialAutoencoder(settings)
        prefix = f"camera{c}."
        state = {k[len(prefix):]: torch.from_numpy(v) for k, v in arrays.items() if k.startswith(prefix)}
        try:
            model.load_state_dict(state)
        except (RuntimeError, ValueError) as e:  # missing, unexpected or mis-shaped tensors
            raise UserError(f"{weights}: {prefix[:-1]}: weights do not match config.json ({type(e).__name__})") from None
        model.eval()
        models.append(model)
    if len(arrays) != sum(len(m.state_dict()) for m in models):
        raise UserError(f"{weights}: holds tensors of more cameras than config.json lists")
    return models, config


def tracking_settings(config: dict[str, Any], directory: Path) -> TrackingSettings:
    """The Kalman filter settings a features folder was written with."""
    try:
        return build_settings(TrackingSettings, config.get("tracking", {}), "tracking")
    except UserError as e:
        raise UserError(f"{Path(directory) / CONFIG_FILE}: {e}") from None


def load_feature_encoder(directory: Path) -> FeatureEncoder:
    """Load a trained encoder (its cameras, kept point set and tracking settings) from a features directory."""
    models, config = load_autoencoder(directory)
    kept = kept_mask(config, models[0].settings.points * len(models), directory)
    return encoder_from_model(models, kept, config, config["cameras"], tracking_settings(config, directory))


def kept_mask(config: dict[str, Any], points: int, directory: Path) -> np.ndarray:
    """(CK,) bool mask of the kept points listed in a features config."""
    indices = config.get("kept")
    if not isinstance(indices, list) or not all(isinstance(i, int) and 0 <= i < points for i in indices):
        raise UserError(f"{Path(directory) / CONFIG_FILE}: kept: expected a list of indices in 0..{points - 1}")
    kept = np.zeros(points, dtype=bool)
    kept[indices] = True
    return kept
