"""gcl-pipeline features --decoder-scale / --slowness-weight / --lr: they reach FeatureSettings, only
the flags given override the config, their help shows FeatureSettings' defaults, and a bad value is
one line on stderr."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from gcl.cli.main import _settings, build_parser, main
from gcl.perception import FeatureSettings
from gcl.pipelines.stages import plan_features

FLAGS = {"--decoder-scale": "decoder_scale", "--slowness-weight": "slowness_weight", "--lr": "lr"}


def test_flags_reach_the_feature_settings(tmp_path: Path) -> None:
    argv = ["features", str(tmp_path), "--decoder-scale", "0.5", "--slowness-weight", "0.25", "--lr", "3e-4",
            "--output", "x"]
    settings = _settings(build_parser().parse_args(argv))
    assert settings == {"dataset": str(tmp_path), "decoder_scale": 0.5, "slowness_weight": 0.25, "lr": 3e-4}
    resolved = plan_features(settings).spec.settings  # what the stage trains with (and its cache key)
    assert (resolved["decoder_scale"], resolved["slowness_weight"], resolved["lr"]) == (0.5, 0.25, 3e-4)
    assert FeatureSettings(**{k: v for k, v in settings.items() if k != "dataset"}).train_settings().lr == 3e-4


def test_only_given_flags_override_the_config(tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text("[features]\npoints = 16\ndecoder_scale = 0.5\nslowness_weight = 2.0\nlr = 0.01\n")
    args = build_parser().parse_args(["features", str(tmp_path), "--config", str(cfg), "--lr", "0.002"])
    assert _settings(args) == {"dataset": str(tmp_path), "points": 16, "decoder_scale": 0.5,
                               "slowness_weight": 2.0, "lr": 0.002}
    args = build_parser().parse_args(["features", str(tmp_path)])
    resolved = plan_features(_settings(args)).spec.settings
    defaults = FeatureSettings()
    assert (resolved["decoder_scale"], resolved["slowness_weight"], resolved["lr"]) == (
        defaults.decoder_scale, defaults.slowness_weight, defaults.lr)


def test_help_explains_each_flag_with_its_default() -> None:
    out = subprocess.run([sys.executable, "-m", "gcl.cli.main", "features", "--help"], capture_output=True,
                         text=True, timeout=120, check=True).stdout
    text = " ".join(out.split())  # argparse wraps the help text
    defaults = FeatureSettings()
    for flag, field in FLAGS.items():
        assert flag in text
        assert f"(default {getattr(defaults, field)!r}" in text
    assert "g_slow" in text and "Adam learning rate" in text


@pytest.mark.parametrize("flag,value", [("--decoder-scale", "1.5"), ("--decoder-scale", "0"), ("--lr", "0"),
                                        ("--lr", "-1e-3"), ("--lr", "nan"), ("--slowness-weight", "-1"),
                                        ("--slowness-weight", "inf")])
def test_an_out_of_range_value_is_one_line_exit_1(flag: str, value: str, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "f"
    assert main(["features", str(tmp_path), f"{flag}={value}", "--output", str(out)]) == 1  # = for negatives
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and flag in lines[0] and "Traceback" not in lines[0], lines
    assert not out.exists()


@pytest.mark.parametrize("flag", list(FLAGS))
def test_a_non_number_is_a_usage_error_exit_2(flag: str, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["features", str(tmp_path), flag, "fast", "--output", str(tmp_path / "f")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    errors = [line for line in err if "error:" in line]  # argparse: the usage line(s), then one error line
    assert len(errors) == 1 and flag in errors[0] and "invalid float value: 'fast'" in errors[0], err


def test_a_non_number_in_the_config_is_one_line_exit_1(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text("[features]\nlr = 'fast'\n")
    assert main(["features", str(tmp_path), "--config", str(cfg), "--output", str(tmp_path / "f")]) == 1
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "--lr: expected a number, got 'fast'" in lines[0], lines
