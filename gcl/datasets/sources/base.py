"""What every source reader hands to the writer."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from gcl.datasets.schema import Episode


@dataclass
class SourceData:
    """A source opened and checked: schema first, episodes as a lazy iterator.

    ``meta`` is provenance for ``meta/gcl_source.json``; a reader may add to it while its
    episodes are consumed (e.g. the generator's success rate), the writer saves it last.
    """

    format: str
    fps: float
    state_names: list[str]
    action_names: list[str]
    cameras: list[str]
    task: str
    episodes: Iterator[Episode]
    meta: dict[str, Any] = field(default_factory=dict)
    robot_type: str | None = None


def resize_frames(frames: np.ndarray, size: tuple[int, int] | None) -> np.ndarray:
    """Resize (T, H, W, 3) uint8 frames to ``size`` = (h, w) with area interpolation (no-op if equal)."""
    if size is None or tuple(frames.shape[1:3]) == tuple(size):
        return frames
    h, w = size
    return np.stack([cv2.resize(f, (w, h), interpolation=cv2.INTER_AREA) for f in frames])


def vector_names(key: str, width: int) -> list[str]:
    """Feature names of a ``width``-vector called ``key``: the key itself if scalar, else ``key_i``."""
    return [key] if width == 1 else [f"{key}_{i}" for i in range(width)]
