"""The horizon T of a task built from demos never uses a demo cut before its first success: T covers
every training demo's first success (the recorded ``next.done``), a demo that cannot fit is left out
with one warning line naming it, and an explicit ``--horizon`` that cuts demos names them. The file's
demos succeed at different steps: gcl.pipelines.lift_file's scripted expert, which waits
before acting in one demo (robosuite and h5py only, robomimic's schema)."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from gcl.errors import UserError
from gcl.pipelines import stages
from gcl.pipelines.config import stage_settings
from gcl.pipelines.lift_file import ScriptedLift, make_lift_file
from gcl.pipelines.dataset_task import (build_dataset_task, choose_horizon, dataset_demos, dataset_source,
                                        horizon_report)

WAITS = [0, 20, 0, 0]  # steps the expert holds still before acting, per demo: demo_1 succeeds 20 steps later


@pytest.fixture(scope="module")
def late(tmp_path_factory) -> tuple[Path, Path, dict[str, int]]:
    """(a Lift file of 4 demos, demo_3 valid, demo_1 slow; its dataset; each demo's first success step)."""
    base = tmp_path_factory.mktemp("horizon")
    waits = iter(WAITS)

    class Waiting(ScriptedLift):
        def __init__(self) -> None:
            super().__init__()
            self.wait = next(waits, 0)

        def __call__(self, obs):
            if self.wait > 0:
                self.wait -= 1
                return np.array([0, 0, 0, 0, 0, 0, -1.0])
            return super().__call__(obs)

    make_lift_file(base / "lift.hdf5", demos=4, valid=1, seed=0, images=False, max_steps=100, expert=Waiting)
    with h5py.File(base / "lift.hdf5") as f:
        first = {name: int(np.flatnonzero(f["data"][name]["dones"][()])[0]) for name in f["data"]}
    stages.ingest(stage_settings("ingest", {}), base / "ds", source=base / "lift.hdf5")
    return base / "lift.hdf5", base / "ds", first


def _build(ds: Path, tmp: Path, horizon: int | None = None):
    return build_dataset_task(ds, dataset_source(ds), (), horizon, tmp / "task" / "models")


def _warnings(capsys) -> list[str]:
    return [line for line in capsys.readouterr().err.splitlines() if line.startswith("warning:")]


def test_the_horizon_covers_every_training_demos_first_success(late, tmp_path, capsys) -> None:
    path, ds, first = late
    lengths = {name: len(h5py.File(path)["data"][name]["actions"]) for name in first}
    train = ("demo_0", "demo_1", "demo_2")
    assert first["demo_1"] >= min(lengths[n] for n in train)  # the shortest demo would cut demo_1 before success
    capsys.readouterr()
    dtask = _build(ds, tmp_path)
    T = dtask.task.horizon
    used = dtask.task.spec.conditions["train"]
    assert [c["demo"] for c in used] == ["demo_0", "demo_2"]
    assert all(c["first_success"] == first[c["demo"]] < T <= lengths[c["demo"]] for c in used)
    assert T == min(lengths["demo_0"], lengths["demo_2"])  # the longest T that keeps them
    assert dtask.task.spec.conditions["excluded"] == [{"demo": "demo_1", "episode": 1, "first_success":
                                                       first["demo_1"], "why": f"its first success is at step "
                                                       f"{first['demo_1']}"}]
    warnings = _warnings(capsys)
    assert len(warnings) == 1 and "demo demo_1: left out of training" in warnings[0]
    assert f"first success is at step {first['demo_1']}" in warnings[0] and "keeps 2 of 3" in warnings[0]
    assert dataset_demos(ds, dtask, None, None).Z.shape[:2] == (2, T)
    assert horizon_report(dtask.task, None) == {"horizon": T, "training_demos": 2, "demos_succeeding_within_horizon": 2}


def test_an_explicit_short_horizon_warns_naming_the_demos_it_cuts(late, tmp_path, capsys) -> None:
    _, ds, first = late
    capsys.readouterr()
    dtask = _build(ds, tmp_path, horizon=first["demo_0"])  # demo_0's success is after its action at that step
    warnings = _warnings(capsys)
    assert len(warnings) == 1 and f"train.horizon T={first['demo_0']} cuts training demos" in warnings[0]
    for name in ("demo_0", "demo_1", "demo_2"):
        assert (f"{name} (first success at step {first[name]})" in warnings[0]) == (first[name] >= first["demo_0"])
    assert [c["demo"] for c in dtask.task.spec.conditions["train"]] == ["demo_0", "demo_1", "demo_2"]
    report = horizon_report(dtask.task, None)
    assert report["demos_succeeding_within_horizon"] == sum(first[n] < first["demo_0"] for n in ("demo_0", "demo_1",
                                                                                                   "demo_2"))


def test_the_rule_on_lengths_and_first_successes(tmp_path, capsys) -> None:
    names = {i: f"d{i}" for i in range(4)}

    def choose(lengths, first, horizon=None):
        return choose_horizon(tmp_path, dict(enumerate(lengths)), None if first is None else dict(enumerate(first)),
                              horizon, names)

    fits = choose([40, 50, 45], [30, 35, 20])
    assert (fits.T, fits.kept, fits.left_out) == (40, [0, 1, 2], {})  # every demo fits: the shortest, as before
    slow = choose([40, 70, 45, 42], [30, 65, 20, 35])
    assert (slow.T, slow.kept, slow.left_out) == (40, [0, 2, 3], {1: "its first success is at step 65"})
    short = choose([20, 70, 65, 60], [15, 50, 40, 45])
    assert (short.T, short.kept, short.left_out) == (60, [1, 2, 3], {0: "it ends after 20 steps, before T"})
    never = choose([40, 50], [None, 30])
    assert (never.T, never.kept) == (50, [1]) and "never succeeds" in never.left_out[0]
    unrecorded = choose([40, 50], None)
    assert (unrecorded.T, unrecorded.kept, unrecorded.first_success) == (40, [0, 1], None)
    assert "records no success (next.done)" in capsys.readouterr().err
    with pytest.raises(UserError, match=r"no training demo succeeds in its recording; give --horizon T"):
        choose([40, 50], [None, None])
    with pytest.raises(UserError, match=r"shorter than the horizon T=45"):
        choose([40, 50], [10, 10], horizon=45)


def test_train_and_eval_report_the_horizon(late, tmp_path) -> None:
    """An explicit horizon that cuts demo_1: task.json records each training demo's first success and
    report.json how many of them succeed within T."""
    _, ds, first = late
    T = first["demo_0"] + 1
    raw = {"iterations": 1, "samples_per_iter": 2, "ioc_steps": 5, "horizon": T}
    run = stages.train(stages.train_settings(raw, ds), ds, tmp_path / "run").path
    spec = json.loads((run / "task" / "task.json").read_text())
    assert spec["horizon"] == T
    assert {c["demo"]: c["first_success"] for c in spec["conditions"]["train"]} == {n: first[n] for n in
                                                                                    ("demo_0", "demo_1", "demo_2")}
    ev = stages.evaluate(stage_settings("eval", {"conditions": "test", "rollouts": 1}), run, tmp_path / "eval")
    report = json.loads((ev.path / "report.json").read_text())
    within = sum(first[n] < T for n in ("demo_0", "demo_1", "demo_2"))
    assert 1 <= within < 3
    assert (report["horizon"], report["training_demos"], report["demos_succeeding_within_horizon"]) == (T, 3, within)
