"""train's flags (generated from TrainSettings and its nested tables) reach the settings; an old flat
config or flag is refused naming the setting's new home; --help shows each flag with its default."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from gcl.cli.main import _settings, build_parser, main
from gcl.pipelines.config import stage_settings


def test_train_flags_reach_the_settings() -> None:
    argv = ["train", "--task", "peg7", "--demos", "d", "--conditions", "0,2", "--split", "test", "--ioc-steps", "30",
            "--traj-opt.kl-step", "0.5", "--ioc.w-u", "0.05", "--cost-inputs", "tip_dx,tip_dy", "--init.variance",
            "0.003", "--traj-opt.max-ent", "--ioc.lcr-weight", "0", "--ioc.mono-weight", "2", "--ioc.mono-margin",
            "-1", "--ioc.method", "relent", "--init.source", "random", "--ioc.hidden", "24,30", "--output", "x"]
    settings = _settings(build_parser().parse_args(argv))
    assert settings["demos"] == Path("d")
    assert settings["ioc"] == {"w_u": 0.05, "lcr_weight": 0.0, "mono_weight": 2.0, "mono_margin": -1.0,
                               "method": "relent", "hidden": [24, 30]}
    options = stage_settings("train", {k: v for k, v in settings.items() if k != "demos"})
    assert options.cost_inputs == ("tip_dx", "tip_dy")
    assert (options.conditions, options.split, options.ioc_steps, options.traj_opt.kl_step, options.ioc.w_u,
            options.init.variance, options.traj_opt.max_ent, options.ioc.lcr_weight, options.ioc.mono_weight,
            options.ioc.mono_margin, options.ioc.method, options.init.source, options.ioc.hidden) == (
        [0, 2], "test", 30, 0.5, 0.05, 0.003, True, 0.0, 2.0, -1.0, "relent", "random", (24, 30))
    no = _settings(build_parser().parse_args(["train", "--no-traj-opt.max-ent", "--output", "x"]))
    assert no == {"traj_opt": {"max_ent": False}}


def test_flags_not_given_leave_the_defaults() -> None:
    settings = _settings(build_parser().parse_args(["train", "--task", "nav2d", "--output", "x"]))
    assert settings == {"task": "nav2d"}


def test_a_bad_condition_list_exits_2(capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["train", "--conditions", "0,a", "--output", "x"])
    assert exc.value.code == 2
    assert "--conditions" in (err := capsys.readouterr().err) and "comma-separated values" in err


def test_an_old_flat_flag_is_a_usage_error(capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["train", "--kl-step", "0.3", "--output", "x"])
    assert exc.value.code == 2
    assert "unrecognized arguments: --kl-step" in capsys.readouterr().err


def _error_line(capsys: pytest.CaptureFixture) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in lines[0], lines
    return lines[0]


@pytest.mark.parametrize("key, home", [("kl_step = 0.3", "[train.traj_opt] kl_step"),
                                       ("method = 'relent'", "[train.ioc] method"),
                                       ("init = 'random'", "[train.init] source"),
                                       ("init_variance = 0.01", "[train.init] variance")])
def test_an_old_flat_config_names_the_new_home(key: str, home: str, tmp_path: Path,
                                               capsys: pytest.CaptureFixture) -> None:
    cfg = tmp_path / "old.toml"
    cfg.write_text(f"[train]\ntask = 'nav2d'\n{key}\n")
    out = tmp_path / "run"
    assert main(["train", "--config", str(cfg), "--demos", str(tmp_path), "--output", str(out)]) == 1
    line = _error_line(capsys)
    name = key.split(" ")[0]
    assert line.startswith(f"gcl-pipeline: error: {cfg}: train.{name}: this setting moved to {home}"), line
    assert not out.exists()


@pytest.mark.parametrize("toml, words", [("[train]\niterations = 2.5\n", "train.iterations: expected an integer, got 2.5"),
                                         ("[train.ioc]\nmethod = 1\n", "train.ioc.method: expected a string, got 1"),
                                         ("[train.traj_opt]\nmax_ent = 'yes'\n",
                                          "train.traj_opt.max_ent: expected a boolean"),
                                         ("[train.traj_opt]\nkl_step = -1.0\n",
                                          "train.traj_opt.kl_step: must be > 0, got -1.0"),
                                         ("[train.ioc]\nbogus = 1\n", "train.ioc.bogus: unknown setting")])
def test_a_bad_value_in_a_config_names_the_setting_and_the_file(toml: str, words: str, tmp_path: Path,
                                                                capsys: pytest.CaptureFixture) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text(toml)
    out = tmp_path / "run"
    assert main(["train", "--config", str(cfg), "--demos", str(tmp_path), "--output", str(out)]) == 1
    line = _error_line(capsys)
    assert f"{cfg}: {words}" in line, line
    assert not out.exists()


def test_a_bad_flag_value_names_the_setting(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "run"
    assert main(["train", "--demos", str(tmp_path), "--traj-opt.kl-step=-1", "--output", str(out)]) == 1
    assert "train.traj_opt.kl_step: must be > 0, got -1.0" in _error_line(capsys)
    assert not out.exists()


def test_help_shows_the_nested_flags_with_their_defaults() -> None:
    out = subprocess.run([sys.executable, "-m", "gcl.cli.main", "train", "--help"], capture_output=True,
                         text=True, timeout=120, check=True).stdout
    text = " ".join(out.split())  # argparse wraps the help text
    for table in ("[train.init] settings", "[train.ioc] settings", "[train.traj_opt] settings",
                  "[train.dynamics_prior] settings"):
        assert table in text
    for flag, default in [("--iterations N", "(default: 10)"), ("--samples-per-iter N", "(default: 5)"),
                          ("--cost-inputs NAME,...", "(default: all)"), ("--init.source {demo,random}", "(default: demo)"),
                          ("--init.variance X", "(default: 0.03)"), ("--ioc.method {gcl,relent,piirl,bc}", "(default: gcl)"),
                          ("--ioc.learning-rate X", "(default: 0.01)"), ("--ioc.w-u X", "(default: 0.01)"),
                          ("--ioc.hidden A,B,...", "(default: 42,42)"), ("--traj-opt.kl-step X", "(default: 1)"),
                          ("--traj-opt.min-step-mult X", "(default: 0.1)"),
                          ("--traj-opt.max-ent, --no-traj-opt.max-ent", "(default: false)")]:
        assert flag in text, flag
        after = text.split(flag, 1)[1].split(" --", 1)[0]  # this flag's help, up to the next flag
        assert default in after, (flag, after)
    assert "--kl-step" not in text.replace("--traj-opt.kl-step", "")
