"""The fast control step reproduces robosuite's own ``env.step``: over whole episodes with contacts
(the gripper closing on Lift's cube and lifting it) the MuJoCo state and the observations equal
those of robosuite's step on the same model, reset the same way, for OSC_POSE and OSC_POSITION;
an env it does not cover steps through robosuite and says so once."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
import pytest

from gcl.envs.fast_osc import STEP_ENV_VAR, FastOSCStep, fast_step_for, mujoco_c_functions, uncovered
from gcl.envs.lift import TABLE_TOP, LiftTask
from gcl.envs.reach_visual import ReachVisualTask
from gcl.envs.robosuite_common import PandaSim, isolated_global_rng, make_env, panda_controller_config
from gcl.errors import UserError

TOL = 1e-6


@pytest.fixture(scope="module")
def lift() -> LiftTask:
    task = LiftTask()
    yield task
    task.close()


def _raw_lift(arm_type: str, arm: dict[str, Any] | None = None, **kwargs: Any) -> Any:
    """robosuite's Lift with the Panda's arm under ``arm_type`` (its settings overridden by ``arm``),
    no renderer, no camera observations."""
    return make_env("Lift", robots="Panda", controller_configs=panda_controller_config(arm_type, **(arm or {})),
                    has_renderer=False, has_offscreen_renderer=False, use_camera_obs=False, control_freq=20,
                    horizon=1000, ignore_done=True, hard_reset=False, **kwargs)


def _task_episode(task: Any, condition: Any, step: Callable[[np.ndarray], None] | None, U: np.ndarray | None):
    """(U, x_t, qpos, qvel) of one episode of the task's env: the expert's actions when U is None;
    ``step`` (robosuite's ``env.step``) in place of the env's own step when given."""
    env = task.make_env(condition)
    x = env.reset()
    expert = task.expert(condition, np.random.default_rng(0))
    data = task.sim().data
    rows: dict[str, list] = {"U": [], "X": [x], "qpos": [data.qpos.copy()], "qvel": [data.qvel.copy()]}
    for t in range(task.horizon):
        u = expert(t, x) if U is None else U[t]
        if step is None:
            x = env.step(u)
        else:
            step(env._controller_action(task.check_action(u)))
            x = env._state()
        for key, value in (("U", u), ("X", x), ("qpos", data.qpos.copy()), ("qvel", data.qvel.copy())):
            rows[key].append(value)
    return {k: np.array(v) for k, v in rows.items()}


def _close(a: dict[str, np.ndarray], b: dict[str, np.ndarray], keys: tuple[str, ...]) -> None:
    for key in keys:
        np.testing.assert_allclose(a[key], b[key], rtol=0, atol=TOL, err_msg=key)


def _cube_contacts(env: Any) -> int:
    """Contacts between the gripper's geoms and the cube's in the current state."""
    m, d = env.sim.model, env.sim.data
    cube = {m.geom_name2id(g) for g in env.cube.contact_geoms}
    gripper = {i for i in range(m.ngeom) if (m.geom_id2name(i) or "").startswith("gripper0")}
    pairs = {(int(c.geom1), int(c.geom2)) for c in d.contact[: d.ncon]}
    return sum(1 for g1, g2 in pairs if (g1 in cube and g2 in gripper) or (g2 in cube and g1 in gripper))


def test_lift_episodes_equal_robosuites_step_osc_pose(lift) -> None:
    """The lift env's own step (OSC_POSE) against robosuite's env.step, the same actions from the same reset."""
    assert lift.sim().step_path == "fast"
    condition = lift.conditions("train")[1]  # the cube turned and off centre
    fast = _task_episode(lift, condition, None, None)
    reference = _task_episode(lift, condition, lift.sim().env.step, fast["U"])
    _close(fast, reference, ("X", "qpos", "qvel"))
    assert lift.success(fast["X"][None], condition)[0]  # grasped and lifted: the fingers held the cube
    assert fast["X"][-1, 10] > TABLE_TOP + 0.04


def test_reach_visual_episodes_equal_robosuites_step() -> None:
    task = ReachVisualTask()
    assert task.sim().step_path == "fast"
    for condition in task.conditions("train")[:2]:
        fast = _task_episode(task, condition, None, None)
        reference = _task_episode(task, condition, task.sim().env.step, fast["U"])
        _close(fast, reference, ("X", "qpos", "qvel"))
        assert task.success(fast["X"][None], condition)[0]
    task.close()


def _grasp_action(env: Any, script: Any, t: int) -> np.ndarray:
    """Lift's scripted grasp (above the cube, down, close, up) as an OSC_POSE action, or as an
    OSC_POSITION one (dx, dy, dz, grip)."""
    d = env.sim.data
    eef = d.site_xpos[env.robots[0].eef_site_id["right"]]
    u = script.act(t, np.concatenate([eef, np.zeros(5), d.body_xpos[env.cube_body_id]]))
    return u if env.action_dim == 7 else np.concatenate([u[:3], u[6:]])


def _raw_episode(env: Any, step: Callable[[np.ndarray], None], steps: int) -> dict[str, np.ndarray]:
    """qpos, qvel and robosuite's observation vector after each step of the scripted grasp from a reset."""
    task = LiftTask()
    script = task.expert(task.conditions("train")[0], np.random.default_rng(0), 0.0)
    with isolated_global_rng(0):
        env.reset()
    rows: dict[str, list] = {"qpos": [], "qvel": [], "obs": [], "contacts": []}
    for t in range(steps):
        step(_grasp_action(env, script, t))
        obs = env._get_observations(force_update=True)
        rows["qpos"].append(env.sim.data.qpos.copy())
        rows["qvel"].append(env.sim.data.qvel.copy())
        rows["obs"].append(np.concatenate([np.ravel(obs[k]) for k in sorted(obs)]))
        rows["contacts"].append(_cube_contacts(env))
    return {k: np.array(v) for k, v in rows.items()}


@pytest.mark.parametrize("arm_type, arm, lite", [
    ("OSC_POSITION", {}, True),
    ("OSC_POSITION", {}, False),  # MuJoCo's mj_forward + mj_step instead of the split step
    ("OSC_POSE", {"uncouple_pos_ori": False, "input_ref_frame": "world"}, True),  # the kernel's other branches
])
def test_scripted_grasps_equal_robosuites_step(arm_type: str, arm: dict, lite: bool) -> None:
    """OSC_POSITION and OSC_POSE with the gripper on robosuite's own Lift: qpos, qvel and robosuite's
    observations after every step of a grasp and lift."""
    env = _raw_lift(arm_type, arm, lite_physics=lite)
    assert uncovered(env) is None
    fast = FastOSCStep(env)
    steps = 50 if lite else 36  # without lite_physics: up to the closed grasp
    mine = _raw_episode(env, fast.step, steps)
    reference = _raw_episode(env, env.step, steps)
    _close(mine, reference, ("qpos", "qvel", "obs"))
    assert reference["contacts"].max() > 0  # the fingers touch the cube
    if lite:
        assert reference["qpos"][-1, 11] > TABLE_TOP + 0.04  # and lift it (the cube's free joint z)
    assert env.timestep == steps and np.isclose(env.cur_time, steps * env.control_timestep)
    env.close()


def test_compiled_substeps_equal_the_python_loop_bit_for_bit() -> None:
    """The later substeps in one compiled call (MuJoCo's C functions by address) and one by one through
    the bindings: the same calls on the same memory, so the same bits."""
    assert mujoco_c_functions() is not None  # the bindings' library is found: the compiled path runs
    env = _raw_lift("OSC_POSE")
    compiled, loop = FastOSCStep(env), FastOSCStep(env)
    bind = loop._bind

    def bind_without_c(model: Any, data: Any) -> None:
        bind(model, data)
        loop._c_functions = None  # the substeps one by one through the bindings

    loop._bind = bind_without_c
    mine = _raw_episode(env, compiled.step, 40)
    reference = _raw_episode(env, loop.step, 40)
    assert compiled._c_functions is not None and loop._c_functions is None
    for key in ("qpos", "qvel", "obs"):
        np.testing.assert_array_equal(mine[key], reference[key], err_msg=key)
    assert reference["contacts"].max() > 0
    env.close()


def test_uncovered_controller_steps_through_robosuite_and_says_so_once(capsys) -> None:
    env = _raw_lift("OSC_POSE", arm={"interpolation": "linear"})
    assert uncovered(env) == "an OSC interpolator"
    first, second = PandaSim(env), PandaSim(env)
    assert first.step_path == second.step_path == "robosuite"
    lines = [line for line in capsys.readouterr().err.splitlines() if "an OSC interpolator" in line]
    assert len(lines) == 1 and "stepping through robosuite's env.step" in lines[0]
    first.reset()
    before = env.sim.data.qpos.copy()
    first.step(np.r_[np.full(6, 0.5), 1.0])
    assert not np.array_equal(before, env.sim.data.qpos)
    env.close()


def test_the_setting_forces_robosuites_step(lift, monkeypatch) -> None:
    env = lift.sim().env
    monkeypatch.setenv(STEP_ENV_VAR, "robosuite")
    assert fast_step_for(env) is None
    monkeypatch.setenv(STEP_ENV_VAR, "fast")
    assert isinstance(fast_step_for(env), FastOSCStep)
    monkeypatch.setenv(STEP_ENV_VAR, "quick")
    with pytest.raises(UserError, match=f"{STEP_ENV_VAR}: 'quick' is not one of fast, robosuite"):
        fast_step_for(env)
