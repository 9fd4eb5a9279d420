"""Per-task learner defaults reach the cost learner's settings unless train settings override them."""

from __future__ import annotations

import pytest

from gcl.envs import get_task
from gcl.errors import UserError
from gcl.pipelines.gcl_loop import TrainSettings, ioc_settings


def test_task_defaults_and_overrides_reach_the_ioc_settings() -> None:
    peg, nav = get_task("peg7"), get_task("nav2d")
    assert ioc_settings(TrainSettings(task="peg7"), peg, peg.dX).lcr_weight == peg.ioc_lcr_weight == 0.0
    assert ioc_settings(TrainSettings(task="nav2d"), nav, nav.dX).lcr_weight == nav.ioc_lcr_weight == 0.1
    assert ioc_settings(TrainSettings(task="peg7", lcr_weight=0.5), peg, peg.dX).lcr_weight == 0.5
    default = ioc_settings(TrainSettings(task="nav2d"), nav, nav.dX)
    assert default.action_weight == nav.ioc_torque_weight
    assert ioc_settings(TrainSettings(task="nav2d", wu=0.2), nav, nav.dX).action_weight == 0.2
    # peg7 and lift demand a falling demo cost (Eq. 6 as cbfinn/gps runs it); the others keep the paper's margin
    lift = get_task("lift")
    for task in (peg, lift):
        assert ioc_settings(TrainSettings(task=task.name), task, task.dX).mono_weight == task.ioc_mono_weight == 100.0
        assert ioc_settings(TrainSettings(task=task.name), task, task.dX).mono_margin == task.ioc_mono_margin == -1.0
    assert (default.mono_weight, default.mono_margin) == (nav.ioc_mono_weight, nav.ioc_mono_margin) == (1.0, 1.0)
    overridden = ioc_settings(TrainSettings(task="peg7", mono_weight=0.0, mono_margin=1.0), peg, peg.dX)
    assert (overridden.mono_weight, overridden.mono_margin) == (0.0, 1.0)
    # peg7's cost sees the 6 target-relative dimensions only
    assert ioc_settings(TrainSettings(task="peg7"), peg, peg.dX).inputs == tuple(range(14, 20))


def test_step_multiplier_range_reaches_the_trajectory_optimiser() -> None:
    from gcl.pipelines.policy_step import traj_opt_settings

    default = traj_opt_settings(TrainSettings(task="peg7"))
    assert (default.min_step_mult, default.max_step_mult) == (0.1, 2.0)
    chosen = traj_opt_settings(TrainSettings(task="peg7", min_step_mult=0.01, max_step_mult=4.0, kl_step=0.5))
    assert (chosen.min_step_mult, chosen.max_step_mult, chosen.kl_step) == (0.01, 4.0, 0.5)
    with pytest.raises(UserError, match="min_step_mult"):
        TrainSettings(task="peg7", min_step_mult=3.0).validate()
