"""Every train output holds TensorBoard event files with one point per iteration: the controllers' and
π_θ's success on the training conditions, true cost, learned cost of demos and samples, KL, η, IOC
loss; read back with tensorboard's own EventAccumulator. A resumed run has each point once."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from gcl import config
from gcl.algorithms.robot_policy import sample_policy
from gcl.algorithms.rollouts import score
from gcl.pipelines import checkpoint as ckpt
from gcl.pipelines.config import stage_settings
from gcl.pipelines.generate import generate_demos
from gcl.pipelines.run_dir import load_robot_policy, load_run
from gcl.pipelines.train_log import LOG_DIR, SCALARS
from gcl.pipelines.trainer import train

RAW = {"task": "nav2d", "conditions": [0, 1], "iterations": 3, "samples_per_iter": 3, "ioc_steps": 5, "seed": 2,
       "gps": {"steps": 20, "conditions": 0, "hidden": [16, 16]}}
TAGS = ("success_rate", "global_success_rate", "true_cost", "global_true_cost", "cost_demos", "cost_samples",
        "kl", "eta", "ioc_loss", "global_loss", "ess", "samples", "final_distance")


@pytest.fixture(scope="module")
def demos(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("log") / "demos"
    generate_demos("nav2d", 4, root, seed=0)
    return root


@pytest.fixture(scope="module")
def logged_run(demos: Path) -> Path:
    work = demos.parent / "run"
    train(stage_settings("train", RAW), demos, None, work)
    return work


def _events(run: Path) -> dict[str, list[tuple[int, float]]]:
    acc = EventAccumulator(str(run / LOG_DIR))
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def test_the_event_files_hold_one_point_per_iteration(logged_run: Path) -> None:
    events = _events(logged_run)
    assert {f"train/{t}" for t in TAGS} <= set(events)
    for tag in TAGS:
        assert [s for s, _ in events[f"train/{tag}"]] == [1, 2, 3], tag
    history = [h for h in json.loads((logged_run / "history.json").read_text()) if h["controller"] != "final"]
    for key in ("success_rate", "true_cost", "kl", "ioc_loss", "global_loss"):
        np.testing.assert_allclose([v for _, v in events[f"train/{key}"]], [h[key] for h in history], rtol=1e-6)
    etas = [np.mean([c["eta"] for c in h["conditions"]]) for h in history]
    np.testing.assert_allclose([v for _, v in events["train/eta"]], etas, rtol=1e-6)
    (final,) = [h for h in json.loads((logged_run / "history.json").read_text()) if h["controller"] == "final"]
    assert events["final/success_rate"] == [(3, pytest.approx(final["success_rate"]))]
    # the last point of π_θ is the saved policy's own score on the training conditions
    run = load_run(logged_run)
    robot = load_robot_policy(logged_run)
    scores = [score(run.task, c, sample_policy(run.task, c, robot, 1))
              for c in (run.task.condition("train", i) for i in (0, 1))]
    assert events["train/global_success_rate"][-1][1] == pytest.approx(np.mean([s["success_rate"] for s in scores]))
    assert events["train/global_true_cost"][-1][1] == pytest.approx(np.mean([s["true_cost"] for s in scores]),
                                                                     rel=1e-5)
    points = json.loads((logged_run / LOG_DIR / SCALARS).read_text())
    assert [p["step"] for p in points] == [1, 2, 3, 3] and points[-1]["final"] is True
    assert all(v > 0 for _, v in events["train/cost_samples"])  # Σ_t of a sum of squares


class _Killed(RuntimeError):
    """Stands in for a kill after an iteration's log, before its checkpoint."""


