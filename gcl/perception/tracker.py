"""Feature points and their time derivatives for a stream of frames (GCL paper Sec. 6.2: "a pruned
feature point representation and its time derivative" appended to the state), filtered by a Kalman
filter with a constant-velocity model per point (Finn et al. 2016, Sec. IV-B) and gated by the
points' presence. The same code serves dataset frames (features.parquet) and live frames in rollouts.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from gcl.perception.encoder import FeatureEncoder
from gcl.perception.settings import TrackingSettings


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


class ConstantVelocityKalman:
    """A Kalman filter per coordinate d of D: state s_d = (p_d, v_d), s_{t+1} = F s_t + w_t with
    F = [[1, dt], [0, 1]] and w_t the white-noise acceleration of std σ_a,
    Q = σ_a² [[dt⁴/4, dt³/2], [dt³/2, dt²]]; measurement z_t = p_t + n_t, n_t ~ N(0, σ_z²).

    ``step(z (D,), present (D,) bool)`` predicts, then updates the present coordinates only (an
    absent one keeps its prediction), and returns the filtered (positions, velocities). The first
    step sets the positions to z (velocity 0, std ``initial_velocity_std``) whatever the presence:
    there is nothing better to start from.
    """

    def __init__(self, dim: int, dt: float, settings: TrackingSettings) -> None:
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt}")
        self.dim, self.dt, self.settings = int(dim), float(dt), settings
        a2 = settings.process_noise**2
        self._q = (a2 * dt**4 / 4.0, a2 * dt**3 / 2.0, a2 * dt**2)  # Q00, Q01, Q11
        self._r = settings.measurement_noise**2
        self.reset()

    def reset(self) -> None:
        """Forget the track: the next step starts it again."""
        self.position: np.ndarray | None = None
        self.velocity = np.zeros(self.dim)
        # The symmetric 2x2 covariance of every coordinate as three (D,) arrays.
        self._p00 = np.zeros(self.dim)
        self._p01 = np.zeros(self.dim)
        self._p11 = np.zeros(self.dim)

    def step(self, z: np.ndarray, present: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z = np.asarray(z, dtype=np.float64)
        if self.position is None:
            self.position = z.copy()
            self.velocity = np.zeros(self.dim)
            self._p00 = np.full(self.dim, self._r)
            self._p01 = np.zeros(self.dim)
            self._p11 = np.full(self.dim, self.settings.initial_velocity_std**2)
            return self.position.copy(), self.velocity.copy()
        dt = self.dt
        # Predict: s = F s, P = F P Fᵀ + Q.
        p = self.position + dt * self.velocity
        v = self.velocity
        p00 = self._p00 + 2.0 * dt * self._p01 + dt * dt * self._p11 + self._q[0]
        p01 = self._p01 + dt * self._p11 + self._q[1]
        p11 = self._p11 + self._q[2]
        # Update the present coordinates: gain k = P Hᵀ / (H P Hᵀ + R), H = [1, 0].
        s = p00 + self._r
        k0 = np.where(present, p00 / s, 0.0)
        k1 = np.where(present, p01 / s, 0.0)
        innovation = z - p
        self.position = p + k0 * innovation
        self.velocity = v + k1 * innovation
        self._p00 = (1.0 - k0) * p00
        self._p01 = (1.0 - k0) * p01
        self._p11 = p11 - k1 * p01
        return self.position.copy(), self.velocity.copy()


class FeatureTracker:
    """Filtered feature points and velocities of consecutive frames of one episode.

    ``tracker.reset()`` at the start of each episode, then ``tracker(frame)`` per frame ->
    (points (2K_kept,), velocities (2K_kept,)), float64; ``dt`` = 1 / the dataset's fps. For an
    encoder of several cameras a frame is one image per camera, in the encoder's camera order.
    ``settings`` default to those the encoder was written with (config.json ``tracking``).
    With ``settings.kalman`` off the points are the encoder's and the velocities backward
    differences; an absent point then holds its last present position.
    """

    def __init__(self, encoder: FeatureEncoder, dt: float, settings: TrackingSettings | None = None) -> None:
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt}")
        self.encoder = encoder
        self.dt = float(dt)
        self.settings = settings if settings is not None else encoder.tracking
        self._mask = encoder.kept_coordinates
        self._filter = ConstantVelocityKalman(len(self._mask), self.dt, self.settings)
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
        """Forget the previous frames: the next frame starts the track (velocity zero)."""
        self._filter.reset()
        self._previous = None

    def _filtered(self, points: np.ndarray, present: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points and velocities (N, 2K) of measured points (N, 2K) with their presence (N, 2K) bool."""
        out_p, out_v = np.empty_like(points), np.empty_like(points)
        if self.settings.kalman:
            for t in range(len(points)):
                out_p[t], out_v[t] = self._filter.step(points[t], present[t])
            return out_p, out_v
        for t in range(len(points)):
            held = points[t] if self._previous is None else np.where(present[t], points[t], self._previous)
            out_p[t] = held
            out_v[t] = 0.0 if self._previous is None else (held - self._previous) / self.dt
            self._previous = held
        return out_p, out_v

    def track_all(self, frames: np.ndarray | Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """All 2K points and velocities (N, 2K) for the next N frames (N,H,W,3) uint8 of the episode
        (one such array per camera for a multi-camera encoder)."""
        points, presence = self.encoder.encode_with_presence(frames)
        n = len(points)
        present = np.repeat(presence >= self.settings.presence_gate, 2, axis=1)
        return self._filtered(points.reshape(n, -1), present)

    def track(self, frames: np.ndarray | Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Kept points and velocities (N, 2K_kept) for the next N frames of the episode."""
        points, velocities = self.track_all(frames)
        return points[:, self._mask], velocities[:, self._mask]

    def __call__(self, frame: np.ndarray | Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Points and velocities (2K_kept,) of one live frame uint8 (H,W,3) (one per camera)."""
        frames = [np.asarray(f) for f in frame] if isinstance(frame, (tuple, list)) else [np.asarray(frame)]
        for f in frames:
            if f.ndim != 3:
                raise ValueError(f"expected one frame (H,W,3) per camera, got shape {f.shape}")
        points, velocities = self.track([f[None] for f in frames] if len(frames) > 1 else frames[0][None])
        return points[0], velocities[0]
