"""The Task / rollout API shared by every task (docs/contracts.md "gcl.envs")."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gcl.envs import TASKS, Condition, get_task, rollout
from gcl.errors import UserError


def test_tasks_listed_and_unknown_name_raises() -> None:
    assert set(TASKS) == {"nav2d", "reacher3", "peg7", "lift", "reach_visual"}
    with pytest.raises(UserError, match="not one of"):
        get_task("nope")


def test_nav2d_conditions_are_four_per_split_and_json() -> None:
    task = get_task("nav2d")
    train, test = task.conditions("train"), task.conditions("test")
    assert len(train) == 4 and len(test) == 4
    assert {c.name for c in train}.isdisjoint({c.name for c in test})
    starts = [tuple(c.params["start"]) for c in train + test]
    assert len(set(starts)) == 8
    doc = json.loads(json.dumps(train[0].to_json()))
    assert doc["task"] == "nav2d" and doc["split"] == "train" and doc["index"] == 0
    with pytest.raises(UserError, match="split"):
        task.conditions("nope")


def test_rollout_shapes_and_policy_receives_step_and_state() -> None:
    task = get_task("nav2d")
    cond = task.conditions("train")[0]
    seen: list[tuple[int, np.ndarray, object]] = []

    def policy(t: int, x: np.ndarray, frame: np.ndarray | None) -> np.ndarray:
        seen.append((t, x.copy(), frame))
        return np.array([1.0, 0.0])

    r = rollout(task, cond, policy)
    assert r.X.shape == (task.horizon, task.dX) and r.U.shape == (task.horizon, task.dU)
    assert r.frames is None
    assert [s[0] for s in seen] == list(range(task.horizon))
    np.testing.assert_array_equal(seen[0][1], r.X[0])
    np.testing.assert_array_equal(r.X[5], seen[5][1])
    # constant force to the right: the mass moves right
    assert r.X[-1, 0] > r.X[0, 0] + 0.1


def test_rollout_rejects_bad_actions_and_cameras() -> None:
    task = get_task("nav2d")
    cond = task.conditions("train")[0]
    with pytest.raises(UserError, match="action"):
        rollout(task, cond, lambda t, x, f: np.array([np.nan, 0.0]))
    with pytest.raises(UserError, match="action"):
        rollout(task, cond, lambda t, x, f: np.zeros(3))
    with pytest.raises(UserError, match="camera"):
        rollout(task, cond, lambda t, x, f: np.zeros(2), camera="agentview")


def test_condition_of_other_task_rejected() -> None:
    task = get_task("nav2d")
    alien = Condition(task="reacher3", split="train", index=0, params={"start": (0.0, 0.0)})
    with pytest.raises(UserError, match="another task"):
        task.make_env(alien)
    with pytest.raises(UserError, match="shape"):
        task.true_cost(np.zeros((1, 5, 3)), np.zeros((1, 5, 2)), task.conditions("train")[0])