def test_a_run_resumed_after_a_kill_has_each_point_once(demos: Path, logged_run: Path, tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    real = ckpt.save_checkpoint

    def die_at_three(work_dir, iteration, *args, **kwargs):
        if iteration == 3:
            raise _Killed("killed before checkpoint 3")
        return real(work_dir, iteration, *args, **kwargs)

    work = tmp_path / "run"
    with monkeypatch.context() as m:
        m.setattr(ckpt, "save_checkpoint", die_at_three)
        with pytest.raises(_Killed):
            train(stage_settings("train", RAW), demos, None, work)
    assert [p["step"] for p in json.loads((work / LOG_DIR / SCALARS).read_text())] == [1, 2, 3]  # ahead by one
    train(stage_settings("train", RAW), demos, None, work, resume=True)
    got, want = _events(work), _events(logged_run)
    assert set(got) == set(want)
    for tag in want:
        assert [s for s, _ in got[tag]] == [s for s, _ in want[tag]], tag
        np.testing.assert_allclose([v for _, v in got[tag]], [v for _, v in want[tag]], rtol=1e-9, err_msg=tag)
    assert len(list((work / LOG_DIR).glob("events.out.tfevents.*"))) == 1
    from gcl.pipelines.trainer import resume_key

    other_logs = config.merge(RAW, {"log": {"wandb": True, "global_rollouts": False}})
    assert resume_key(stage_settings("train", other_logs)) == resume_key(stage_settings("train", RAW))


def test_behaviour_cloning_logs_its_loss_and_logs_can_be_turned_off(demos: Path, tmp_path: Path) -> None:
    train(stage_settings("train", config.merge(RAW, {"ioc": {"method": "bc"}})), demos, None, tmp_path / "bc")
    events = _events(tmp_path / "bc")
    assert [s for s, _ in events["train/bc_loss"]] == [1, 2, 3]
    assert [s for s, _ in events["train/global_success_rate"]] == [1, 2, 3]
    off = config.merge(RAW, {"iterations": 1, "log": {"tensorboard": False, "global_rollouts": False}})
    train(stage_settings("train", off), demos, None, tmp_path / "off")
    assert not list((tmp_path / "off" / LOG_DIR).glob("events.*"))
    points = json.loads((tmp_path / "off" / LOG_DIR / SCALARS).read_text())
    assert "train/global_success_rate" not in points[0]["scalars"] and "train/kl" in points[0]["scalars"]


def test_eval_curves_show_success_and_the_global_policy_from_the_logs(logged_run: Path, tmp_path: Path) -> None:
    from gcl.pipelines.config import EvalSettings
    from gcl.pipelines.evaluate import evaluate, global_curve
    from gcl.plots import moving_band

    events = _events(logged_run)
    curve = global_curve(load_run(logged_run).log_points, "success_rate")
    assert curve == [(3.0 * s, pytest.approx(v)) for s, v in events["train/global_success_rate"]]
    evaluate(EvalSettings(rollouts=1), logged_run, tmp_path / "ev", workers=1)
    report = json.loads((tmp_path / "ev" / "report.json").read_text())
    assert set(report["curves"]) == {"success_rate", "true_cost", "final_distance"}
    for name in report["curves"].values():
        assert (tmp_path / "ev" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    mean, std = moving_band([0.0, 1.0, 2.0, 3.0, 10.0], 3)
    np.testing.assert_allclose(mean, [0.5, 1.0, 2.0, 5.0, 6.5])
    np.testing.assert_allclose(std, [0.5, np.std([0, 1, 2]), np.std([1, 2, 3]), np.std([2, 3, 10]), 3.5])


def test_wandb_logs_offline_into_the_run_folder(demos: Path, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("WANDB_SILENT", "true")
    monkeypatch.setenv("WANDB_DIR", str(tmp_path / "elsewhere"))  # the run folder wins: dir= is given
    for name in ("WANDB_CACHE_DIR", "WANDB_CONFIG_DIR", "WANDB_DATA_DIR"):  # wandb's own files stay in the test's
        monkeypatch.setenv(name, str(tmp_path / "wandb_home" / name))
    raw = config.merge(RAW, {"iterations": 2, "log": {"wandb": True, "global_rollouts": False}})
    train(stage_settings("train", raw), demos, None, tmp_path / "run")
    runs = list((tmp_path / "run" / "wandb").glob("offline-run-*/run-*.wandb"))
    assert len(runs) == 1
    assert not [p for p in (tmp_path / "run").rglob("*") if p.is_symlink()]
    from wandb.proto import wandb_internal_pb2
    from wandb.sdk.internal import datastore

    store = datastore.DataStore()
    store.open_for_scan(str(runs[0]))
    logged: dict[int, dict[str, float]] = {}
    while (data := store.scan_data()) is not None:
        record = wandb_internal_pb2.Record()
        record.ParseFromString(data)
        if record.WhichOneof("record_type") == "history":
            logged[record.history.step.num] = {"/".join(i.nested_key) or i.key: json.loads(i.value_json)
                                               for i in record.history.item}
    points = json.loads((tmp_path / "run" / LOG_DIR / SCALARS).read_text())
    assert sorted(logged) == [1, 2]
    for point in points:
        for tag, value in point["scalars"].items():
            assert logged[point["step"]][tag] == pytest.approx(value), tag
