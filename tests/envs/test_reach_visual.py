"""reach_visual: robosuite Panda under OSC_POSITION, target only in the camera image."""

from __future__ import annotations

import numpy as np
import pytest

from gcl.envs import get_task, rollout
from gcl.envs.reach_visual import CAMERA, HOVER, SUCCESS_RADIUS, TABLE_TOP


@pytest.fixture(scope="module")
def task():
    t = get_task("reach_visual")
    t.sim()
    return t


def _red_mask(frame: np.ndarray) -> np.ndarray:
    f = frame.astype(int)
    return (f[..., 0] > 150) & (f[..., 1] < 80) & (f[..., 2] < 80)


def test_reset_deterministic_and_target_not_in_state(task) -> None:
    train = task.conditions("train")
    env = task.make_env(train[0])
    x0 = env.reset()
    for _ in range(3):
        env.step(np.array([1.0, -1.0, 0.5]))
    np.testing.assert_allclose(env.reset(), x0, atol=1e-9)
    env.close()
    # the state is the same for every condition: the target is only in the image
    env = task.make_env(train[1])
    np.testing.assert_allclose(env.reset(), x0, atol=1e-9)
    env.close()
    assert x0.shape == (task.dX,) and task.dX == 6 and task.dU == 3
    assert len(train) == 4 and len(task.conditions("test")) == 4


def test_true_cost_success_and_distance_on_hand_made_states(task) -> None:
    cond = task.conditions("test")[0]
    g = task.goal(cond)
    np.testing.assert_allclose(g, [*cond.params["target"], TABLE_TOP + HOVER])
    X = np.zeros((3, 2, 6))
    X[:, 0, :3] = g + [0.3, 0.0, 0.0]
    X[0, 1, :3] = g
    X[1, 1, :3] = g + [0.0, SUCCESS_RADIUS * 0.8, 0.0]
    X[2, 1, :3] = g + [0.0, 0.0, SUCCESS_RADIUS * 1.5]
    U = np.zeros((3, 2, 3))
    np.testing.assert_allclose(task.final_distance(X, cond), [0.0, 0.04, 0.075], atol=1e-12)
    assert task.success(X, cond).tolist() == [True, True, False]
    c = task.true_cost(X, U, cond)
    assert c.shape == (3, 2)
    assert c[0, 1] == 0.0 and c[0, 0] > c[2, 1] > c[1, 1] > 0
    # another condition's target scores the same states differently
    other = task.conditions("train")[0]
    assert not task.success(X, other)[0]


def test_expert_reaches_hidden_targets(task) -> None:
    rng = np.random.default_rng(0)
    conds = [task.conditions("train")[0], task.conditions("test")[1]]
    ok = [bool(task.success(rollout(task, c, task.expert(c, rng)).X, c)[0]) for c in conds]
    assert np.mean(ok) >= 0.9


def test_frames_change_with_the_scene_and_show_the_target(task) -> None:
    a, b = task.conditions("train")[0], task.conditions("train")[1]
    env = task.make_env(a)
    env.reset()
    f0 = env.render(CAMERA, 64, 64)
    assert f0.shape == (64, 64, 3) and f0.dtype == np.uint8
    for _ in range(5):
        env.step(np.array([1.0, 0.0, -1.0]))
    f1 = env.render(CAMERA, 64, 64)
    assert np.abs(f1.astype(int) - f0.astype(int)).sum() > 0  # the arm moved
    env.close()
    env = task.make_env(b)
    env.reset()
    fb = env.render(CAMERA, 64, 64)
    env.close()
    ma, mb = _red_mask(f0), _red_mask(fb)
    assert ma.sum() >= 3 and mb.sum() >= 3  # the disk is visible at 64x64
    ca, cb = np.argwhere(ma).mean(0), np.argwhere(mb).mean(0)
    # target a is at +y, b at -y; the camera looks along -x, so +y is to the right (larger column)
    assert a.params["target"][1] > b.params["target"][1]
    assert ca[1] > cb[1] + 5
    # right side up: the table (and the disk on it) is in the lower part of the image
    assert ca[0] > 32 and cb[0] > 32


def test_both_render_styles_show_the_target(task) -> None:
    a, b = task.conditions("test")[0], task.conditions("test")[1]
    frames = {}
    try:
        for style in ("visual", "simple"):
            task.render_style = style
            for cond in (a, b):
                env = task.make_env(cond)
                env.reset()
                frames[style, cond.index] = env.render(CAMERA, 64, 64)
                env.close()
    finally:
        task.render_style = "simple"
    for style in ("visual", "simple"):
        fa, fb = frames[style, a.index], frames[style, b.index]
        assert _red_mask(fa).sum() >= 3 and _red_mask(fb).sum() >= 3
        assert np.abs(fa.astype(int) - fb.astype(int)).sum() > 0
    assert np.abs(frames["visual", a.index].astype(int) - frames["simple", a.index].astype(int)).sum() > 0


def test_shared_simulator_refuses_interleaved_episodes(task) -> None:
    from gcl.errors import UserError

    first = task.make_env(task.conditions("train")[0])
    first.reset()
    second = task.make_env(task.conditions("train")[1])
    second.reset()
    with pytest.raises(UserError, match="one at a time"):
        first.step(np.zeros(3))
    second.step(np.zeros(3))
    with pytest.raises(UserError, match="camera"):
        second.render("nope", 64, 64)
