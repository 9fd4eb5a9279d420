"""Rollouts of a task built from demos are independent of the episodes before them: every reset is a
full robosuite reset (gripper, controllers, buffers, MuJoCo's leftovers) and then the demo's start.
The demo file is made with robosuite and h5py (gcl.pipelines.lift_file); the task is built
from its own ``env_args``, ``states[0]`` and ``model_file``, as ``train`` builds it."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from gcl.envs import Condition
from gcl.envs.robosuite_dataset import DatasetTaskSpec, RobosuiteDatasetTask, StateMap
from gcl.errors import UserError

STATE = StateMap(("robot0_eef_pos", "robot0_eef_pos@vel", "robot0_gripper_qpos", "cube_pos"), (3, 3, 2, 3), 0.05)


@pytest.fixture(scope="module")
def demos(tmp_path_factory, lift_demo_task) -> tuple[Path, Path, DatasetTaskSpec]:
    """(the robomimic-format file of 2 scripted Lift demos, the task folder, the task's spec)."""
    base = tmp_path_factory.mktemp("rollouts")
    path, env_args, conditions = lift_demo_task(base, demos=2, valid=0)
    task_spec = DatasetTaskSpec("Lift", env_args["env_kwargs"], STATE, tuple(f"action_{i}" for i in range(7)), 20, (),
                                {"train": conditions, "test": []})
    return path, base, task_spec


def _actions(seed: int, steps: int = 25) -> np.ndarray:
    """Random arm motion; the gripper closes, opens and closes (its command integrates over steps)."""
    U = np.random.default_rng(seed).uniform(-1.0, 1.0, size=(steps, 7))
    U[:, 6] = np.where((np.arange(steps) // 6) % 2 == 0, 1.0, -1.0)
    return U


def _episode(task: RobosuiteDatasetTask, cond: Condition, U: np.ndarray) -> dict[str, np.ndarray]:
    """x_t, the MuJoCo state, the env's reward and success check after each step, from a reset."""
    env = task.make_env(cond)
    X, S, R, ok = [env.reset()], [task.robosuite().sim.get_state().flatten()], [], []
    for u in U:
        X.append(env.step(u))
        S.append(task.robosuite().sim.get_state().flatten())
        R.append(env.reward())
        ok.append(env.success())
    env.close()
    return {"X": np.stack(X), "S": np.stack(S), "R": np.array(R), "ok": np.array(ok)}


def _equal(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> bool:
    return all(np.array_equal(a[k], b[k]) for k in a)


def _moved(cond: Condition, dx: float) -> Condition:
    """The condition's start with the cube moved in x: the same model XML, another MuJoCo state."""
    state = list(cond.params["initial_state"])
    state[1 + 9] += dx  # [time, qpos...]: the Panda's 7 joints and 2 fingers, then the cube's free joint
    return Condition(cond.task, "train", 90, {**cond.params, "initial_state": state})


def test_an_episode_repeats_exactly_whatever_ran_before_on_the_model(demos) -> None:
    _, root, spec = demos
    task = RobosuiteDatasetTask(spec, root)
    first, other = task.conditions("train")
    U, V = _actions(0), _actions(1)
    ref = _episode(task, first, U)
    assert not np.array_equal(ref["S"][0], ref["S"][-1])  # the episode moves the robot
    assert _equal(_episode(task, first, U), ref)  # straight after itself: gripper closed, controllers warm
    _episode(task, other, V)  # another demo's model in between
    assert _equal(_episode(task, first, U), ref)
    _episode(task, _moved(first, 0.03), V)  # the same model, another start
    assert _equal(_episode(task, first, U), ref)
    fresh = RobosuiteDatasetTask(spec, root)
    assert _equal(_episode(fresh, first, U), ref)  # as on a freshly built model
    assert _equal(_episode(fresh, other, V), _episode(task, other, V))
    task.close()
    fresh.close()


def test_each_demo_model_keeps_its_env_and_a_reloaded_one_gives_the_same_episodes(demos) -> None:
    _, root, spec = demos
    task = RobosuiteDatasetTask(spec, root)
    first, other = task.conditions("train")
    assert first.params["model_file"] != other.params["model_file"]
    U, V = _actions(3), _actions(4)
    a, b = _episode(task, first, U), _episode(task, other, V)
    task.restore(first)
    env_a, sim_a = task.robosuite(), task.robosuite().sim
    task.restore(other)
    assert task.robosuite() is not env_a
    task.restore(first)
    assert task.robosuite() is env_a and task.robosuite().sim is sim_a  # switched back: no new sim
    one = RobosuiteDatasetTask(spec, root)
    one.model_envs = 1  # one env, reloading the other model at each switch
    for _ in range(2):
        assert _equal(_episode(one, first, U), a) and _equal(_episode(one, other, V), b)
    assert len(one._envs) == 1
    task.close()
    one.close()


def test_every_reset_starts_from_a_clean_robot(demos) -> None:
    """What robosuite keeps outside the MuJoCo state is the reset's, not the last episode's."""
    _, root, spec = demos
    task = RobosuiteDatasetTask(spec, root)
    cond = task.conditions("train")[0]
    task.restore(cond)
    env = task.robosuite()
    robot = env.robots[0]
    controller = robot.composite_controller
    _episode(task, cond, _actions(2))
    task.restore(cond)
    assert env.timestep == 0 and env.robots[0] is robot
    assert np.array_equal(robot.gripper["right"].current_action, np.zeros(1))  # the integrated gripper command
    assert robot.composite_controller is not controller  # controllers rebuilt: no cached pose or goal
    assert not np.any(robot.recent_qpos.current) and not np.any(robot.recent_actions.current)
    assert not np.any(env.sim.data.qacc_warmstart) and not np.any(env.sim.data.ctrl)
    np.testing.assert_array_equal(env.sim.get_state().flatten(), cond.params["initial_state"])
    task.close()


def test_a_demos_actions_replayed_from_its_start_give_its_states(demos) -> None:
    """The restored start is the recording's exactly: open-loop replay of a demo reproduces it bit for bit,
    on the fast control step (the demos were recorded through robosuite's own env.step)."""
    path, root, spec = demos
    task = RobosuiteDatasetTask(spec, root)
    assert task.step_path == "fast"
    with h5py.File(path) as f:
        for cond in task.conditions("train"):
            _episode(task, _moved(cond, 0.02), _actions(3))  # leftovers on the same model to clean
            group = f["data"][cond.params["demo"]]
            states, actions = group["states"][()], group["actions"][()]
            replay = _episode(task, cond, actions[:-1])
            np.testing.assert_array_equal(replay["S"], states)
    task.close()


def test_a_draw_mid_episode_stops_that_episode(demos) -> None:
    """Drawing a condition resets the shared sim: the episode in progress refuses to step on."""
    _, root, spec = demos
    task = RobosuiteDatasetTask(spec, root)
    env = task.make_env(task.conditions("train")[0])
    env.reset()
    env.step(np.zeros(7))
    task.draw_condition(np.random.default_rng(0))
    with pytest.raises(UserError, match="another episode was reset since this one"):
        env.step(np.zeros(7))
    task.close()
