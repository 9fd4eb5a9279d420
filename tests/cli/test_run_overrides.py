"""`gcl-pipeline run --config FILE --STAGE.NAME VALUE`: every stage setting is a flag over the file,
typed and checked as the TOML is; relative paths in FILE mean the same from any working folder."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gcl.cli.main import _settings, build_parser, main

CONFIG = """
seed = 0
[ingest]
input = "demos"
[train]
task = "nav2d"
conditions = [0]
iterations = 3
ioc_steps = 5
[train.gps]
conditions = 0
[train.ioc]
method = "gcl"
w_u = 0.2
[eval]
rollouts = 1
"""


def _tables(*argv: str) -> dict:
    return _settings(build_parser().parse_args(["run", *argv]))


def test_stage_flags_override_the_file_table_by_table(tmp_path: Path) -> None:
    cfg = tmp_path / "run.toml"
    cfg.write_text(CONFIG)
    tables = _tables("--config", str(cfg), "--train.iterations", "2", "--train.ioc.method", "relent",
                     "--eval.count", "3", "--train.traj-opt.kl-step", "0.3", "--no-train.global-policy")
    train = tables["train"]
    assert train["iterations"] == 2 and train["ioc"] == {"method": "relent", "w_u": 0.2}
    assert train["traj_opt"] == {"kl_step": 0.3} and train["global_policy"] is False
    assert train["ioc_steps"] == 5 and train["gps"] == {"conditions": 0}  # the file's, where no flag is given
    assert tables["eval"] == {"rollouts": 1, "count": 3} and tables["seed"] == 0
    assert tables["ingest"]["input"] == str(tmp_path / "demos")  # relative to the config's folder
    # a stage the file has no table for gets one from its flags
    assert _tables("--config", str(cfg), "--features.autoencoder.points", "4")["features"] == {"autoencoder": {"points": 4}}


@pytest.mark.parametrize(("flag", "value"), [("--train.bogus", "1"), ("--train.iterations", "two"),
                                              ("--train.ioc.method", "nope"), ("--eval.bogus.count", "3")])
def test_unknown_or_mistyped_flag_is_a_usage_error_naming_it(tmp_path: Path, capsys, flag: str, value: str) -> None:
    cfg = tmp_path / "run.toml"
    cfg.write_text(CONFIG)
    with pytest.raises(SystemExit) as exit_:
        main(["run", "--config", str(cfg), flag, value, "--output", str(tmp_path / "o")])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert flag in err if "bogus" in flag else value in err
    assert not (tmp_path / "o").exists()


def test_out_of_range_flag_is_one_line_before_any_work(tmp_path: Path, capsys) -> None:
    cfg = tmp_path / "run.toml"
    cfg.write_text(CONFIG)
    assert main(["run", "--config", str(cfg), "--train.traj-opt.kl-step", "-1", "--output", str(tmp_path / "o")]) == 1
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines == [f"gcl-pipeline: error: {cfg}: train.traj_opt.kl_step: must be > 0, got -1.0"]
    assert not (tmp_path / "o").exists()


def test_relative_paths_of_a_stage_config_resolve_against_its_folder(tmp_path: Path, monkeypatch) -> None:
    (tmp_path / "conf").mkdir()
    cfg = tmp_path / "conf" / "features.toml"
    cfg.write_text('[features]\ndataset = "../demos"\nencoder = "enc"\nwrite_dataset = "/abs/out"\n')
    monkeypatch.chdir(tmp_path / "conf")
    args = build_parser().parse_args(["features", "--config", "features.toml", "--output", "x"])
    got = _settings(args)
    assert got["dataset"] == str(tmp_path / "conf" / "../demos") and got["encoder"] == str(tmp_path / "conf" / "enc")
    assert got["write_dataset"] == "/abs/out"
    run = tmp_path / "conf" / "run.toml"
    run.write_text('[ingest]\ninput = "lerobot/pusht"\n[train]\ntask = "nav2d"\n[eval]\n')
    assert _tables("--config", str(run))["ingest"]["input"] == "lerobot/pusht"  # no such file: a hub repo id
    (tmp_path / "conf" / "lerobot" / "pusht").mkdir(parents=True)
    assert _tables("--config", str(run))["ingest"]["input"] == str(tmp_path / "conf" / "lerobot/pusht")


def test_run_from_another_folder_with_an_override_completes(tmp_path: Path, monkeypatch) -> None:
    folder = tmp_path / "project"
    assert main(["ingest", "--generate", "nav2d", "--episodes", "2", "--output", str(folder / "demos")]) == 0
    (folder / "run.toml").write_text(CONFIG)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert main(["run", "--config", "../project/run.toml", "--train.iterations", "1", "--eval.count", "2",
                 "--output", "out"]) == 0
    train = json.loads((elsewhere / "out/train/manifest.json").read_text())["settings"]
    assert train["iterations"] == 1 and train["ioc"]["w_u"] == 0.2
    assert {r["iteration"] for r in json.loads((elsewhere / "out/train/history.json").read_text())} == {1}
    assert json.loads((elsewhere / "out/eval/manifest.json").read_text())["settings"]["count"] == 2
