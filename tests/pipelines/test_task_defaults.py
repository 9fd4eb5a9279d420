"""Per-task learner defaults (gcl/configs/tasks/<task>.toml) reach the train settings unless the user's
settings override them; a settings object built in Python has the field defaults only."""

from __future__ import annotations

import tomllib

import pytest

from gcl.envs import TASKS, get_task
from gcl.errors import UserError
from gcl.algorithms.settings import TrainSettings
from gcl.pipelines.config import TASK_DEFAULTS_DIR, stage_settings, task_defaults
from gcl.algorithms.gcl_loop import cost_inputs


def _train(**raw):
    return stage_settings("train", raw)


def test_task_files_hold_the_learner_defaults() -> None:
    with open(TASK_DEFAULTS_DIR / "peg7.toml", "rb") as fh:
        assert tomllib.load(fh)["train"]["ioc"]["lcr_weight"] == 0.0
    assert task_defaults("nav2d") == {"iterations": 30, "ioc": {"w_u": 0.05}, "traj_opt": {"kl_step": 0.3},
                                      "gps": {"conditions": 32, "hidden": [128, 128], "steps": 300}}
    assert task_defaults("reacher3") == {"iterations": 30, "ioc": {"mono_weight": 100.0, "mono_margin": -1.0},
                                         "traj_opt": {"kl_step": 0.3}, "gps": {"conditions": 6}}
    assert task_defaults("lift") == {"cost_inputs": ["eef_x-cube_x", "eef_y-cube_y", "eef_z-cube_z", "eef_vx", "eef_vy",
                                                     "eef_vz", "finger_l", "finger_r", "cube_z"],
                                     "init": {"variance": 0.01}, "ioc": {"mono_weight": 100.0, "mono_margin": -1.0},
                                     "gps": {"demo_weight": 1.0, "conditions": 6}}
    assert task_defaults("peg7")["ioc"] == {"lcr_weight": 0.0, "mono_weight": 100.0, "mono_margin": -1.0}
    # every file names a built-in task or a robosuite env family of dataset tasks, and every task's file builds
    from gcl.envs.robosuite_dataset import DEFAULT_STATES

    families = {f"robosuite_{env}" for env in DEFAULT_STATES}
    assert {p.stem for p in TASK_DEFAULTS_DIR.glob("*.toml")} <= set(TASKS) | families
    for task in TASKS:
        _train(task=task)


def test_task_defaults_and_overrides_reach_the_ioc_settings() -> None:
    peg, nav = _train(task="peg7"), _train(task="nav2d")
    assert peg.ioc.lcr_weight == 0.0 and nav.ioc.lcr_weight == 0.1
    assert _train(task="peg7", ioc={"lcr_weight": 0.5}).ioc.lcr_weight == 0.5
    assert nav.ioc.w_u == 0.05 and peg.ioc.w_u == 0.01
    assert _train(task="nav2d", ioc={"w_u": 0.2}).ioc.w_u == 0.2
    # peg7 and lift demand a falling demo cost (Eq. 6 as cbfinn/gps runs it); the others keep the paper's margin
    for task in ("peg7", "lift"):
        s = _train(task=task)
        assert (s.ioc.mono_weight, s.ioc.mono_margin) == (100.0, -1.0), task
    assert (nav.ioc.mono_weight, nav.ioc.mono_margin) == (1.0, 1.0)
    # the step size and iteration count tuned on val per task; a user's setting still wins
    reacher = _train(task="reacher3")
    assert (reacher.iterations, reacher.traj_opt.kl_step, nav.traj_opt.kl_step, peg.traj_opt.kl_step) == (30, 0.3, 0.3, 1.0)
    assert (nav.iterations, peg.iterations) == (30, 10)
    assert _train(task="reacher3", iterations=5).iterations == 5
    overridden = _train(task="peg7", ioc={"mono_weight": 0.0, "mono_margin": 1.0})
    assert (overridden.ioc.mono_weight, overridden.ioc.mono_margin) == (0.0, 1.0)
    # a user value for one key of a table keeps the task file's others
    assert overridden.ioc.lcr_weight == 0.0
    # nav2d's global policy: guide conditions and a wider S-step; reacher3's: guide conditions; the field defaults elsewhere
    assert (nav.gps.conditions, nav.gps.hidden, nav.gps.steps) == (32, (128, 128), 300)
    assert (peg.gps.conditions, peg.gps.hidden, peg.gps.steps) == (0, (64, 64), 100)
    assert (reacher.gps.conditions, reacher.gps.hidden) == (6, (64, 64))
    assert _train(task="nav2d", gps={"conditions": 0}).gps.hidden == (128, 128)
    # q_0's variance: lift's own, the field default elsewhere, a user value over both
    assert _train(task="lift").init.variance == 0.01 and nav.init.variance == 0.03
    assert _train(task="lift", init={"variance": 0.03}).init.variance == 0.03
    # peg7's cost sees the 6 target-relative dimensions only
    task = get_task("peg7")
    assert peg.cost_inputs == ("tip_dx", "tip_dy", "tip_dz", "top_dx", "top_dy", "top_dz")
    assert cost_inputs(peg, task, task.dX) == tuple(range(14, 20))
    assert _train(task="peg7", cost_inputs=["all"]).cost_inputs == ("all",)
    # lift's cost sees the gripper relative to the cube, not where the cube is on the table
    lift = get_task("lift")
    seen = cost_inputs(_train(task="lift"), lift, lift.dX)
    i = lift.state_names.index
    assert {(i("eef_x"), i("cube_x")), (i("eef_y"), i("cube_y")), i("cube_z")} <= set(seen)
    assert i("cube_x") not in seen and i("cube_y") not in seen and i("eef_x") not in seen


def test_settings_built_in_python_do_not_get_the_task_file() -> None:
    direct = TrainSettings(task="peg7")
    assert direct.ioc.lcr_weight == 0.1 and direct.cost_inputs == ("all",)
    assert (direct.ioc.mono_weight, direct.ioc.mono_margin) == (1.0, 1.0)
    assert direct != _train(task="peg7")


def test_step_multiplier_range_reaches_the_trajectory_optimiser() -> None:
    default = _train(task="peg7").traj_opt
    assert (default.min_step_mult, default.max_step_mult, default.kl_step) == (0.1, 2.0, 1.0)
    chosen = _train(task="peg7", traj_opt={"min_step_mult": 0.01, "max_step_mult": 4.0, "kl_step": 0.5}).traj_opt
    assert (chosen.min_step_mult, chosen.max_step_mult, chosen.kl_step) == (0.01, 4.0, 0.5)
    with pytest.raises(UserError, match="train.traj_opt.min_step_mult: 3.0 is above max_step_mult") as err:
        _train(task="peg7", traj_opt={"min_step_mult": 3.0})
    assert "\n" not in str(err.value)
