"""`gcl-pipeline run`: the stages chained through the cache; a second run does no work."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gcl.cli.main import main

CONFIG = """
seed = 0
[ingest]
generate = "nav2d"
episodes = 2
[train]
task = "nav2d"
conditions = [0]
iterations = 1
ioc_steps = 5
[train.gps]
conditions = 0
[train.ioc]
method = "gcl"
[eval]
rollouts = 1
"""


@pytest.mark.slow
def test_run_twice_does_no_work_and_a_changed_setting_rebuilds_downstream(tmp_path: Path, capsys) -> None:
    cfg = tmp_path / "run.toml"
    cfg.write_text(CONFIG)
    out = tmp_path / "out"
    assert main(["run", "--config", str(cfg), "--output", str(out)]) == 0
    first = json.loads((out / "run.json").read_text())
    assert [first[s]["cached"] for s in ("ingest", "train", "eval")] == [False, False, False]
    assert (out / "eval" / "report.json").is_file()
    capsys.readouterr()

    assert main(["run", "--config", str(cfg), "--output", str(out)]) == 0
    second = json.loads((out / "run.json").read_text())
    assert all(second[s]["cached"] for s in ("ingest", "train", "eval"))
    assert {s: second[s]["key"] for s in second} == {s: first[s]["key"] for s in first}
    assert "built" not in capsys.readouterr().err

    cfg.write_text(CONFIG.replace("ioc_steps = 5", "ioc_steps = 6"))
    assert main(["run", "--config", str(cfg), "--output", str(out)]) == 0
    third = json.loads((out / "run.json").read_text())
    assert third["ingest"]["cached"] and not third["train"]["cached"] and not third["eval"]["cached"]
    assert third["ingest"]["key"] == first["ingest"]["key"] and third["train"]["key"] != first["train"]["key"]

    # Any single stage reruns offline from the cached upstream artifacts.
    assert main(["eval", str(out / "train"), "--output", str(tmp_path / "ev"), "--conditions", "test",
                 "--seed", "0"]) == 0
    assert json.loads((tmp_path / "ev" / "report.json").read_text())["records"]
