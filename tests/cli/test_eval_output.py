"""`gcl-pipeline eval` prints a table of the report (variant × split: success, metric, rollouts) and
refuses --video, with one line and nothing on disk, on a task without cameras."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gcl.cli.main import main
from gcl.pipelines.config import stage_settings
from gcl.pipelines.generate import generate_demos
from gcl.pipelines.trainer import train


@pytest.fixture(scope="module")
def nav_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("evalout")
    generate_demos("nav2d", 2, root / "demos", seed=0)
    train(stage_settings("train", {"task": "nav2d", "conditions": [0, 1], "iterations": 1, "samples_per_iter": 2,
                                   "ioc_steps": 5, "gps": {"steps": 10, "conditions": 0, "hidden": [8, 8]}}),
          root / "demos", None, root / "run")
    return root / "run"


def test_eval_prints_a_table_of_the_report(nav_run: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "ev"
    assert main(["eval", str(nav_run), "--conditions", "train,random", "--count", "3", "--rollouts", "2",
                 "--output", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["variant", "split", "success", "true", "cost", "final", "dist", "rollouts"]
    assert set(lines[1]) <= {"-", " "}
    records = json.loads((out / "report.json").read_text())["records"]
    rows = [line.split() for line in lines[2 : 2 + len(records)]]
    assert [(r[0], r[1]) for r in rows] == [(r["variant"], r["split"]) for r in records]
    for row, rec in zip(rows, records, strict=True):
        assert row[2] == f"{100 * rec['success_rate']:.0f}%" and float(row[3]) == pytest.approx(rec["true_cost"], rel=1e-3)
        n = {"train": 2, "random": 3}[rec["split"]]
        assert int(row[5]) == rec["rollouts"] == n * (1 if rec["variant"] == "global" else 2)
    assert lines[-2] == f"report: {out / 'report.json'}" and lines[-1] == str(out)


def test_video_on_a_task_without_cameras_is_refused_in_one_line(nav_run: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "ev"
    assert main(["eval", str(nav_run), "--video", "--output", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"gcl-pipeline: error: {nav_run}: eval.video: task nav2d has no cameras to render videos "
                   "from (leave out --video)"]
    assert not out.exists()


def test_run_with_video_on_a_task_without_cameras_is_refused_before_any_stage(tmp_path: Path, capsys) -> None:
    cfg = tmp_path / "run.toml"
    cfg.write_text('[ingest]\ngenerate = "nav2d"\nepisodes = 2\n[train]\ntask = "nav2d"\n[eval]\nvideo = true\n')
    assert main(["run", "--config", str(cfg), "--output", str(tmp_path / "out")]) == 1
    assert capsys.readouterr().err.strip().splitlines() == [
        "gcl-pipeline: error: eval.video: task nav2d has no cameras to render videos from (leave out video)"]
    assert not (tmp_path / "out").exists()
