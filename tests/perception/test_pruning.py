"""Feature pruning keeps present, consistent points and says why the others were dropped."""

from __future__ import annotations

import numpy as np
import torch

from gcl.perception import PruningSettings, prune_points
from gcl.perception.frames import prepare_frames, reconstruction_target
from gcl.perception.settings import feature_map_size, feature_pixels


def _tracks(lengths: list[int], rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Four points over episodes: smooth and present, static, jittering, and diffuse (absent)."""
    pts, pres = [], []
    for e, n in enumerate(lengths):
        t = np.linspace(0, 1, n)
        smooth = np.stack([0.5 * np.sin(2 * np.pi * t + e), 0.4 * np.cos(2 * np.pi * t + e)], axis=1)
        static = np.tile([0.2, -0.1], (n, 1))
        jitter = rng.uniform(-0.8, 0.8, size=(n, 2))
        # the same path in every episode: its start carries no condition, only noise
        diffuse = 0.3 * np.stack([np.sin(2 * np.pi * t), np.cos(2 * np.pi * t)], axis=1) + rng.normal(0.0, 0.02, (n, 2))
        pts.append(np.stack([smooth, static, jitter, diffuse], axis=1))
        pres.append(np.tile([0.95, 0.9, 0.9, 0.15], (n, 1)))
    return np.concatenate(pts), np.concatenate(pres)


def test_prune_points_keeps_smooth_present_points_with_reasons() -> None:
    lengths = [30, 25, 40]
    points, presence = _tracks(lengths, np.random.default_rng(0))
    result = prune_points(points, presence, lengths, PruningSettings())
    assert result.kept.tolist() == [True, False, False, False]
    assert result.reasons[1].startswith("static")
    assert result.reasons[2].startswith("inconsistent")
    assert result.reasons[3].startswith("absent")
    summary = result.to_json()
    assert summary["kept"] == [0] and set(summary["dropped"]) == {"1", "2", "3"}
    assert 0 not in result.reasons


def test_prediction_error_ignores_episode_boundaries() -> None:
    # Constant velocity inside each episode, jumps between episodes: perfectly predictable.
    lengths = [10, 10]
    t = np.arange(10.0)
    track = np.concatenate([np.stack([0.01 * t, 0.02 * t], 1), np.stack([0.5 - 0.01 * t, -0.5 + 0.0 * t], 1)])
    points = track[:, None, :]
    result = prune_points(points, np.ones((20, 1)), lengths, PruningSettings())
    assert result.kept.tolist() == [True]
    assert result.statistics.prediction_error[0] < 1e-20


def test_min_kept_keeps_the_best_when_none_pass() -> None:
    lengths = [30]
    points, presence = _tracks(lengths, np.random.default_rng(1))
    presence[:, 0] = 0.1  # the smooth point is now absent too
    result = prune_points(points, presence, lengths, PruningSettings(min_kept=1))
    assert result.kept.tolist() == [True, False, False, False]
    assert result.reasons[0].startswith("kept although absent")


def test_frames_are_resized_and_target_is_downsampled_gray() -> None:
    frames = np.zeros((2, 80, 80, 3), np.uint8)
    frames[:, :40] = 255
    prepared = prepare_frames(frames, (40, 40))
    assert prepared.shape == (2, 3, 40, 40) and prepared.dtype == torch.uint8
    assert prepared[:, :, :19].min() == 255 and prepared[:, :, 21:].max() == 0
    assert prepare_frames(frames, (80, 80)).shape == (2, 3, 80, 80)
    target = reconstruction_target(prepared, (10, 10))
    assert target.shape == (2, 10, 10)
    assert torch.allclose(target[:, :4], torch.ones(2, 4, 10), atol=1e-6)  # rows 19-20 are blended
    assert torch.allclose(target[:, 6:], torch.zeros(2, 4, 10))
    assert 0.0 < target[0, 4, 0] < 1.0 or 0.0 < target[0, 5, 0] < 1.0


def test_feature_pixels_map_cell_centres_to_receptive_field_centres() -> None:
    h, w = feature_map_size((40, 40))
    assert (h, w) == (9, 9)
    corners = np.array([[-1.0, -1.0], [1.0, 1.0]])
    px = feature_pixels(corners, (40, 40), (40, 40))
    np.testing.assert_allclose(px, [[11.0, 11.0], [11.0 + 2 * 8, 11.0 + 2 * 8]])
    np.testing.assert_allclose(feature_pixels(corners, (40, 40), (80, 80)), 2 * px + 0.5)


def test_near_duplicate_points_keep_one() -> None:
    # Points 0 and 2 track the same object (their tracks differ by softmax jitter only); point 1
    # moves on its own; point 3 follows the same path as 0 but 0.3 to the side (not a duplicate).
    lengths = [30, 30]
    rng = np.random.default_rng(2)
    pts = []
    for e, n in enumerate(lengths):
        t = np.linspace(0, 1, n)
        a = np.stack([0.5 * np.sin(2 * np.pi * t + e), 0.4 * np.cos(2 * np.pi * t + e)], axis=1)
        b = np.stack([-0.3 * np.cos(np.pi * t), 0.5 * t - 0.2], axis=1)
        pts.append(np.stack([a, b, a + rng.normal(0, 0.004, a.shape), a + [0.3, 0.0]], axis=1))
    points, presence = np.concatenate(pts), np.full((60, 4), 0.9)
    result = prune_points(points, presence, lengths, PruningSettings())
    dropped = [i for i in (0, 2) if not result.kept[i]]
    assert result.kept[1] and result.kept[3] and len(dropped) == 1
    assert result.reasons[dropped[0]].startswith("duplicate: ")
    assert "duplicate" in result.to_json()["dropped"][str(dropped[0])]
    # the better-predicted point of the pair stays
    err = result.statistics.prediction_error
    assert err[[0, 2][1 - [0, 2].index(dropped[0])]] <= err[dropped[0]]
    # max_duplicate_distance = 0 keeps both
    assert prune_points(points, presence, lengths, PruningSettings(max_duplicate_distance=0.0)).kept.all()


def _condition_scene(lengths: list[int], rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Six points over episodes that start from different conditions: point 0 sits still on a
    target whose place differs per episode (it carries the condition); points 1-5 follow an arm
    that starts from the same pose in every episode and moves the same way, each with its own
    offset and a little jitter."""
    pts = []
    for e, n in enumerate(lengths):
        t = np.linspace(0, 1, n)
        target = np.tile([0.6 * np.cos(2.1 * e), 0.5 * np.sin(2.1 * e)], (n, 1)) + rng.normal(0, 0.003, (n, 2))
        arm = np.stack([-0.5 + 0.8 * t, 0.3 * np.sin(np.pi * t)], axis=1)
        arms = [arm + [0.0, 0.1 * j] + rng.normal(0, 0.003, (n, 2)) for j in range(1, 6)]
        pts.append(np.stack([target, *arms], axis=1))
    return np.concatenate(pts), np.full((sum(lengths), 6), 0.9)


def test_max_kept_keeps_the_point_that_carries_the_condition_first() -> None:
    lengths = [30, 30, 30, 30]
    points, presence = _condition_scene(lengths, np.random.default_rng(3))
    result = prune_points(points, presence, lengths, PruningSettings(max_kept=2))
    st = result.statistics
    # The target's start spreads over the episodes; the arm starts the same in each (only jitter).
    assert st.start_ratio[0] > 100 * st.start_ratio[1:].max()
    assert result.kept[0] and int(result.kept.sum()) == 2
    # The other kept point is the least noisy arm point, the rest are dropped as surplus with their rank.
    arm = 1 + int(np.argmin(st.prediction_error[1:]))
    assert result.kept[arm]
    surplus = [i for i in range(6) if not result.kept[i]]
    assert all(result.reasons[i].startswith("surplus: ranked ") for i in surplus)
    assert "max_kept=2" in result.to_json()["dropped"][str(surplus[0])]
    # 0: no cap, every point passes
    assert prune_points(points, presence, lengths, PruningSettings(max_kept=0)).kept.all()


def test_a_diffuse_point_that_carries_the_condition_is_not_dropped_as_absent() -> None:
    # A small target seen only by the camera: its softmax mass spreads (presence below the bar on
    # every frame), yet its expected point sits where the target is, which differs per episode.
    lengths = [30, 30, 30, 30]
    points, presence = _condition_scene(lengths, np.random.default_rng(5))
    presence[:, 0] = 0.2
    result = prune_points(points, presence, lengths, PruningSettings(max_kept=2))
    assert result.kept[0] and result.statistics.present_fraction[0] == 0.0
    # an arm point as diffuse starts the same in every episode: it is still dropped as absent
    presence[:, 1] = 0.2
    result = prune_points(points, presence, lengths, PruningSettings(max_kept=0))
    assert result.kept[0] and not result.kept[1] and result.reasons[1].startswith("absent")
    # min_start_ratio 0 turns the exemption off with the ranking
    result = prune_points(points, presence, lengths, PruningSettings(max_kept=0, min_start_ratio=0.0))
    assert not result.kept[0] and result.reasons[0].startswith("absent")


def test_one_episode_has_no_start_spread() -> None:
    lengths = [30]
    points, presence = _condition_scene(lengths, np.random.default_rng(4))
    st = prune_points(points, presence, lengths, PruningSettings()).statistics
    assert not st.start_ratio.any()


def test_max_kept_below_min_kept_is_refused() -> None:
    import pytest

    from gcl.errors import UserError

    with pytest.raises(UserError, match="max_kept 1 < min_kept 2"):
        PruningSettings(min_kept=2, max_kept=1)
