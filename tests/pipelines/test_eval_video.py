"""Eval videos for people: the policy's camera drawn with robosuite's visual meshes at VIDEO_SIZE, with the
policy's own input (its first camera, that camera's feature points) set into the top left corner."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from gcl.envs import get_task
from gcl.envs.base import VIDEO_SIZE
from gcl.perception.encoder import encoder_from_model
from gcl.perception.model import SpatialAutoencoder
from gcl.perception.settings import AutoencoderSettings, feature_pixels
from gcl.pipelines.config import stage_settings
from gcl.pipelines.evaluate import _POINT_OUTLINE, _policy_input, _video, _video_frames
from gcl.algorithms.robot_policy import RobotPolicy
from gcl.algorithms.rollouts import LiveFeatures, initial_state
from gcl.pipelines.run_dir import TrainedRun
from gcl.plots import PALETTE, inset_box, upscale
from gcl.policy import init_random_controller
from gcl.policy.global_policy import GlobalPolicy

POINTS = 3
KEPT = np.array([True, False, True, True, True, False])  # camera 0 keeps points 0, 2; camera 1 points 3, 4


@pytest.fixture(scope="module")
def task():
    return get_task("reach_visual")


@pytest.fixture(scope="module")
def vision(task) -> LiveFeatures:
    """An (untrained) encoder of both reach_visual cameras: its points are as good as any for drawing."""
    torch.manual_seed(0)
    models = [SpatialAutoencoder(AutoencoderSettings(image_size=(64, 64), points=POINTS)) for _ in task.cameras]
    encoder = encoder_from_model(models, KEPT, {}, task.cameras)
    return LiveFeatures(encoder=encoder, camera=task.cameras[0], image_size=(64, 64), dt=task.dt)


def _run(task, vision, tmp_path: Path) -> TrainedRun:
    return TrainedRun(path=tmp_path, meta={}, settings=stage_settings("train", {"task": task.name}), task=task,
                      features=vision, costs={}, final={}, initial={}, history=[])


def _decoded(path: Path) -> np.ndarray:
    import av

    with av.open(str(path)) as container:
        return np.stack([f.to_ndarray(format="rgb24") for f in container.decode(video=0)])


def _not_dark(video: np.ndarray) -> None:
    """A bright picture around the inset, not the policy's drawing of collision geoms on black."""
    rows, cols = inset_box((128, 128))
    outside = video.copy()
    outside[:, : rows.stop + 4, : cols.stop + 4] = 255
    assert outside.mean() > 120
    assert (outside.max(axis=-1) < 20).mean() < 0.02


def test_eval_video_of_a_controller_is_large_and_bright(task, vision, tmp_path: Path) -> None:
    cond = task.condition("train", 0)
    controller = init_random_controller(initial_state(task, cond, vision), task.dU, task.horizon, 0.3)
    path = _video(_run(task, vision, tmp_path), cond, controller, tmp_path, np.random.default_rng(5))
    assert path == tmp_path / "train_0.mp4"
    video = _decoded(path)
    assert video.shape == (task.horizon, *VIDEO_SIZE, 3)
    _not_dark(video)


def test_the_inset_is_the_policys_input_with_its_first_cameras_points(task, vision, tmp_path: Path) -> None:
    """The global policy on two cameras: the video is rendered apart from the policy's frames, and its
    inset is the first camera's 64x64 frame at twice its size with that camera's kept points only."""
    cond = task.condition("test", 1)
    dZ = task.dX + 4 * int(KEPT.sum())
    policy = RobotPolicy(GlobalPolicy(dZ, task.dU, task.horizon, seed=0), task, vision)
    video, traj = _video_frames(_run(task, vision, tmp_path), cond, policy, np.random.default_rng(0))
    T = task.horizon
    assert video.shape == (T, *VIDEO_SIZE, 3) and traj.video.shape == video.shape
    assert traj.frames.shape == (T, 64, 64, 3) and traj.points.shape == (T, 2 * int(KEPT.sum()))
    _not_dark(video)
    assert (traj.frames.max(axis=-1) < 20).mean() > 0.05  # the policy's own drawing is on black
    rows, cols = inset_box((128, 128))
    outside = np.ones(video.shape[1:3], dtype=bool)
    outside[rows.start - 2 : rows.stop + 2, cols.start - 2 : cols.stop + 2] = False
    np.testing.assert_array_equal(video[:, outside], traj.video[:, outside])

    inset, plain = video[:, rows, cols], upscale(traj.frames, 2)
    pixels = feature_pixels(traj.points.reshape(T, -1, 2), (64, 64), (128, 128))  # 2 points per camera
    yy, xx = np.mgrid[:128, :128]
    near = np.stack([np.hypot(xx[None] - pixels[:, k, 0, None, None], yy[None] - pixels[:, k, 1, None, None])
                     for k in range(pixels.shape[1])]).min(axis=0)
    np.testing.assert_array_equal(inset[near > 5], plain[near > 5])  # discs of radius 3 in rings of 4
    # what is drawn is the first camera's kept points, 0 and 2, in their palette colours with their
    # outline; the points of this untrained encoder lie on one spot, so one may cover the other
    rgb = [65536, 256, 1]
    colours = PALETTE[np.flatnonzero(KEPT[:POINTS])] @ rgb
    drawn = (inset != plain).any(axis=-1)
    assert drawn.any() and not drawn[near > 5].any()
    assert np.isin(inset[drawn] @ rgb, [*colours, np.asarray(_POINT_OUTLINE) @ rgb]).all()
    assert np.isin(inset[near < 1] @ rgb, colours).any()


def _square(size: int = 64) -> np.ndarray:
    yy, xx = np.mgrid[:size, :size]
    return np.stack([4 * xx, 4 * yy, np.full_like(xx, 90)], axis=-1).astype(np.uint8)


def test_the_inset_draws_the_first_cameras_kept_points_where_they_are(vision) -> None:
    """Points at known places: camera 0's kept points 0 and 2 in their colours, outlined; camera 1's nowhere."""
    frames = np.stack([_square(), _square()[::-1]])
    places = np.array([[-0.8, -0.6], [0.7, 0.2], [0.0, 0.9], [-0.5, 0.5]])  # camera 0: 2 points, camera 1: 2
    points = np.stack([places.reshape(-1), places[::-1].reshape(-1)])
    inset = _policy_input(vision, frames, points, VIDEO_SIZE)
    plain = upscale(frames, 2)
    assert inset.shape == (2, 128, 128, 3)
    drawn = inset != plain
    for t in range(2):
        px = np.rint(feature_pixels(points[t].reshape(-1, 2), (64, 64), (128, 128))).astype(int)
        for k, number in ((0, 0), (1, 2)):
            np.testing.assert_array_equal(inset[t, px[k, 1], px[k, 0]], PALETTE[number])
            np.testing.assert_array_equal(inset[t, px[k, 1] + 4, px[k, 0]], [0, 0, 0])
        for k in (2, 3):
            assert not drawn[t, px[k, 1] - 3 : px[k, 1] + 4, px[k, 0] - 3 : px[k, 0] + 4].any()
        # discs of radius 3 in rings of radius 4 (49 pixels) around the two points, nothing else
        assert drawn[t].any(axis=-1).sum() <= 2 * 49
