"""Each task's distribution of conditions: the val split, extra training conditions and the random
draws of ``eval --conditions random`` (deterministic by seed, never a fixed condition)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gcl.envs import Condition, get_task, rollout
from gcl.errors import UserError

CHEAP = ("nav2d", "reacher3", "peg7")


def _key(c) -> str:
    return json.dumps(c.to_json()["params"], sort_keys=True)


@pytest.mark.parametrize("name", CHEAP)
def test_random_conditions_are_deterministic_by_seed_and_disjoint_from_the_fixed_ones(name: str) -> None:
    task = get_task(name)
    a, b = task.random_conditions(12, seed=5), task.random_conditions(12, seed=5)
    assert [c.to_json() for c in a] == [c.to_json() for c in b]
    assert [c.name for c in a] == [f"{name}/random/{i}" for i in range(12)]
    other = task.random_conditions(12, seed=6)
    assert {_key(c) for c in a}.isdisjoint({_key(c) for c in other})
    fixed = {_key(c) for split in ("train", "val", "test") for c in task.conditions(split)}
    assert len(fixed) == 12
    assert fixed.isdisjoint({_key(c) for c in a + other})
    assert len({_key(c) for c in a}) == 12
    # condition i does not depend on how many are drawn
    assert [c.to_json() for c in task.random_conditions(3, seed=5)] == [c.to_json() for c in a[:3]]


def test_val_and_extra_training_conditions_are_fixed_draws() -> None:
    task = get_task("nav2d")
    val = task.conditions("val")
    assert [c.name for c in val] == [f"nav2d/val/{i}" for i in range(4)]
    train8 = task.conditions("train", count=8)
    assert [c.to_json() for c in train8[:4]] == [c.to_json() for c in task.conditions("train")]
    assert task.condition("train", 6).to_json() == train8[6].to_json()
    assert {_key(c) for c in train8[4:]}.isdisjoint({_key(c) for c in val})
    # val is a stream of draws: an index past the first four names the same draw whatever asks for it
    assert task.condition("val", 9).to_json() == task.conditions("val", count=12)[9].to_json()
    assert task.condition("val", 2).to_json() == val[2].to_json()
    starts = np.array([c.params["start"] for c in task.random_conditions(200, seed=0)])
    assert np.all(starts >= np.array([-1.1, -0.8])) and np.all(starts <= np.array([-0.9, 0.8]))
    assert starts[:, 1].std() > 0.3  # spread over the band, not one point


def test_a_random_reacher3_target_moves_the_goal_the_state_measures_from() -> None:
    task = get_task("reacher3")
    cond = task.random_conditions(1, seed=3)[0]
    goal = np.asarray(cond.params["goal"])
    assert not np.allclose(goal, task.goal)
    X = rollout(task, cond, lambda t, x, f: np.zeros(3)).X
    env = task.make_env(cond)
    try:
        env.reset()
        tip = env.data.site_xpos[task._tip, :2]
        assert np.allclose(X[0, 6:8], tip - goal)
        assert np.allclose(env.model.site_pos[env.model.site("goal").id, :2], goal)
    finally:
        env.close()


def test_reacher3_draws_leave_out_starts_the_expert_cannot_leave() -> None:
    task = get_task("reacher3")
    rng = np.random.default_rng(0)
    raw = [task.draw_condition(rng) for _ in range(40)]
    blocked = [p for p in raw if not task.admits(Condition("reacher3", "random", 0, p))]
    assert blocked, "the raw distribution has starts touching an obstacle"
    with pytest.raises(UserError, match="no collision-free path"):
        task.plan(Condition("reacher3", "random", 0, blocked[0]))
    drawn = task.conditions("train", count=12)[4:] + task.random_conditions(12, seed=5)
    assert all(task.admits(c) for c in drawn)
    # the first draws past the fixed training conditions are ones the expert demonstrates
    X = rollout(task, task.condition("train", 7), task.expert(task.condition("train", 7), rng, noise=0.0)).X
    assert task.final_distance(X[None], task.condition("train", 7))[0] < 0.05
