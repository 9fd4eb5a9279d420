"""The Kalman filter over the feature points (Finn et al. 2016, Sec. IV-B): less error than finite
differences on a noisy track, an absent point holds its prediction, and the tracker gates by presence."""

from __future__ import annotations

import numpy as np
import pytest

from gcl.perception import (
    AutoencoderSettings,
    AutoencoderTraining,
    ConstantVelocityKalman,
    FeatureTracker,
    TrackingSettings,
    finite_difference,
    train_autoencoder,
)
from gcl.perception.encoder import encoder_from_model

from perception_blobs import blob_episodes

DT = 0.05


def _smooth_track(T: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """Three coordinates over T steps of DT: two minimum-jerk reaches and a sine, (T,3) positions
    in [-1, 1] and their exact velocities."""
    t = np.arange(T) * DT
    tracks, velocities = [], []
    for a, b, duration in ((-0.5, 0.4, 1.6), (0.3, -0.2, 1.2)):
        s = np.clip(t / duration, 0, 1)
        tracks.append(a + (b - a) * (10 * s**3 - 15 * s**4 + 6 * s**5))
        velocities.append((b - a) * (30 * s**2 - 60 * s**3 + 30 * s**4) / duration * (t <= duration))
    tracks.append(0.3 * np.sin(np.pi * t))
    velocities.append(0.3 * np.pi * np.cos(np.pi * t))
    return np.stack(tracks, 1), np.stack(velocities, 1)


def _filter(z: np.ndarray, present: np.ndarray, settings: TrackingSettings) -> tuple[np.ndarray, np.ndarray]:
    kf = ConstantVelocityKalman(z.shape[1], DT, settings)
    out = [kf.step(z[t], present[t]) for t in range(len(z))]
    return np.stack([p for p, _ in out]), np.stack([v for _, v in out])


@pytest.mark.parametrize("noise", [0.01, 0.02])
def test_kalman_has_less_error_than_finite_differences_on_a_noisy_track(noise: float) -> None:
    true, true_velocity = _smooth_track()
    z = true + np.random.default_rng(0).normal(0.0, noise, true.shape)
    points, velocities = _filter(z, np.ones(z.shape, bool), TrackingSettings())
    differences = finite_difference(z, DT, None)

    def rms(a: np.ndarray) -> float:
        return float(np.sqrt(np.mean(a[1:] ** 2)))  # the first step has no velocity to measure

    assert rms(velocities - true_velocity) < 0.6 * rms(differences - true_velocity)
    assert rms(points - true) < rms(z - true)
    assert np.array_equal(points[0], z[0]) and np.array_equal(velocities[0], np.zeros(3))


def test_an_absent_point_holds_its_prediction() -> None:
    # Point 0 stands at (0.3, -0.2), then is occluded for 10 frames (the encoder's point jumps to a
    # distractor at (-0.8, 0.7) and its presence is low), then reappears; point 1 is always present.
    T = 30
    rng = np.random.default_rng(1)
    z = np.tile([0.3, -0.2, 0.1, 0.1], (T, 1)) + rng.normal(0, 0.005, (T, 4))
    occluded = np.zeros((T, 4), bool)
    occluded[10:20, :2] = True
    z[occluded] = np.tile([-0.8, 0.7], (T, 1))[occluded[:, :2]]
    points, velocities = _filter(z, ~occluded, TrackingSettings())
    # held at the constant-velocity prediction: it drifts only by the velocity estimated from the noise
    assert np.abs(points[10:20, :2] - [0.3, -0.2]).max() < 0.1
    assert np.abs(velocities[10:20, :2]).max() < 0.2
    # without the gate the distractor pulls the point away
    ungated, _ = _filter(z, np.ones((T, 4), bool), TrackingSettings())
    assert np.abs(ungated[12:20, 0] - 0.3).min() > 0.5
    # the present point is unaffected, and the occluded one is tracked again once visible
    np.testing.assert_array_equal(points[:, 2:], ungated[:, 2:])
    assert np.abs(points[25:, 0] - 0.3).max() < 0.02


def test_a_moving_absent_point_follows_constant_velocity() -> None:
    T = 20
    true = np.stack([-0.5 + 0.5 * np.arange(T) * DT, np.zeros(T)], 1)  # 0.5 units/s along x
    present = np.ones((T, 2), bool)
    present[12:] = False
    points, velocities = _filter(true + np.where(present, 0.0, 2.0), present, TrackingSettings())
    assert np.abs(points[12:, 0] - true[12:, 0]).max() < 0.02
    assert np.abs(velocities[12:, 0] - 0.5).max() < 0.1


def test_the_tracker_gates_by_the_encoders_presence() -> None:
    frames, _ = blob_episodes(n=2, length=12, size=32)
    model, _ = train_autoencoder(frames, AutoencoderSettings(image_size=(32, 32), points=4, channels=(8, 8)), 0,
                                 AutoencoderTraining(epochs=2, batch_size=8, validation_fraction=0.0), progress=False)
    encoder = encoder_from_model(model, np.ones(4, bool), {})
    # Gate 1: no point is ever present, so each holds the first frame's position (velocity 0).
    held = FeatureTracker(encoder, DT, TrackingSettings(presence_gate=1.0))
    points, velocities = held.track(frames[0])
    np.testing.assert_array_equal(points, np.tile(points[0], (len(points), 1)))
    assert not velocities.any()
    # Gate 0: every measurement is used, so the points move with the blob.
    free = FeatureTracker(encoder, DT, TrackingSettings(presence_gate=0.0))
    moving, _ = free.track(frames[0])
    assert np.ptp(moving, axis=0).max() > 1e-3
    # Without the filter an absent point holds its last measured position.
    raw = FeatureTracker(encoder, DT, TrackingSettings(kalman=False, presence_gate=1.0))
    raw_points, raw_velocities = raw.track(frames[0])
    np.testing.assert_array_equal(raw_points, np.tile(raw_points[0], (len(raw_points), 1)))
    assert not raw_velocities.any()
    # reset() restarts the track: the same frames give the same output
    free.reset()
    np.testing.assert_array_equal(free.track(frames[0])[0], moving)


def test_tracking_settings_are_checked() -> None:
    from gcl.errors import UserError

    for bad in ({"process_noise": 0.0}, {"measurement_noise": -1.0}, {"presence_gate": 1.5}):
        with pytest.raises(UserError, match="^" + next(iter(bad))):
            TrackingSettings(**bad)
