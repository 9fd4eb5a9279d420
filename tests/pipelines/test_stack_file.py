"""A robomimic-schema Stack file from the scripted expert on robosuite 1.5 (gcl.pipelines.scripted_demos)
ingests, trains and evaluates with no --task and the defaults; its demos first succeed at different
steps, and the horizon covers every training demo's first success."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from gcl.pipelines import stages
from gcl.pipelines.config import stage_settings
from gcl.pipelines.scripted_demos import write_stack_file

SMALL = {"iterations": 1, "samples_per_iter": 2, "ioc_steps": 5}


@pytest.fixture(scope="module")
def stack_file(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    path = tmp_path_factory.mktemp("stack") / "stack.hdf5"
    return path, write_stack_file(path, demos=4, valid=1, seed=0, max_steps=120, after_success=20)


def test_the_file_is_in_robomimic_schema(stack_file: tuple[Path, dict]) -> None:
    path, made = stack_file
    with h5py.File(path, "r") as f:
        env_args = json.loads(f["data"].attrs["env_args"])
        assert env_args["env_name"] == "Stack" and env_args["type"] == 1
        assert env_args["env_kwargs"]["reward_shaping"] is False
        assert [m.decode() for m in f["mask/valid"][()]] == ["demo_3"]
        for i, (steps, first) in enumerate(zip(made["lengths"], made["first_success"], strict=True)):
            g = f[f"data/demo_{i}"]
            assert g["actions"].shape == (steps, 7) and g.attrs["num_samples"] == steps
            assert "object" in g["obs"] and "robot0_proprio-state" not in g["obs"]
            assert set(g["next_obs"]) == set(g["obs"]) and "model_file" in g.attrs
            rewards, dones = g["rewards"][()], g["dones"][()]
            assert np.flatnonzero(rewards)[0] == first and set(np.unique(rewards)) == {0.0, 1.0}
            assert not dones[:first].any() and dones[first:].all()  # done_mode 2


def test_a_stack_file_trains_and_evaluates_with_the_defaults(stack_file: tuple[Path, dict],
                                                             tmp_path: Path) -> None:
    path, made = stack_file
    ds = stages.ingest(stage_settings("ingest", {}), tmp_path / "ds", source=path).path
    run = stages.train(stages.train_settings(dict(SMALL), ds), ds, tmp_path / "run").path
    ev = stages.evaluate(stage_settings("eval", {"conditions": "test", "rollouts": 1, "workers": 1}), run,
                         tmp_path / "eval").path
    report = json.loads((ev / "report.json").read_text())
    assert report["task"] == "dataset:Stack"
    assert report["training_demos"] == 3 and report["demos_succeeding_within_horizon"] == 3
    task = json.loads((run / "task" / "task.json").read_text())
    assert "excluded" not in task["conditions"] and report["horizon"] == task["horizon"]
    firsts = [c["first_success"] for c in task["conditions"]["train"]]
    assert firsts == made["first_success"][:3] and len(set(firsts)) == 3
    assert all(s < task["horizon"] for s in firsts)
    assert task["horizon"] == min(made["lengths"][:3])  # the demos are truncated, never padded
    assert {r["variant"] for r in report["records"]} >= {"initial", "controller"}
    assert all(len(r["per_condition"]) == 1 for r in report["records"])
