"""lift: robosuite Lift (Panda, OSC_POSE), fixed cube placement per condition, scripted expert."""

from __future__ import annotations

import numpy as np
import pytest

from gcl.envs import get_task, rollout
from gcl.envs.lift import LIFT_SUCCESS, TABLE_TOP


@pytest.fixture(scope="module")
def task():
    t = get_task("lift")
    t.sim()
    return t


def test_reset_places_the_cube_per_condition_without_touching_global_rng(task) -> None:
    assert task.dX == 11 and task.dU == 7 and task.cameras == ("agentview",)
    cond = task.conditions("test")[2]
    env = task.make_env(cond)
    np.random.seed(123)
    expected = np.random.random()
    np.random.seed(123)
    x0 = env.reset()
    for _ in range(3):
        env.step(np.array([1.0, 0, -1.0, 0, 0, 0, 1.0]))
    np.testing.assert_allclose(env.reset(), x0, atol=1e-9)
    assert np.random.random() == expected  # robosuite's placement draws were undone
    np.testing.assert_allclose(x0[8:10], cond.params["cube"][:2], atol=1e-9)
    assert abs(x0[10] - TABLE_TOP - 0.021) < 0.002
    env.close()


def test_true_cost_success_on_hand_made_states(task) -> None:
    cond = task.conditions("train")[0]
    X = np.zeros((2, 2, 11))
    X[:, :, 8:11] = [0.0, 0.0, TABLE_TOP + 0.021]
    X[:, :, 0:3] = [0.0, 0.0, TABLE_TOP + 0.021]
    X[0, 1, 10] = X[0, 1, 2] = TABLE_TOP + LIFT_SUCCESS + 0.08  # lifted, held
    X[1, 0, 0:3] = [0.0, 0.0, TABLE_TOP + 0.3]                   # gripper far away, cube on the table
    U = np.zeros((2, 2, 7))
    assert task.success(X, cond).tolist() == [True, False]
    np.testing.assert_allclose(task.final_distance(X, cond), [0.0, LIFT_SUCCESS - 0.021], atol=1e-12)
    c = task.true_cost(X, U, cond)
    assert c[0, 1] < c[0, 0] < c[1, 0]


def test_scripted_expert_lifts_and_frames_show_it(task) -> None:
    rng = np.random.default_rng(0)
    ok = []
    for cond in (task.conditions("train")[1], task.conditions("test")[1]):
        r = rollout(task, cond, task.expert(cond, rng), camera="agentview", image_size=(48, 48))
        ok.append(bool(task.success(r.X, cond)[0]))
        assert np.abs(r.frames[-1].astype(int) - r.frames[0].astype(int)).sum() > 0
    assert np.mean(ok) >= 0.9
