"""gcl-pipeline features --autoencoder.decoder-scale / --training.slowness-weight / --training.lr: they
reach FeatureSettings' nested tables, only the flags given override the config, their help shows
FeatureSettings' defaults, and a bad value is one line on stderr naming the setting."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from gcl.cli.main import _settings, build_parser, main
from gcl.perception import FeatureSettings
from gcl.pipelines.config import stage_settings
from gcl.pipelines.stages import plan_features

# flag -> (table, field) of FeatureSettings
FLAGS = {"--autoencoder.decoder-scale": ("autoencoder", "decoder_scale"),
         "--training.slowness-weight": ("training", "slowness_weight"), "--training.lr": ("training", "lr")}


def _planned(settings: dict):
    """The features stage as the CLI plans it from ``settings`` (the flags and the DATASET input)."""
    return plan_features(stage_settings("features", {k: v for k, v in settings.items() if k != "dataset"}),
                         settings["dataset"])


def _resolved(settings: dict) -> tuple:
    key = _planned(settings).spec.settings  # what the stage trains with (and its cache key)
    return tuple(key[table][field] for table, field in FLAGS.values())


def test_flags_reach_the_feature_settings(tmp_path: Path) -> None:
    argv = ["features", str(tmp_path), "--autoencoder.decoder-scale", "0.5", "--training.slowness-weight", "0.25",
            "--training.lr", "3e-4", "--autoencoder.points", "8", "--autoencoder.image-size", "48x64",
            "--output", "x"]
    settings = _settings(build_parser().parse_args(argv))
    assert settings == {"dataset": str(tmp_path),
                        "autoencoder": {"decoder_scale": 0.5, "points": 8, "image_size": "48x64"},
                        "training": {"slowness_weight": 0.25, "lr": 3e-4}}
    assert _resolved(settings) == (0.5, 0.25, 3e-4)
    options = stage_settings("features", {k: v for k, v in settings.items() if k != "dataset"})
    assert options.training.lr == 3e-4 and options.autoencoder.points == 8
    assert options.autoencoder.image_size == (48, 64)


def test_only_given_flags_override_the_config(tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text("[features.autoencoder]\npoints = 16\ndecoder_scale = 0.5\n"
                   "[features.training]\nslowness_weight = 2.0\nlr = 0.01\n")
    args = build_parser().parse_args(["features", str(tmp_path), "--config", str(cfg), "--training.lr", "0.002"])
    assert _settings(args) == {"dataset": str(tmp_path), "autoencoder": {"points": 16, "decoder_scale": 0.5},
                               "training": {"slowness_weight": 2.0, "lr": 0.002}}
    args = build_parser().parse_args(["features", str(tmp_path)])
    defaults = FeatureSettings()
    assert _resolved(_settings(args)) == (defaults.autoencoder.decoder_scale, defaults.training.slowness_weight,
                                          defaults.training.lr)


def test_help_explains_each_flag_with_its_default() -> None:
    out = subprocess.run([sys.executable, "-m", "gcl.cli.main", "features", "--help"], capture_output=True,
                         text=True, timeout=120, check=True).stdout
    text = " ".join(out.split())  # argparse wraps the help text
    defaults = FeatureSettings()
    for flag, (table, field) in FLAGS.items():
        assert flag in text
        after = text.split(flag, 1)[1].split(" --", 1)[0]  # this flag's help, up to the next flag
        assert f"(default: {getattr(getattr(defaults, table), field):g})" in after, (flag, after)
    assert "[features.autoencoder] settings" in text and "[features.training] settings" in text
    assert "g_slow" in text and "Adam learning rate" in text


@pytest.mark.parametrize("flag,value", [("--autoencoder.decoder-scale", "1.5"), ("--autoencoder.decoder-scale", "0"),
                                        ("--training.lr", "0"), ("--training.lr", "-1e-3"), ("--training.lr", "nan"),
                                        ("--training.slowness-weight", "-1"), ("--training.slowness-weight", "inf")])
def test_an_out_of_range_value_is_one_line_exit_1(flag: str, value: str, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "f"
    assert main(["features", str(tmp_path), f"{flag}={value}", "--output", str(out)]) == 1  # = for negatives
    lines = capsys.readouterr().err.strip().splitlines()
    table, field = FLAGS[flag]
    assert len(lines) == 1 and f"features.{table}.{field}: " in lines[0] and "Traceback" not in lines[0], lines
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
    cfg.write_text("[features.training]\nlr = 'fast'\n")
    assert main(["features", str(tmp_path), "--config", str(cfg), "--output", str(tmp_path / "f")]) == 1
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and f"{cfg}: features.training.lr: expected a number, got 'fast'" in lines[0], lines


@pytest.mark.parametrize("key, home", [("lr = 0.01", "[features.training] lr"),
                                       ("points = 8", "[features.autoencoder] points"),
                                       ("image_size = [64, 64]", "[features.autoencoder] image_size")])
def test_an_old_flat_features_config_names_the_new_home(key: str, home: str, tmp_path: Path,
                                                        capsys: pytest.CaptureFixture) -> None:
    cfg = tmp_path / "old.toml"
    cfg.write_text(f"[features]\n{key}\n")
    assert main(["features", str(tmp_path), "--config", str(cfg), "--output", str(tmp_path / "f")]) == 1
    lines = capsys.readouterr().err.strip().splitlines()
    name = key.split(" ")[0]
    assert len(lines) == 1 and f"{cfg}: features.{name}: this setting moved to {home}" in lines[0], lines


def test_camera_repeats_tracking_and_write_dataset_flags(tmp_path: Path) -> None:
    argv = ["features", str(tmp_path), "--camera", "agentview", "--camera", "reachview", "--tracking.process-noise",
            "2.5", "--no-tracking.kalman", "--pruning.max-duplicate-distance", "0", "--training.validation-fraction",
            "0.2", "--write-dataset", str(tmp_path / "out"), "--output", "x"]
    settings = _settings(build_parser().parse_args(argv))
    assert settings["cameras"] == ["agentview", "reachview"]
    assert settings["tracking"] == {"process_noise": 2.5, "kalman": False}
    options = stage_settings("features", {k: v for k, v in settings.items() if k != "dataset"})
    assert options.cameras == ["agentview", "reachview"] and options.write_dataset == tmp_path / "out"
    assert options.pruning.max_duplicate_distance == 0 and options.training.validation_fraction == 0.2
    key = _planned(settings).spec.settings
    assert key["cameras"] == ["agentview", "reachview"] and key["tracking"]["kalman"] is False
    assert "write_dataset" not in key  # a copy made from the output, not part of it
    out = subprocess.run([sys.executable, "-m", "gcl.cli.main", "features", "--help"], capture_output=True,
                         text=True, timeout=120, check=True).stdout
    text = " ".join(out.split())
    assert "--camera NAME" in text and "repeatable" in text and "--write-dataset OUT" in text
    assert "[features.tracking] settings" in text and "--tracking.presence-gate" in text


def test_write_dataset_inside_the_dataset_is_one_line_before_any_work(tmp_path: Path,
                                                                      capsys: pytest.CaptureFixture) -> None:
    dataset = tmp_path / "ds"
    dataset.mkdir()
    out = tmp_path / "features"
    assert main(["features", str(dataset), "--write-dataset", str(dataset / "copy"), "--output", str(out)]) == 1
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "--write-dataset: must lie apart from the dataset" in lines[0], lines
    assert not out.exists() and list(dataset.iterdir()) == []
