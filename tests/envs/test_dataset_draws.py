"""Random conditions of a task built from demos come from the env's own initializer: robosuite's
non-deterministic reset (placement sampler, robot initialization noise) on a training demo's model,
seeded from the draw's generator, kept as a MuJoCo state that a reset restores exactly. The Lift file
is made with robosuite and h5py (gcl.pipelines.lift_file); the other envs' models come
straight from ``robosuite.make``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gcl.envs import Condition
from gcl.envs.robosuite_common import import_robosuite, isolated_global_rng, panda_controller_config
from gcl.envs.robosuite_dataset import DatasetTaskSpec, RobosuiteDatasetTask, StateMap
from gcl.errors import UserError

STATE = StateMap(("robot0_eef_pos", "robot0_eef_pos@vel", "robot0_gripper_qpos", "cube_pos"), (3, 3, 2, 3), 0.05)


def _spec(env_name: str, env_kwargs: dict, state: StateMap, train: list[dict], test: list[dict]) -> DatasetTaskSpec:
    return DatasetTaskSpec(env_name, env_kwargs, state, tuple(f"action_{i}" for i in range(7)), 20, (),
                           {"train": train, "test": test})


@pytest.fixture(scope="module")
def lift(tmp_path_factory, lift_demo_task) -> tuple[Path, DatasetTaskSpec]:
    """(the task folder, the spec) of a robomimic-format file of 3 scripted Lift demos: 2 train, 1 test."""
    base = tmp_path_factory.mktemp("draws")
    _, env_args, conditions = lift_demo_task(base, demos=3, valid=1)
    return base, _spec("Lift", env_args["env_kwargs"], STATE, conditions[:2], conditions[2:])


def _states(conditions: list[Condition]) -> np.ndarray:
    return np.array([c.params["initial_state"] for c in conditions])


def test_draws_repeat_from_their_seed_whatever_ran_before(lift) -> None:
    root, spec = lift
    task = RobosuiteDatasetTask(spec, root)
    drawn = task.random_conditions(6, seed=3)
    other = RobosuiteDatasetTask(spec, root)
    env = other.make_env(other.conditions("test")[0])  # another demo's model and an episode beforehand
    env.reset()
    env.step(np.ones(7))
    again = other.random_conditions(6, seed=3)
    assert [c.params for c in again] == [c.params for c in drawn]
    moved = _states(task.random_conditions(6, seed=4))
    assert not any(np.array_equal(a, b) for a in moved for b in _states(drawn))
    assert {c.params["model_of"] for c in drawn} <= {"demo_0", "demo_1"}
    task.close()
    other.close()


def test_a_drawn_condition_restores_exactly(lift) -> None:
    root, spec = lift
    task = RobosuiteDatasetTask(spec, root)
    drawn = task.random_conditions(4, seed=0)
    fixed = _states(task.conditions("train") + task.conditions("test"))
    for cond in drawn[::-1] + task.conditions("test") + drawn:  # other starts and models in between
        x0 = task.make_env(cond).reset()
        state = task.robosuite().sim.get_state().flatten()
        np.testing.assert_array_equal(state, cond.params["initial_state"])
        if cond.split == "random":
            assert not any(np.array_equal(state, s) for s in fixed)
            cube = task.robosuite().sim.data.get_joint_qpos(task.robosuite().cube.joints[0])
            np.testing.assert_allclose(x0[-3:], cube[:3], atol=1e-12)
    task.close()


def test_draws_spread_over_robosuites_placement_and_init_noise(lift) -> None:
    """Lift's UniformRandomSampler (cube centre ±3 cm about the table's centre, any yaw) and the Panda's
    Gaussian initialization noise (σ 0.02 rad about its init_qpos), both robosuite's own."""
    root, spec = lift
    task = RobosuiteDatasetTask(spec, root)
    drawn = task.random_conditions(12, seed=1)
    env = task.robosuite()
    sampler, robot = env.placement_initializer, env.robots[0]
    assert (tuple(sampler.x_range), tuple(sampler.y_range)) == ((-0.03, 0.03), (-0.03, 0.03))
    assert robot.initialization_noise == {"magnitude": 0.02, "type": "gaussian"}
    states = _states(drawn)
    cube = states[:, 1 + env.sim.model.get_joint_qpos_addr(env.cube.joints[0])[0]:][:, :7]
    xy = cube[:, :2] - np.asarray(env.table_offset[:2])
    assert np.all(xy >= -0.03) and np.all(xy <= 0.03)
    assert np.all(np.ptp(xy, axis=0) > 0.03)  # spread over the range, not a few mm about a demo's start
    assert np.ptp(cube[:, 3:], axis=0).max() > 0.5  # the yaw varies
    arm = states[:, 1 + np.asarray(robot._ref_joint_pos_indexes)] - np.asarray(robot.init_qpos)
    assert np.all(arm != 0.0) and np.all(np.abs(arm) < 0.1)
    demos = _states(task.conditions("train"))[:, 1 + np.asarray(robot._ref_joint_pos_indexes)]
    assert len({tuple(a) for a in arm}) == len(drawn)  # each draw its own noise, not a demo's arm
    assert not np.isin(arm + np.asarray(robot.init_qpos), demos).any()
    assert 0.01 < arm.std() < 0.04
    nq = env.sim.model.nq
    assert np.all(states[:, 0] == 0.0) and np.all(states[:, 1 + nq:] == 0.0)  # time 0, at rest
    task.close()


