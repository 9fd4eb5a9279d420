"""Feature points and their time derivatives for a stream of frames (GCL paper Sec. 6.2: "a pruned
feature point representation and its time derivative" appended to the state). The same code serves
dataset frames (features.parquet) and live frames in rollouts."""

from __future__ import annotations

import numpy as np

from gcl.perception.encoder import FeatureEncoder


def finite_difference(points: np.ndarray, dt: float, previous: np.ndarray | None) -> np.ndarray:
    """Backward differences (f_t - f_{t-1}) / dt of a track (N, D); the first row uses ``previous``
    (the last point seen before), or is zero at the start of an episode."""
    velocities = np.zeros_like(points)
    if len(points) == 0:
        return velocities
    velocities[1:] = (points[1:] - points[:-1]) / dt
    if previous is not None:
        velocities[0] = (points[0] - previous) / dt
    return velocities


class FeatureTracker:
    """Kept feature points and velocities of consecutive frames of one episode.

    ``tracker.reset()`` at the start of each episode, then ``tracker(frame)`` per frame ->
    (points (2K_kept,), velocities (2K_kept,)), float64; ``dt`` = 1 / the dataset's fps.
    """

    def __init__(self, encoder: FeatureEncoder, dt: float) -> None:
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt}")
        self.encoder = encoder
        self.dt = float(dt)
        self._mask = encoder.kept_coordinates
        self._previous: np.ndarray | None = None

    @property
    def dim(self) -> int:
        """Length of the points vector (2 K_kept); velocities have the same length."""
        return int(self._mask.sum())

    @property
    def names(self) -> tuple[list[str], list[str]]:
        """Names of the points and velocity coordinates: fp{i}_x, fp{i}_y and fp{i}_vx, fp{i}_vy."""
        idx = self.encoder.kept_indices
        return (
            [f"fp{i}_{a}" for i in idx for a in ("x", "y")],
            [f"fp{i}_{a}" for i in idx for a in ("vx", "vy")],
        )

    def reset(self) -> None:
        """Forget the previous frame: the next velocity is zero."""
        self._previous = None

    def track_all(self, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """All 2K points and velocities (N, 2K) for the next N frames (N,H,W,3) uint8 of the episode."""
        points = self.encoder.encode(np.asarray(frames))
        velocities = finite_difference(points, self.dt, self._previous)
        if len(points):
            self._previous = points[-1].copy()
        return points, velocities

    def track(self, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Kept points and velocities (N, 2K_kept) for the next N frames of the episode."""
        points, velocities = self.track_all(frames)
        return points[:, self._mask], velocities[:, self._mask]

    def __call__(self, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points and velocities (2K_kept,) of one live frame uint8 (H,W,3)."""
        frame = np.asarray(frame)
        if frame.ndim != 3:
            raise ValueError(f"expected one frame (H,W,3), got shape {frame.shape}")
        points, velocities = self.track(frame[None])
        return points[0], velocities[0]
