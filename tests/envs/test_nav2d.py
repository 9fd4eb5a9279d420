"""nav2d: linear dynamics, the multi-basin true cost, success test and the iLQR expert (paper §6.1)."""

from __future__ import annotations

import numpy as np

from gcl.envs import get_task, rollout
from gcl.envs.nav2d import GOAL, OBSTACLE_HEIGHT, OBSTACLE_RADIUS, OBSTACLES


def test_reset_is_deterministic_per_condition() -> None:
    task = get_task("nav2d")
    for cond in task.conditions("train") + task.conditions("test"):
        env = task.make_env(cond)
        x0 = env.reset()
        env.step(np.array([3.0, -2.0]))
        np.testing.assert_array_equal(env.reset(), x0)
        np.testing.assert_array_equal(x0[:2], np.asarray(cond.params["start"]))
        np.testing.assert_array_equal(x0[2:], 0.0)


def test_dynamics_linear_vectorised_and_match_env() -> None:
    task = get_task("nav2d")
    rng = np.random.default_rng(0)
    X, U = rng.normal(size=(7, 4)), rng.uniform(-5, 5, size=(7, 2))
    Xn = task.dynamics(X, U)
    np.testing.assert_allclose(Xn, X @ task.A.T + U @ task.B.T)
    # superposition (linearity) inside the action bounds
    np.testing.assert_allclose(task.dynamics(X + X, U + U), 2 * Xn)
    env = task.make_env(task.conditions("train")[0])
    x0 = env.reset()
    np.testing.assert_allclose(env.step(U[0]), task.dynamics(x0[None], U[:1])[0])
    # from rest, a push in +x gives +x velocity and then +x position
    x = np.zeros((1, 4))
    x1 = task.dynamics(x, np.array([[2.0, 0.0]]))
    assert x1[0, 2] > 0 and x1[0, 0] > 0 and x1[0, 1] == 0 and x1[0, 3] == 0


def test_true_cost_on_hand_made_states() -> None:
    task = get_task("nav2d")
    cond = task.conditions("train")[0]
    at_goal = np.array([[[GOAL[0], GOAL[1], 0.0, 0.0]]])
    on_obstacle = np.array([[[OBSTACLES[0, 0], OBSTACLES[0, 1], 0.0, 0.0]]])
    in_gap = np.array([[[0.0, 0.325, 0.0, 0.0]]])
    u0 = np.zeros((1, 1, 2))
    c_goal = task.true_cost(at_goal, u0, cond)[0, 0]
    c_obst = task.true_cost(on_obstacle, u0, cond)[0, 0]
    c_gap = task.true_cost(in_gap, u0, cond)[0, 0]
    assert c_goal < 1e-3
    # the obstacle centre costs its bump height, the two neighbours' tails and the goal term (1 m away)
    d2 = np.sum((OBSTACLES - OBSTACLES[0]) ** 2, axis=1)
    expected = OBSTACLE_HEIGHT * np.exp(-d2 / (2 * OBSTACLE_RADIUS**2)).sum() + 1.0
    assert abs(c_obst - expected) < 1e-9 and c_obst > OBSTACLE_HEIGHT
    assert c_gap < c_obst - 1.0
    # actions are penalised
    assert task.true_cost(at_goal, np.ones((1, 1, 2)), cond)[0, 0] > c_goal


def test_success_and_final_distance_on_hand_made_states() -> None:
    task = get_task("nav2d")
    cond = task.conditions("train")[0]
    T = 5
    through_gap = np.zeros((1, T, 4))
    through_gap[0, :, 0] = np.linspace(-1, GOAL[0], T)
    through_gap[0, :, 1] = [0.0, 0.3, 0.33, 0.2, 0.0]
    through_obstacle = np.zeros((1, T, 4))
    through_obstacle[0, :, 0] = np.linspace(-1, GOAL[0], T)  # x = 0 at t = 2, y = 0: the centre bump
    short = through_gap.copy()
    short[0, -1, 0] = GOAL[0] - 0.5
    X = np.concatenate([through_gap, through_obstacle, short])
    np.testing.assert_allclose(task.final_distance(X, cond), [0.0, 0.0, 0.5], atol=1e-12)
    assert task.success(X, cond).tolist() == [True, False, False]


def test_expert_succeeds_and_avoids_obstacles_on_all_conditions() -> None:
    task = get_task("nav2d")
    rng = np.random.default_rng(0)
    results = []
    for cond in task.conditions("train") + task.conditions("test"):
        r = rollout(task, cond, task.expert(cond, rng))
        results.append(bool(task.success(r.X, cond)[0]))
        # it beats the straight push towards the goal on the true cost
        straight = rollout(task, cond, lambda t, x, f: 4.0 * (GOAL - x[:2]) - 3.0 * x[2:])
        assert task.true_cost(r.X, r.U, cond).sum() < task.true_cost(straight.X, straight.U, cond).sum()
    assert np.mean(results) >= 0.9


def test_expert_is_seeded() -> None:
    task = get_task("nav2d")
    cond = task.conditions("test")[1]
    a = rollout(task, cond, task.expert(cond, np.random.default_rng(3)))
    b = rollout(task, cond, task.expert(cond, np.random.default_rng(3)))
    c = rollout(task, cond, task.expert(cond, np.random.default_rng(4)))
    np.testing.assert_array_equal(a.U, b.U)
    assert not np.allclose(a.U, c.U)


def test_demonstrations_use_both_gaps_of_the_multi_basin_cost() -> None:
    task = get_task("nav2d")
    crossings = []
    for cond in task.conditions("train") + task.conditions("test"):
        X = rollout(task, cond, task.expert(cond, None, noise=0.0)).X
        crossings.append(X[np.argmin(np.abs(X[:, 0])), 1])
    crossings = np.array(crossings)
    gap = 0.65 / 2
    # every path passes between two bumps, and both the upper and the lower gap are used
    assert np.all(np.abs(np.abs(crossings) - gap) < 0.1)
    assert (crossings > 0).any() and (crossings < 0).any()


def test_expert_plans_for_the_condition_it_is_given() -> None:
    from gcl.envs import Condition

    task = get_task("nav2d")
    base = task.conditions("train")[0]
    moved = Condition(task="nav2d", split="train", index=0, params={"start": (-1.0, 0.5)})
    a = rollout(task, base, task.expert(base, None, noise=0.0))
    b = rollout(task, moved, task.expert(moved, None, noise=0.0))
    np.testing.assert_array_equal(b.X[0, :2], [-1.0, 0.5])
    assert task.success(b.X, moved)[0] and not np.allclose(a.X, b.X)