def test_a_draw_equal_to_a_fixed_start_is_drawn_again(lift) -> None:
    """A draw is never a fixed condition: a fixed start made equal to the first draw is skipped."""
    root, spec = lift
    one = _spec("Lift", spec.env_kwargs, STATE, spec.conditions["train"][:1], [])
    first = RobosuiteDatasetTask(one, root).draw_condition(np.random.default_rng(7))
    start = {**one.conditions["train"][0], "initial_state": first["initial_state"]}
    clash = _spec("Lift", spec.env_kwargs, STATE, [start], [])
    task = RobosuiteDatasetTask(clash, root)
    restored: list[Condition] = []
    restore = task.restore
    task.restore = lambda c: restored.append(c) or restore(c)  # type: ignore[method-assign]
    drawn = task.draw_condition(np.random.default_rng(7))
    assert len(restored) == 2  # the first draw was the fixed start, the second is new
    assert drawn["initial_state"] != first["initial_state"] and drawn["model_file"] == first["model_file"]
    task.close()


def _made(tmp_path: Path, env_name: str) -> tuple[RobosuiteDatasetTask, dict]:
    """A task whose one training condition is a start of ``robosuite.make(env_name)`` (its model XML, state)."""
    rs = import_robosuite()
    kwargs = {"robots": "Panda", "controller_configs": panda_controller_config("OSC_POSE"), "has_renderer": False,
              "has_offscreen_renderer": False, "use_camera_obs": False, "use_object_obs": True}
    with isolated_global_rng(5):
        env = rs.make(env_name, **kwargs)
        env.reset()
    (tmp_path / f"{env_name}.xml").write_text(env.sim.model.get_xml())
    start = {"demo": "demo_0", "initial_state": [float(v) for v in env.sim.get_state().flatten()],
             "model_file": f"{env_name}.xml"}
    env.close()
    state = StateMap(("robot0_eef_pos",), (3,), 0.05)
    return RobosuiteDatasetTask(_spec(env_name, kwargs, state, [start], []), tmp_path), start


@pytest.mark.parametrize("env_name", ["PickPlaceCan", "NutAssemblySquare", "Stack"])
def test_envs_placing_objects_by_their_joints_draw_and_restore(tmp_path, env_name) -> None:
    task, _ = _made(tmp_path, env_name)
    drawn = task.random_conditions(2, seed=0)
    env = task.robosuite()
    model = env.sim.model._model
    free = [1 + int(model.jnt_qposadr[j]) for j in np.flatnonzero(model.jnt_type == 0)]  # mjJNT_FREE
    objects = _states(drawn)[:, [a + k for a in free for k in range(7)]]
    assert not np.allclose(objects[0], objects[1])
    for cond in drawn:
        task.make_env(cond).reset()
        np.testing.assert_array_equal(env.sim.get_state().flatten(), cond.params["initial_state"])
    task.close()


def test_door_is_refused_in_one_line_and_keeps_its_model(tmp_path) -> None:
    """robosuite's Door places the door by moving a model body, which a condition does not carry."""
    task, start = _made(tmp_path, "Door")
    with pytest.raises(UserError, match=r"random conditions: not supported for Door: .*Door_main by moving model "
                                        r"bodies") as err:
        task.random_conditions(1, seed=0)
    assert "\n" not in str(err.value)
    env = task.robosuite()
    door = env.sim.model.body_name2id(env.door.root_body)
    placed = env.sim.model.body_pos[door].copy(), env.sim.model.body_quat[door].copy()
    fresh, _ = _made(tmp_path, "Door")
    fresh.restore(fresh.conditions("train")[0])
    np.testing.assert_array_equal(placed[0], fresh.robosuite().sim.model.body_pos[door])  # as its XML loads
    np.testing.assert_array_equal(placed[1], fresh.robosuite().sim.model.body_quat[door])
    task.make_env(task.conditions("train")[0]).reset()
    np.testing.assert_array_equal(env.sim.get_state().flatten(), start["initial_state"])
    task.close()
    fresh.close()
