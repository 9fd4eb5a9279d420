"""gcl.load_policy(run_dir): a trained run with lerobot's policy interface (reset, select_action on a
batch of observations, config.input_features/output_features), for π_θ, BC and the controllers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

import gcl
from gcl import config
from gcl.algorithms.robot_policy import policy_trajectory
from gcl.errors import UserError
from gcl.pipelines.config import stage_settings
from gcl.pipelines.generate import generate_demos
from gcl.pipelines.run_dir import load_robot_policy, load_run
from gcl.pipelines.trainer import train

RAW = {"task": "nav2d", "conditions": [0, 1], "iterations": 1, "samples_per_iter": 3, "ioc_steps": 5, "seed": 1,
       "gps": {"steps": 20, "conditions": 0, "hidden": [16, 16]}}


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Tiny nav2d runs: GCL with π_θ, GCL without it, and behaviour cloning."""
    root = tmp_path_factory.mktemp("policy")
    generate_demos("nav2d", 4, root / "demos", seed=0)
    raws = {"gcl": RAW, "no_global": config.merge(RAW, {"global_policy": False}),
            "bc": config.merge(RAW, {"ioc": {"method": "bc"}})}
    for name, raw in raws.items():
        train(stage_settings("train", raw), root / "demos", None, root / name)
    return {name: root / name for name in raws}


def _episode(policy, task, cond) -> np.ndarray:
    """lerobot's loop: reset, then one select_action per step on a batch of one observation."""
    env = task.make_env(cond)
    try:
        x = env.reset()
        policy.reset()
        X = []
        for _ in range(task.horizon):
            X.append(np.asarray(x, dtype=np.float64))
            u = policy.select_action({"observation.state": torch.as_tensor(x, dtype=torch.float32)[None]})
            assert tuple(u.shape) == (1, task.dU) and u.dtype == torch.float32
            x = env.step(u[0].numpy().astype(np.float64))
    finally:
        env.close()
    return np.stack(X)


def test_the_global_policy_has_lerobots_interface_and_drives_the_robot_as_eval_does(runs) -> None:
    from lerobot.configs.types import FeatureType, PolicyFeature

    policy = gcl.load_policy(runs["gcl"])
    assert policy.variant == "global"
    assert policy.config.input_features == {"observation.state": PolicyFeature(FeatureType.STATE, (4,))}
    assert policy.config.output_features == {"action": PolicyFeature(FeatureType.ACTION, (2,))}
    assert policy.config.env_state_feature is None and policy.config.robot_state_feature.shape == (4,)
    run = load_run(runs["gcl"])
    x = torch.tensor([[0.2, -0.1, 0.0, 0.0], [-0.5, 0.4, 0.1, 0.0]])
    first = policy.select_action({"observation.state": x})
    assert tuple(first.shape) == (2, 2)
    robot = load_robot_policy(runs["gcl"])
    for b in range(2):
        np.testing.assert_allclose(first[b].numpy(), robot.act(0, x[b].double().numpy()), rtol=1e-6, atol=1e-6)
    second = policy.select_action({"observation.state": x})  # π_θ sees t/T: the count is kept between calls
    assert policy.step == 2 and not torch.equal(first, second)
    policy.reset()
    assert policy.step == 0 and torch.equal(policy.select_action({"observation.state": x}), first)
    cond = run.task.random_conditions(1, seed=3)[0]
    expected = policy_trajectory(run.task, cond, robot).X
    np.testing.assert_allclose(_episode(policy, run.task, cond), expected, rtol=1e-5, atol=1e-5)


def test_controllers_keep_their_step_and_take_the_nearest_trained_condition(runs) -> None:
    run = load_run(runs["no_global"])
    task = run.task
    policy = gcl.load_policy(runs["no_global"])
    assert policy.variant == "controller"
    starts = [task.initial_state(task.condition("train", c)) for c in (0, 1)]
    batch = {"observation.state": torch.as_tensor(np.stack([starts[1], starts[0]]), dtype=torch.float32)}
    lo, hi = task.action_low, task.action_high
    for t in range(3):
        u = policy.select_action(batch).numpy()
        for row, c in enumerate((1, 0)):
            want = np.clip(run.final[c].mean_action(t, batch["observation.state"][row].double().numpy()), lo, hi)
            np.testing.assert_allclose(u[row], want, rtol=1e-5, atol=1e-5)
    assert policy.step == 3
    policy.reset()
    pinned = gcl.load_policy(runs["no_global"], "initial", condition=0)
    u = pinned.select_action(batch).numpy()
    for row in range(2):
        want = np.clip(run.initial[0].mean_action(0, batch["observation.state"][row].double().numpy()), lo, hi)
        np.testing.assert_allclose(u[row], want, rtol=1e-5, atol=1e-5)
    with pytest.raises(UserError, match="batch size 1 changed within the episode"):
        pinned.select_action({"observation.state": batch["observation.state"][:1]})
    for _ in range(task.horizon + 2):  # past T the last step's gains
        pinned.select_action(batch)
    assert pinned.step == task.horizon + 3


def test_behaviour_cloning_and_bad_requests(runs) -> None:
    bc = gcl.load_policy(runs["bc"])
    assert bc.variant == "global" and tuple(bc.select_action({"observation.state": torch.zeros(1, 4)}).shape) == (1, 2)
    with pytest.raises(UserError, match="a bc run has no local controllers"):
        gcl.load_policy(runs["bc"], "controller")
    with pytest.raises(UserError, match="the run has no global policy"):
        gcl.load_policy(runs["no_global"], "global")
    with pytest.raises(UserError, match="variant 'reopt': not one of global, controller, initial"):
        gcl.load_policy(runs["gcl"], "reopt")
    with pytest.raises(UserError, match="condition 7: not a trained condition"):
        gcl.load_policy(runs["gcl"], "controller", condition=7)
    policy = gcl.load_policy(runs["gcl"])
    with pytest.raises(UserError, match=r"observation.state: missing"):
        policy.select_action({"observation.image": torch.zeros(1, 3, 8, 8)})
    one = policy.select_action({"observation.state": torch.zeros(4)})  # one observation: a batch of one
    policy.reset()
    batched = policy.select_action({"observation.state": torch.zeros(1, 4)})
    assert tuple(one.shape) == (1, 2) and torch.equal(one, batched)
    with pytest.raises(UserError, match=r"observation.state: expected shape \(B, 4\), got \(1, 3\)"):
        policy.select_action({"observation.state": torch.zeros(1, 3)})
    with pytest.raises(UserError, match="NaN"):
        policy.select_action({"observation.state": torch.full((1, 4), float("nan"))})
