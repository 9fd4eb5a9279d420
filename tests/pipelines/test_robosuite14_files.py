"""Files as robomimic 0.3 and robosuite 1.4.1 write them (tests/data/robomimic, made with those tools:
its README says how) ingest, train and evaluate on robosuite 1.5 with no --task and the defaults:
the old controller config converted, the demos' 1.4 model XMLs upgraded, robomimic's observation
names (``object``) read live, the horizon covering every training demo's first success."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gcl.errors import UserError
from gcl.pipelines import stages
from gcl.pipelines.config import stage_settings

DATA = Path(__file__).resolve().parents[1] / "data" / "robomimic"
SMALL = {"iterations": 1, "samples_per_iter": 2, "ioc_steps": 5}


def _train_and_eval(source: Path, tmp_path: Path, raw: dict, features: dict | None = None,
                    split: str = "test") -> dict:
    ds = stages.ingest(stage_settings("ingest", {}), tmp_path / "ds", source=source).path
    feat = None
    if features is not None:
        feat = stages.features(stage_settings("features", features), ds, tmp_path / "features").path
    run = stages.train(stages.train_settings(raw, ds), ds, tmp_path / "run", features=feat).path
    ev = stages.evaluate(stage_settings("eval", {"conditions": split, "rollouts": 1, "workers": 1}), run,
                         tmp_path / "eval").path
    return json.loads((ev / "report.json").read_text())


def test_a_robomimic_v141_lift_file_trains_with_the_defaults(tmp_path: Path) -> None:
    report = _train_and_eval(DATA / "lift" / "low_dim_v141.hdf5", tmp_path, dict(SMALL))
    assert report["task"] == "dataset:Lift"
    assert report["training_demos"] == 2 and report["demos_succeeding_within_horizon"] == 2
    task = json.loads((tmp_path / "run" / "task" / "task.json").read_text())
    assert all(c["first_success"] < task["horizon"] for c in task["conditions"]["train"])
    assert {r["variant"] for r in report["records"]} >= {"initial", "controller"}


@pytest.mark.parametrize("env", ["can", "square", "door"])
def test_robomimic_v141_files_of_other_envs_train(env: str, tmp_path: Path) -> None:
    # their scripted demos never succeed, so the horizon is given (the default refuses them)
    report = _train_and_eval(DATA / env / "low_dim_v141.hdf5", tmp_path, SMALL | {"horizon": 30})
    assert report["horizon"] == 30 and report["demos_succeeding_within_horizon"] == 0
    assert all(0.0 <= r["success_rate"] <= 1.0 for r in report["records"])


def test_a_robosuite_141_native_file_trains(tmp_path: Path) -> None:
    # 3 demos and no masks: all are training demos (every fifth is a test one), scored on themselves
    report = _train_and_eval(DATA / "lift" / "demo.hdf5", tmp_path, dict(SMALL), split="train")
    assert report["task"] == "dataset:Lift" and len(report["records"][0]["per_condition"]) == 3
    with pytest.raises(UserError, match="eval.conditions: dataset:Lift has no test conditions"):
        stages.evaluate(stage_settings("eval", {"conditions": "test"}), tmp_path / "run", tmp_path / "ev2")
    assert not (tmp_path / "ev2").exists()


def test_a_robomimic_v141_image_file_trains_on_its_own_feature_points(tmp_path: Path) -> None:
    features = {"autoencoder": {"points": 4, "channels": [8, 8], "image_size": [32, 32]}, "training": {"epochs": 1}}
    report = _train_and_eval(DATA / "lift" / "image_v141.hdf5", tmp_path, dict(SMALL), features)
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    kept = len(json.loads((tmp_path / "features" / "config.json").read_text())["kept"])
    assert meta["vision"] and meta["dZ"] == 11 + 4 * kept
    assert report["records"]


def test_rendered_demo_features_are_what_a_rollout_from_the_demo_start_sees(tmp_path: Path) -> None:
    # a demo's rendered points at t = 0 come from the frame at its recorded start: the frame every
    # rollout from that condition starts with, so the points of demos and samples agree bit for bit
    from gcl.algorithms.rollouts import initial_state
    from gcl.pipelines.dataset_task import build_dataset_task, dataset_demos, dataset_source
    from gcl.perception.training import single_thread
    from gcl.pipelines.demos import load_live_features

    ds = stages.ingest(stage_settings("ingest", {}), tmp_path / "ds", source=DATA / "lift" / "image_v141.hdf5").path
    features = {"autoencoder": {"points": 4, "channels": [8, 8], "image_size": [32, 32]}, "training": {"epochs": 1}}
    feat = stages.features(stage_settings("features", features), ds, tmp_path / "features").path
    dtask = build_dataset_task(ds, dataset_source(ds), (), None, tmp_path / "task" / "models")
    live = load_live_features(feat, dtask.task)
    with single_thread():  # as train runs both (torch's result may depend on its thread count)
        rendered = dataset_demos(ds, dtask, live, feat, rendered=True)
        recorded = dataset_demos(ds, dtask, live, feat, rendered=False)
        starts = [initial_state(dtask.task, c, live) for c in dtask.task.fixed_conditions("train")]
    dX = dtask.task.dX
    assert rendered.Z.shape == recorded.Z.shape and rendered.Z.shape[2] > dX
    np.testing.assert_array_equal(rendered.Z[..., :dX], recorded.Z[..., :dX])  # the state is the file's
    for j, z0 in enumerate(starts):  # (the file's x_0 is stored as float32, the live one is not)
        np.testing.assert_array_equal(rendered.Z[j, 0, dX:], z0[dX:])
    assert not np.array_equal(rendered.Z, recorded.Z)  # the file's frames are not the live renderer's
    # an episode without its MuJoCo states, or states of another size: one line naming it
    condition = dtask.task.fixed_conditions("train")[0]
    with pytest.raises(UserError, match=r"step 0: sim_state: 3 values"):
        dtask.task.replay_frames(condition, np.zeros((2, 3)), live.cameras, *live.image_size)
    del dtask.dataset.episodes[dtask.train_episodes[0]].extras["observation.sim_state"]
    with pytest.raises(UserError, match=r"episode \d+: observation.sim_state: missing"):
        dataset_demos(ds, dtask, live, feat, rendered=True)
