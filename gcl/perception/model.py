"""Deep spatial autoencoder (Finn et al. 2016, Sec. IV): a convolutional encoder ending in a spatial
soft arg-max that turns each channel into one feature point, and a linear decoder to a downsampled
grayscale image."""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from gcl.perception.settings import CONV1_STRIDE, CONV_KERNELS, AutoencoderSettings


class SpatialSoftmax(nn.Module):
    """Spatial soft arg-max: s_cij = exp(a_cij / alpha) / sum_i'j' exp(a_ci'j' / alpha) and
    f_c = (sum_ij s_cij x_ij, sum_ij s_cij y_ij), with x, y in [-1, 1] and a learned alpha > 0.

    ``forward(a (B,C,H,W)) -> (points (B,C,2) as (x, y), attention (B,C,H,W))``.
    """

    def __init__(self, temperature: float = 1.0) -> None:
        super().__init__()
        if temperature <= 0:
            raise ValueError(f"temperature must be positive, got {temperature}")
        self.log_temperature = nn.Parameter(torch.tensor(math.log(temperature), dtype=torch.float32))

    @property
    def temperature(self) -> torch.Tensor:
        return self.log_temperature.exp()

    @staticmethod
    def grid(height: int, width: int, dtype: torch.dtype = torch.float32) -> tuple[torch.Tensor, torch.Tensor]:
        """Cell-centre coordinates in [-1, 1] (numpy linspace, as robomimic/lerobot): (x (H*W,), y (H*W,))."""
        pos_x, pos_y = np.meshgrid(np.linspace(-1.0, 1.0, width), np.linspace(-1.0, 1.0, height))
        return (
            torch.from_numpy(pos_x.reshape(-1)).to(dtype),
            torch.from_numpy(pos_y.reshape(-1)).to(dtype),
        )

    def forward(self, activations: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        b, c, h, w = activations.shape
        logits = activations.reshape(b, c, h * w) / self.temperature
        attention = torch.softmax(logits, dim=-1)
        pos_x, pos_y = self.grid(h, w, activations.dtype)
        x = attention @ pos_x
        y = attention @ pos_y
        return torch.stack([x, y], dim=-1), attention.reshape(b, c, h, w)


class SpatialEncoder(nn.Module):
    """conv 64@7x7 stride 2 -> 32@5x5 -> K@5x5, ReLU after each (batch norm optional), then the
    spatial soft arg-max: image (B,3,H,W) in [0,1] -> feature points (B,K,2)."""

    def __init__(self, settings: AutoencoderSettings) -> None:
        super().__init__()
        widths = (3, *settings.channels, settings.points)
        layers: list[nn.Module] = []
        for i, k in enumerate(CONV_KERNELS):
            stride = CONV1_STRIDE if i == 0 else 1
            layers.append(nn.Conv2d(widths[i], widths[i + 1], k, stride=stride))
            if settings.batch_norm:
                layers.append(nn.BatchNorm2d(widths[i + 1]))
            layers.append(nn.ReLU())
        self.conv = nn.Sequential(*layers)
        self.softmax = SpatialSoftmax(settings.temperature)

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Return (points (B,K,2), attention (B,K,h,w))."""
        return self.softmax(self.conv(images))


class SpatialAutoencoder(nn.Module):
    """Encoder to 2K feature coordinates and a single linear layer decoder h_dec to the
    downsampled grayscale image (Finn et al. 2016, Sec. IV-A)."""

    def __init__(self, settings: AutoencoderSettings) -> None:
        super().__init__()
        self.settings = settings
        self.encoder = SpatialEncoder(settings)
        dh, dw = settings.resolved_decoder_size()
        self.decoder = nn.Linear(2 * settings.points, dh * dw)

    def decode(self, points: torch.Tensor) -> torch.Tensor:
        """h_dec: feature vector (B,K,2) -> grayscale reconstruction (B,dh,dw)."""
        dh, dw = self.settings.resolved_decoder_size()
        return self.decoder(points.reshape(points.shape[0], -1)).reshape(-1, dh, dw)

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Return (points (B,K,2), reconstruction (B,dh,dw))."""
        points, _ = self.encoder(images)
        return points, self.decode(points)
