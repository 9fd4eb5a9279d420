"""Input normaliser of the cost: x̃ = (x − mean) / std, mean and std fitted on the demos, std floored."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn


class InputNormaliser(nn.Module):
    """x̃ = (x − mean) / std. Identity until :meth:`fit` is called; buffers are saved with the cost."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("std", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("fitted", torch.zeros((), dtype=torch.float64))

    def fit(self, X: np.ndarray, std_floor: float) -> None:
        """Fit on states X (N, T, dX): mean and std over all N·T steps, std floored at ``std_floor``."""
        flat = np.asarray(X, dtype=np.float64).reshape(-1, self.mean.shape[0])
        self.mean.copy_(torch.from_numpy(flat.mean(axis=0)))
        self.std.copy_(torch.from_numpy(np.maximum(flat.std(axis=0), std_floor)))
        self.fitted.fill_(1.0)

    @property
    def is_fitted(self) -> bool:
        return bool(self.fitted.item())

    def forward(self, X: torch.Tensor) -> torch.Tensor:
        return (X - self.mean) / self.std

    @property
    def scale(self) -> torch.Tensor:
        """d x̃ / d x (diagonal), for the chain rule of the derivatives."""
        return 1.0 / self.std
