"""train's protocol flags reach TrainSettings; a bad list is a usage error."""

from __future__ import annotations

import pytest

from gcl.cli.main import _settings, build_parser
from gcl.pipelines.gcl_loop import TrainSettings
from gcl.pipelines.settings import make_settings


def test_train_flags_reach_the_settings() -> None:
    argv = ["train", "--task", "peg7", "--demos", "d", "--conditions", "0,2", "--split", "test", "--ioc-steps", "30",
            "--kl-step", "0.5", "--wu", "0.05", "--cost-inputs", "tip_dx,tip_dy", "--init-variance", "0.003", "--maxent",
            "--lcr-weight", "0", "--mono-weight", "2", "--mono-margin", "-1", "--output", "x"]
    settings = _settings(build_parser().parse_args(argv))
    options = make_settings(TrainSettings, {k: v for k, v in settings.items() if k != "demos"}, "train")
    assert options.cost_inputs == ["tip_dx", "tip_dy"]
    assert (options.conditions, options.split, options.ioc_steps, options.kl_step, options.wu, options.init_variance,
            options.maxent, options.lcr_weight, options.mono_weight, options.mono_margin) == (
        [0, 2], "test", 30, 0.5, 0.05, 0.003, True, 0.0, 2.0, -1.0)


def test_flags_not_given_leave_the_defaults() -> None:
    settings = _settings(build_parser().parse_args(["train", "--task", "nav2d", "--output", "x"]))
    assert settings == {"task": "nav2d"}


def test_a_bad_condition_list_exits_2(capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["train", "--conditions", "0,a", "--output", "x"])
    assert exc.value.code == 2
    assert "comma-separated integers" in capsys.readouterr().err
