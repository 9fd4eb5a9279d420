"""reacher3: 3-link planar arm (MJCF), torque control, physical obstacles, computed-torque expert."""

from __future__ import annotations

import numpy as np

from gcl.envs import get_task, rollout
from gcl.envs.reacher3 import LINKS, SUCCESS_RADIUS, ik_planar


def test_reset_deterministic_and_state_layout() -> None:
    task = get_task("reacher3")
    assert task.dX == 8 and task.dU == 3 and len(task.conditions("train")) == 4
    cond = task.conditions("train")[2]
    env = task.make_env(cond)
    x0 = env.reset()
    env.step(np.array([2.0, -1.0, 0.5]))
    x1 = env.step(np.array([2.0, -1.0, 0.5]))
    assert not np.allclose(x1, x0)
    np.testing.assert_array_equal(env.reset(), x0)
    np.testing.assert_array_equal(x0[:3], cond.params["q0"])
    np.testing.assert_array_equal(x0[3:6], 0.0)
    # tip − goal from forward kinematics
    q = np.cumsum(x0[:3])
    tip = sum(l * np.array([np.cos(a), np.sin(a)]) for l, a in zip(LINKS, q))
    np.testing.assert_allclose(x0[6:8], tip - task.goal, atol=1e-9)
    env.close()


def test_ik_reaches_the_goal() -> None:
    task = get_task("reacher3")
    for q in ik_planar(task.goal, 0.3):
        a = np.cumsum(q)
        tip = sum(l * np.array([np.cos(x), np.sin(x)]) for l, x in zip(LINKS, a))
        np.testing.assert_allclose(tip, task.goal, atol=1e-9)


def test_obstacles_are_physical() -> None:
    task = get_task("reacher3")
    cond = task.conditions("train")[0]  # the arm starts to the right of obstacle0's angle
    env = task.make_env(cond)
    env.reset()
    names, depth = set(), 0.0
    for _ in range(30):  # swing the base towards the obstacle at full torque
        env.step(np.array([4.0, 0.0, 0.0]))
        for c in env.data.contact[: env.data.ncon]:
            names.add(frozenset((env.model.geom(c.geom1).name, env.model.geom(c.geom2).name)))
            depth = min(depth, c.dist)
    env.close()
    assert any("obstacle0" in pair for pair in names)
    assert depth > -0.02  # the links are pushed aside, they do not pass through


def test_true_cost_success_on_hand_made_states() -> None:
    task = get_task("reacher3")
    cond = task.conditions("test")[0]
    X = np.zeros((2, 3, 8))
    X[0, -1, 6:8] = [0.03, 0.0]
    X[1, -1, 6:8] = [0.0, 0.2]
    U = np.zeros((2, 3, 3))
    np.testing.assert_allclose(task.final_distance(X, cond), [0.03, 0.2])
    assert task.success(X, cond).tolist() == [True, False]
    c = task.true_cost(X, U, cond)
    assert c[0, 0] == 0 and c[1, -1] > c[0, -1] > 0
    U[0, 0] = 1.0
    assert task.true_cost(X, U, cond)[0, 0] > 0
    assert SUCCESS_RADIUS == 0.05


def test_expert_reaches_around_obstacles_and_frames_change() -> None:
    task = get_task("reacher3")
    rng = np.random.default_rng(0)
    ok = []
    for cond in (task.conditions("train")[0], task.conditions("test")[3]):
        r = rollout(task, cond, task.expert(cond, rng), camera="top", image_size=(48, 48))
        ok.append(bool(task.success(r.X, cond)[0]))
        assert r.frames is not None and r.frames.shape == (task.horizon, 48, 48, 3)
        assert np.abs(r.frames[-1].astype(int) - r.frames[0].astype(int)).sum() > 0
    assert np.mean(ok) >= 0.9
