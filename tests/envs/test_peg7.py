"""peg7: 7-DoF torque-controlled arm, welded peg, 0.1 m deep hole moved per condition (paper §6.1)."""

from __future__ import annotations

import numpy as np

from gcl.envs import get_task, rollout
from gcl.envs.base import peg_cost
from gcl.envs.mjc import ComputedTorqueExpert
from gcl.envs.peg7 import ALPHA, HOLE_DEPTH, V_LOG, W_D2


def test_reset_deterministic_and_hole_moves_with_condition() -> None:
    task = get_task("peg7")
    assert task.dX == 20 and task.dU == 7 and task.dt == 0.05
    a, b = task.conditions("train")[0], task.conditions("test")[0]
    env = task.make_env(a)
    x0 = env.reset()
    env.step(np.full(7, 2.0))
    np.testing.assert_array_equal(env.reset(), x0)
    env.close()
    xb = task.make_env(b).reset()
    np.testing.assert_array_equal(x0[:14], xb[:14])  # same arm start
    # tip offsets differ by the hole displacement
    np.testing.assert_allclose(x0[14:16] - xb[14:16], np.subtract(b.params["hole"], a.params["hole"]), atol=1e-12)
    # the start holds the peg vertical: top right above the tip, 0.1 m apart
    tip_t, top_t = task.targets(a)
    tip, top = x0[14:17] + tip_t, x0[17:20] + top_t
    np.testing.assert_allclose(top - tip, [0.0, 0.0, 0.1], atol=1e-4)


def test_true_cost_is_the_papers_form_on_hand_made_states() -> None:
    task = get_task("peg7")
    cond = task.conditions("train")[1]
    X = np.zeros((3, 2, 20))
    X[1, :, 14:17] = [0.0, 0.0, HOLE_DEPTH]       # tip at the hole's mouth
    X[1, :, 17:20] = [0.0, 0.0, HOLE_DEPTH]
    X[2, :, 14:17] = [0.03, 0.0, 0.0]             # at the bottom's depth, but beside the opening
    U = np.zeros((3, 2, 7))
    c = task.true_cost(X, U, cond)
    np.testing.assert_allclose(c[0], V_LOG * np.log(ALPHA))
    np.testing.assert_allclose(c[1], peg_cost(np.array(2 * HOLE_DEPTH**2), W_D2, V_LOG, ALPHA))
    assert c[0, 0] < c[2, 0] < c[1, 0]
    np.testing.assert_allclose(task.final_distance(X, cond), [0.0, HOLE_DEPTH, 0.03])
    assert task.success(X, cond).tolist() == [True, False, False]


def test_expert_inserts_the_peg() -> None:
    task = get_task("peg7")
    rng = np.random.default_rng(0)
    conds = [task.conditions("train")[2], task.conditions("test")[2]]
    ok = [bool(task.success(rollout(task, c, task.expert(c, rng)).X, c)[0]) for c in conds]
    assert np.mean(ok) >= 0.9


def test_hole_is_physical_and_side_camera_sees_the_arm() -> None:
    task = get_task("peg7")
    a, b = task.conditions("train")[0], task.conditions("train")[1]  # holes 0.11 m apart
    # follow a's plan on b's block: the peg lands on the block top, not in a hole
    wrong = ComputedTorqueExpert(task, b, task.plan(a), [task.move_time] + [task.insert_time / 4] * 4, None, 0.0,
                                 kp=150.0, kd=25.0)
    r = rollout(task, b, wrong, camera="side", image_size=(32, 32))
    assert not task.success(r.X, b)[0]
    tip_t, _ = task.targets(b)
    assert r.X[:, 14:17][:, 2].min() + tip_t[2] > -0.01  # never below the block top (z = 0)
    assert np.abs(r.frames[-1].astype(int) - r.frames[0].astype(int)).sum() > 0
