"""Spatial soft arg-max, g_slow, determinism, the tracker's velocities and the encoder files."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gcl.errors import UserError
from gcl.perception import (
    AutoencoderSettings,
    FeatureTracker,
    SpatialAutoencoder,
    SpatialSoftmax,
    AutoencoderTraining,
    TrackingSettings,
    g_slow,
    load_feature_encoder,
    save_encoder,
    train_autoencoder,
)
from gcl.perception.encoder import encoder_from_model, presence, presence_at_points
from gcl.config import SettingError, parse_image_size
from gcl.perception.settings import check_image_size, min_image_side

from perception_blobs import blob_episodes


def test_spatial_softmax_finds_peak_in_image_coordinates() -> None:
    ss = SpatialSoftmax(temperature=0.01)
    a = torch.zeros(1, 2, 5, 9)
    a[0, 0, 0, 8] = 10.0  # top-right corner: x=+1, y=-1
    a[0, 1, 2, 4] = 10.0  # centre
    points, attention = ss(a)
    assert torch.allclose(points[0, 0], torch.tensor([1.0, -1.0]), atol=1e-4)
    assert torch.allclose(points[0, 1], torch.tensor([0.0, 0.0]), atol=1e-4)
    assert torch.allclose(attention.sum(dim=(2, 3)), torch.ones(1, 2))
    mass = presence(points, attention)
    assert mass.min() > 0.99
    torch.testing.assert_close(presence_at_points(points, attention), mass)
    random_att = torch.softmax(torch.randn(3, 4, 6, 7).reshape(3, 4, -1), -1).reshape(3, 4, 6, 7)
    random_pts = torch.rand(3, 4, 2) * 2 - 1
    torch.testing.assert_close(presence_at_points(random_pts, random_att), presence(random_pts, random_att))
    uniform_points, uniform_att = SpatialSoftmax(1.0)(torch.zeros(1, 1, 9, 9))
    assert presence(uniform_points, uniform_att).item() == pytest.approx(9 / 81)


def test_temperature_is_learned() -> None:
    model = SpatialAutoencoder(AutoencoderSettings(image_size=(32, 32), points=4, channels=(8, 8)))
    names = [n for n, p in model.named_parameters() if p.requires_grad]
    assert "encoder.softmax.log_temperature" in names
    points, recon = model(torch.rand(2, 3, 32, 32))
    assert points.shape == (2, 4, 2) and recon.shape == (2, 8, 8)
    (recon.sum() + points.sum()).backward()
    assert model.encoder.softmax.log_temperature.grad is not None


def test_g_slow_zero_for_constant_velocity_and_positive_otherwise() -> None:
    t = torch.arange(6, dtype=torch.float64)
    constant = torch.stack([0.1 * t - 0.3, -0.05 * t], dim=1)
    ep = torch.zeros(6, dtype=torch.int64)
    fr = torch.arange(6)
    g = g_slow(constant, ep, fr)
    assert g.shape == (4,)
    assert torch.allclose(g, torch.zeros(4, dtype=torch.float64), atol=1e-24)
    accelerating = torch.stack([0.02 * t**2, torch.zeros(6, dtype=torch.float64)], dim=1)
    g = g_slow(accelerating, ep, fr)
    assert torch.allclose(g, torch.full((4,), 0.04**2, dtype=torch.float64))


def test_g_slow_never_spans_two_episodes_or_a_gap() -> None:
    # Two episodes, each at constant velocity, with a jump between them: a term across the
    # boundary would be large. The last episode is sampled with a gap in frame indices.
    pts = torch.tensor([[0.0], [0.1], [0.2], [5.0], [5.1], [5.2], [9.0], [9.1], [9.3]], dtype=torch.float64)
    ep = torch.tensor([0, 0, 0, 1, 1, 1, 2, 2, 2])
    fr = torch.tensor([0, 1, 2, 0, 1, 2, 0, 1, 3])
    g = g_slow(pts, ep, fr)
    assert g.shape == (2,)  # one centre per full episode, none in the gapped one
    assert torch.allclose(g, torch.zeros(2, dtype=torch.float64), atol=1e-20)
    assert g_slow(pts[:2], ep[:2], fr[:2]).numel() == 0


def _small_training(seed: int):
    frames, _ = blob_episodes(n=2, length=12, size=32)
    settings = AutoencoderSettings(image_size=(32, 32), points=4, channels=(8, 8))
    return frames, train_autoencoder(frames, settings, seed, AutoencoderTraining(epochs=2, batch_size=8), progress=False)


def test_same_seed_same_weights_and_features_different_seed_differs() -> None:
    frames, (m1, h1) = _small_training(3)
    _, (m2, h2) = _small_training(3)
    _, (m3, _) = _small_training(4)
    s1, s2, s3 = m1.state_dict(), m2.state_dict(), m3.state_dict()
    assert all(torch.equal(s1[k], s2[k]) for k in s1)
    assert not all(torch.equal(s1[k], s3[k]) for k in s1 if s1[k].is_floating_point())
    assert h1.loss == h2.loss
    kept = np.ones(4, dtype=bool)
    f1 = encoder_from_model(m1, kept, {}).encode(frames[0])
    f2 = encoder_from_model(m2, kept, {}).encode(frames[0])
    assert np.array_equal(f1, f2)


def test_tracker_velocities_and_saved_encoder_round_trip(tmp_path) -> None:
    frames, (model, _) = _small_training(0)
    kept = np.array([True, False, True, True])
    save_encoder(tmp_path, model, kept, {"fps": 10})
    encoder = load_feature_encoder(tmp_path)
    assert encoder.kept_indices == [0, 2, 3]
    # Unfiltered and ungated, the tracker gives the encoder's points and backward differences.
    tracker = FeatureTracker(encoder, dt=0.1, settings=TrackingSettings(kalman=False, presence_gate=0.0))
    live = [tracker(f) for f in frames[0]]
    pts = np.stack([p for p, _ in live])
    vel = np.stack([v for _, v in live])
    assert pts.shape == (12, 6) and pts.dtype == np.float64
    assert np.array_equal(vel[0], np.zeros(6))
    np.testing.assert_allclose(vel[1:], (pts[1:] - pts[:-1]) / 0.1, rtol=1e-12)
    all_points = encoder_from_model(model, np.ones(4, bool), {}).encode(frames[0])
    np.testing.assert_allclose(pts, all_points[:, np.repeat(kept, 2)], atol=1e-6)
    tracker.reset()
    batch_pts, batch_vel = tracker.track(frames[0])
    np.testing.assert_allclose(batch_pts, pts, atol=1e-6)
    np.testing.assert_allclose(batch_vel, vel, atol=1e-4)


def test_image_size_checks() -> None:
    assert parse_image_size("48x64") == (48, 64)
    with pytest.raises(SettingError, match="^image_size: expected HxW"):
        parse_image_size("48")
    side = min_image_side()
    check_image_size((side, side), "x")
    with pytest.raises(UserError, match="too small"):
        check_image_size((side - 1, 64), "x")


def test_epoch_windows_cover_every_frame_once_within_episodes() -> None:
    from gcl.perception.training import epoch_batches, epoch_windows

    lengths = [7, 2, 11]
    episode_of = np.repeat(np.arange(3), lengths)
    rng = np.random.default_rng(0)
    first_lengths = set()
    for _ in range(8):
        windows = epoch_windows(lengths, window=4, rng=rng)
        rows = np.concatenate(windows)
        assert sorted(rows.tolist()) == list(range(sum(lengths)))
        for w in windows:
            assert 1 <= len(w) <= 4 and len(set(episode_of[w])) == 1 and (np.diff(w) == 1).all()
        first_lengths.add(len(next(w for w in windows if w[0] == 0)))
    assert len(first_lengths) > 1  # the cut phase changes between epochs
    batches = epoch_batches(lengths, window=4, batch_size=8, rng=np.random.default_rng(1))
    assert sorted(np.concatenate(batches).tolist()) == list(range(sum(lengths)))
    assert all(len(b) <= 8 for b in batches)


def test_held_out_windows_give_a_validation_loss() -> None:
    from gcl.perception.training import validation_split

    lengths = [12, 12, 9]
    segments, held = validation_split(lengths, window=4, fraction=0.25, seed=0)
    rows = np.concatenate([np.arange(s, s + n) for s, n in segments])
    assert len(held) > 0 and not set(rows) & set(held.tolist())
    assert sorted(rows.tolist() + held.tolist()) == list(range(sum(lengths)))
    assert np.array_equal(validation_split(lengths, 4, 0.25, 0)[1], held)  # drawn by the seed
    assert not np.array_equal(validation_split(lengths, 4, 0.25, 1)[1], held)
    assert len(validation_split(lengths, 4, 0.0, 0)[1]) == 0
    frames, _ = blob_episodes(n=2, length=12, size=32)
    settings = AutoencoderSettings(image_size=(32, 32), points=4, channels=(8, 8))
    _, history = train_autoencoder(frames, settings, 0, AutoencoderTraining(epochs=3, validation_fraction=0.25),
                                   progress=False)
    assert history.validation_frames > 0
    assert len(history.validation_reconstruction) == len(history.validation_loss) == 3
    assert all(np.isfinite(history.validation_loss)) and min(history.validation_reconstruction) > 0
    _, none = train_autoencoder(frames, settings, 0, AutoencoderTraining(epochs=1, validation_fraction=0.0),
                                progress=False)
    assert none.validation_frames == 0 and none.validation_loss == []


def test_the_peak_readout_finds_a_blob_between_cells_and_moves_with_it() -> None:
    from gcl.perception.encoder import peak_points

    h, w = 21, 21
    rows, cols = np.meshgrid(np.arange(h, dtype=np.float64), np.arange(w, dtype=np.float64), indexing="ij")
    centres = [(5.0 + 0.13 * i, 9.0 + 0.07 * i) for i in range(40)]  # (col, row): across several cells
    logits = torch.from_numpy(np.stack([-((cols - c) ** 2 + (rows - r) ** 2) / (2 * 0.8 ** 2) / 0.05
                                        for c, r in centres])[:, None])
    points = peak_points(logits)[:, 0].numpy()
    expected = np.array([(-1 + 2 * c / (w - 1), -1 + 2 * r / (h - 1)) for c, r in centres])
    np.testing.assert_allclose(points, expected, atol=1e-9)  # a log-Gaussian is a parabola: exact
    # the expectation of the same sharp softmax (α 0.05 folded in) steps from cell to cell
    expectation = (torch.softmax(logits.reshape(40, 1, -1), -1) @ torch.stack(
        SpatialSoftmax.grid(h, w, torch.float64), 1))[:, 0].numpy()
    assert np.abs(np.diff(expectation[:, 0])).max() > 5 * np.abs(np.diff(points[:, 0])).max()


def test_the_peak_readout_stays_in_its_cell_at_the_edge_and_on_a_flat_map() -> None:
    from gcl.perception.encoder import peak_points

    edge = torch.zeros(1, 2, 5, 5, dtype=torch.float64)
    edge[0, 0, 0, 4] = 3.0  # top-right corner, neighbours lower: no neighbour beyond the edge
    edge[0, 1, 2, 2], edge[0, 1, 2, 3] = 1.0, 1.0  # a flat top: argmax is the first, no bend to the left
    points = peak_points(edge)[0].numpy()
    np.testing.assert_allclose(points[0], [1.0, -1.0])
    assert -0.5 < points[1, 0] <= 0.25 and points[1, 1] == 0.0


def test_the_readout_is_a_setting_of_the_encoder_it_reads_with(tmp_path) -> None:
    from dataclasses import replace

    from gcl.perception.encoder import FeatureEncoder

    frames, (model, _) = _small_training(0)
    peak_settings = replace(model.settings, readout="peak")
    kept = np.ones(4, bool)
    soft = FeatureEncoder(replace(model.settings, readout="expectation"), [model.encoder], kept).encode(frames[0])
    peak = FeatureEncoder(peak_settings, [model.encoder], kept).encode(frames[0])
    assert np.all(np.abs(peak) <= 1.0) and not np.allclose(peak, soft)
    model.settings = peak_settings
    save_encoder(tmp_path, model, kept, {"fps": 10})
    loaded = load_feature_encoder(tmp_path)
    assert loaded.settings.readout == "peak"
    np.testing.assert_allclose(loaded.encode(frames[0]), peak, atol=1e-12)
