"""Small real fixtures for the dataset tests."""

from __future__ import annotations

import numpy as np
import pytest

from gcl.datasets.lerobot_io import Episode


def moving_square(T: int, h: int = 32, w: int = 32, phase: int = 0) -> np.ndarray:
    """A (T, h, w, 3) uint8 clip: a white square moving over a flat coloured background."""
    frames = np.zeros((T, h, w, 3), np.uint8)
    for t in range(T):
        frames[t] = (40 + 20 * ((t + phase) % 5), 80, 120)
        x = (2 * t + phase) % (w - 10)
        frames[t, 8:18, x : x + 10] = 255
    return frames


@pytest.fixture
def two_episodes() -> list[Episode]:
    """Two short episodes with different lengths, one camera, distinct task texts."""
    rng = np.random.default_rng(0)
    eps = []
    for e, T in enumerate((7, 5)):
        eps.append(
            Episode(
                states=rng.normal(size=(T, 3)),
                actions=rng.normal(size=(T, 2)),
                images={"front": moving_square(T, phase=e)},
                task=f"task {e}",
                meta={"episode": f"demo_{e}", "condition": e},
            )
        )
    return eps
