"""D_demo as the learners see it: augmented states z_t, actions u_t and each demo's training condition
(read from a dataset by :mod:`gcl.pipelines.demos`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass
class DemoSet:
    """N demos: Z (N, T, dZ), U (N, T, dU) and the training-condition index of each episode."""

    root: Path
    Z: np.ndarray
    U: np.ndarray
    conditions: list[int]

    @property
    def dZ(self) -> int:
        return int(self.Z.shape[2])

    @property
    def dU(self) -> int:
        return int(self.U.shape[2])

    def of_condition(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """The demos recorded on training condition ``index``: (Z, U)."""
        sel = [i for i, c in enumerate(self.conditions) if c == index]
        return self.Z[sel], self.U[sel]
