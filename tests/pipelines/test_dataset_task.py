"""Learning from the user's own demos: a task built from a robomimic / robosuite file's simulator
description (the env rebuilt with robosuite, a condition per demo start, x_t from named
observations, scored by the env itself). Files are made with robosuite and h5py in robomimic's
schema (gcl.pipelines.lift_file) and robosuite's DataCollectionWrapper, never with our writer."""

from __future__ import annotations

import importlib.util
import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from gcl.datasets import load_dataset
from gcl.errors import UserError
from gcl.pipelines import stages
from gcl.pipelines.config import stage_settings
from gcl.pipelines.dataset_task import build_dataset_task, dataset_demos, dataset_source
from gcl.pipelines.lift_file import make_lift_file

ROOT = Path(__file__).resolve().parents[2]


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def lift(tmp_path_factory) -> tuple[Path, Path]:
    """(robomimic-format file of 3 scripted Lift demos, 1 valid, 32x32 frames; its ingested dataset)."""
    base = tmp_path_factory.mktemp("lift")
    make_lift_file(base / "lift.hdf5", demos=3, valid=1, seed=0, image_size=32)
    stages.ingest(stage_settings("ingest", {}), base / "ds", source=base / "lift.hdf5")
    return base / "lift.hdf5", base / "ds"


def _task(ds: Path, tmp: Path, **kw):
    return build_dataset_task(ds, dataset_source(ds), kw.get("state", ()), kw.get("horizon"), tmp / "task" / "models")


def test_the_state_map_round_trips_on_replayed_demos(lift, tmp_path) -> None:
    """Replaying a demo's MuJoCo states in the rebuilt env gives the dataset's x_t, by the same map."""
    path, ds = lift
    dtask = _task(ds, tmp_path)
    task = dtask.task
    assert task.state_names[:6] == ("robot0_eef_pos_0", "robot0_eef_pos_1", "robot0_eef_pos_2",
                                    "robot0_eef_pos_vel_0", "robot0_eef_pos_vel_1", "robot0_eef_pos_vel_2")
    assert task.dX == 11 and task.dU == 7
    demos = dataset_demos(ds, dtask, None, None)
    env = task.robosuite()
    with h5py.File(path) as f:
        for row, i in enumerate(dtask.train_episodes):
            name = task.conditions("train")[row].params["demo"]
            states = f["data"][name]["states"][()]
            task.restore(task.conditions("train")[row])
            live = task.spec.state.live()
            replayed = []
            for t in range(task.horizon):
                env.sim.set_state_from_flattened(states[t])
                env.sim.forward()
                replayed.append(live(env._get_observations(force_update=True), first=t == 0))
            np.testing.assert_allclose(np.stack(replayed), demos.Z[row], atol=2e-4)  # float32 in the dataset


def test_conditions_reset_to_the_demos_exact_initial_states(lift, tmp_path) -> None:
    path, ds = lift
    task = _task(ds, tmp_path).task
    with h5py.File(path) as f:
        for split in ("train", "test"):
            for cond in task.conditions(split):
                env = task.make_env(cond)
                x0 = env.reset()
                start = f["data"][cond.params["demo"]]["states"][0]
                np.testing.assert_array_equal(task.robosuite().sim.get_state().flatten(), start)
                obs = f["data"][cond.params["demo"]]["obs"]
                np.testing.assert_allclose(x0[:3], obs["robot0_eef_pos"][0], atol=1e-9)
                np.testing.assert_allclose(x0[-3:], obs["cube_pos"][0], atol=1e-9)
    assert [c.params["demo"] for c in task.conditions("test")] == ["demo_2"]  # the file's valid mask


def test_a_live_frame_matches_the_datasets_frame(lift, tmp_path) -> None:
    """The same simulator state gives the dataset's (upright) camera frame, up to video compression."""
    _, ds = lift
    task = _task(ds, tmp_path).task
    cond = task.conditions("train")[0]
    env = task.make_env(cond)
    env.reset()
    live = env.render("agentview", 32, 32).astype(np.float64)
    recorded = load_dataset(ds).load_frames("agentview", [cond.params["episode"]])[0][0].astype(np.float64)
    assert np.abs(live - recorded).mean() < 8.0
    assert np.abs(live[::-1] - recorded).mean() > 2 * np.abs(live - recorded).mean()  # not upside down


def test_train_and_eval_on_the_demos_own_simulator(lift, tmp_path) -> None:
    """No --task: the run learns on the rebuilt env and eval rebuilds it from the run alone."""
    _, ds = lift
    copy = tmp_path / "ds"
    shutil.copytree(ds, copy)
    raw = {"iterations": 1, "samples_per_iter": 2, "ioc_steps": 5, "horizon": 8}
    run = stages.train(stages.train_settings(raw, copy), copy, tmp_path / "run").path
    meta = json.loads((run / "run.json").read_text())
    assert meta["task"] == "dataset:Lift" and meta["settings"]["task"] is None
    spec = json.loads((run / "task" / "task.json").read_text())
    assert spec["horizon"] == 8 and len(spec["conditions"]["train"]) == 2 and len(spec["conditions"]["test"]) == 1
    assert all((run / "task" / c["model_file"]).is_file() for c in spec["conditions"]["train"])
    history = json.loads((run / "history.json").read_text())
    assert 0.0 <= history[0]["success_rate"] <= 1.0 and "reward" in history[0]
    shutil.rmtree(copy)  # eval needs the run only
    ev = stages.evaluate(stage_settings("eval", {"conditions": "test", "rollouts": 1}), run, tmp_path / "eval")
    report = json.loads((ev.path / "report.json").read_text())
    assert [r["variant"] for r in report["records"]] == ["initial", "controller", "global"]
    for record in report["records"]:
        assert len(record["per_condition"]) == 1 and record["true_cost"] == -record["reward"]
        assert "final_distance" not in record
    assert (ev.path / "curve_reward.png").is_file()


def test_bad_metadata_is_one_line_and_writes_nothing(lift, tmp_path) -> None:
    _, ds = lift

    def edited(name: str, change) -> Path:
        copy = tmp_path / name
        shutil.copytree(ds, copy)
        meta_path = copy / "meta" / "gcl_source.json"
        meta = json.loads(meta_path.read_text())
        change(meta)
        meta_path.write_text(json.dumps(meta))
        return copy

    cases = [
        (edited("noenv", lambda m: m.pop("env_args")), {}, r"no simulator .*--task NAME --state-map"),
        (edited("unknown", lambda m: m["env_args"].update(env_name="NoSuchEnv")), {},
         r"env_args: env_name: 'NoSuchEnv' is not a robosuite environment \(robosuite has: .*Lift"),
        (ds, {"state": ["robot0_eef_pos", "elbow_pos"]}, r"train\.state: elbow_pos: no such observation \(available: "
                                                         r"cube_pos, .*robot0_joint_vel"),
        (ds, {"horizon": 500}, r"shorter than the horizon T=500"),
    ]
    for i, (demos, extra, message) in enumerate(cases):
        target = tmp_path / f"out{i}"
        with pytest.raises(UserError, match=message) as err:
            stages.train(stages.train_settings({"iterations": 1, "samples_per_iter": 2, **extra}, demos), demos, target)
        assert "\n" not in str(err.value)
        assert not target.exists()
        assert not [p for p in tmp_path.iterdir() if p.name.startswith(f".out{i}.partial")]


def test_a_robosuite_native_file_with_foreign_model_paths_trains(tmp_path) -> None:
    """robosuite's own recorder (DataCollectionWrapper): its model XMLs name another machine's assets."""
    import robosuite

    conftest = _load("datasets_conftest", ROOT / "tests" / "datasets" / "conftest.py")
    path, _ = conftest.collect_robosuite(tmp_path, episodes=2, steps=6, size=32)
    assets = str(Path(robosuite.__file__).parent / "models" / "assets")
    with h5py.File(path, "r+") as f:
        for name in f["data"]:
            xml = f["data"][name].attrs["model_file"]
            xml = xml.decode() if isinstance(xml, bytes) else str(xml)
            assert assets in xml
            f["data"][name].attrs["model_file"] = xml.replace(assets, "/home/someone/else/robosuite/models/assets")
    ds = stages.ingest(stage_settings("ingest", {"image_size": [32, 32]}), tmp_path / "ds", source=path).path
    raw = {"iterations": 1, "samples_per_iter": 2, "ioc_steps": 5, "init": {"source": "random"}}
    run = stages.train(stages.train_settings(raw, ds), ds, tmp_path / "run").path
    spec = json.loads((run / "task" / "task.json").read_text())
    assert len(spec["conditions"]["train"]) == 2 and spec["horizon"] == 6
    assert "/home/someone/else" in (run / "task" / spec["conditions"]["train"][0]["model_file"]).read_text()
    task_state = spec["conditions"]["train"][0]["initial_state"]
    with h5py.File(path) as f:
        assert np.array_equal(task_state, f["data"]["demo_1"]["states"][0])
    ev = stages.evaluate(stage_settings("eval", {"rollouts": 1}), run, tmp_path / "eval").path
    records = json.loads((ev / "report.json").read_text())["records"]
    assert [len(r["per_condition"]) for r in records] == [2, 2, 2] and all("reward" in r for r in records)


def test_a_lerobot_copy_keeps_the_simulator(lift, tmp_path) -> None:
    """A LeRobot dataset made from the file (as one from the hub cache would be) still names its env."""
    _, ds = lift
    copy = stages.ingest(stage_settings("ingest", {}), tmp_path / "copy", source=ds).path
    source = dataset_source(copy)
    assert (source.kind, source.env_name) == ("robosuite", "Lift")
    original, copied = _task(ds, tmp_path / "a").task, _task(copy, tmp_path / "b").task
    assert original.spec.conditions["train"][0]["initial_state"] == copied.spec.conditions["train"][0]["initial_state"]
    assert original.state_names == copied.state_names and original.horizon == copied.horizon


def test_demos_of_a_builtin_task_bind_by_a_state_map(tmp_path) -> None:
    """Data recorded elsewhere from one of our tasks: --task NAME --state-map renames its state columns."""
    from gcl.pipelines.generate import generate_demos

    generate_demos("nav2d", 1, tmp_path / "ds", seed=0)
    info_path = tmp_path / "ds" / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info["features"]["observation.state"]["names"] = ["y", "x", "speed_x", "speed_y"]
    info_path.write_text(json.dumps(info))
    mapping = ["x=px", "y=py", "speed_x=vx", "speed_y=vy"]
    raw = {"task": "nav2d", "state_map": mapping, "iterations": 1, "ioc_steps": 2, "conditions": [0],
           "gps": {"conditions": 0}}
    run = stages.train(stages.train_settings(raw, tmp_path / "ds"), tmp_path / "ds", tmp_path / "run").path
    assert json.loads((run / "run.json").read_text())["task"] == "nav2d"
    from gcl.envs import get_task
    from gcl.pipelines.demos import load_demos, parse_state_map

    states = load_dataset(tmp_path / "ds").episodes[0].states
    bound = load_demos(tmp_path / "ds", get_task("nav2d"), state_map=parse_state_map(mapping))
    np.testing.assert_array_equal(bound.Z[0][:, :2], np.asarray(states, dtype=np.float64)[:, [1, 0]])
    with pytest.raises(UserError, match=r"train\.state_map: task nav2d state vy: no dataset state maps to it"):
        raw = {"task": "nav2d", "state_map": mapping[:3], "iterations": 1}
        stages.train(stages.train_settings(raw, tmp_path / "ds"), tmp_path / "ds", tmp_path / "bad")
    assert not (tmp_path / "bad").exists()


def test_vision_on_the_demos_camera_runs_live(lift, tmp_path) -> None:
    """features on the dataset's camera, then train with them: the encoder tracks live frames of the
    rebuilt env at the dataset's image size, so demo and live feature points have one layout."""
    _, ds = lift
    features = stages.features(stage_settings("features", {"autoencoder": {"points": 4, "channels": [8, 8]},
                                                           "training": {"epochs": 1}}),
                               ds, tmp_path / "features").path
    raw = {"iterations": 1, "samples_per_iter": 2, "ioc_steps": 5, "horizon": 6}
    run = stages.train(stages.train_settings(raw, ds), ds, tmp_path / "run", features=features).path
    meta = json.loads((run / "run.json").read_text())
    kept = len(json.loads((features / "config.json").read_text())["kept"])
    assert meta["vision"] and meta["dZ"] == 11 + 4 * kept
    ev = stages.evaluate(stage_settings("eval", {"conditions": "test", "rollouts": 1, "video": True}), run,
                         tmp_path / "eval").path
    report = json.loads((ev / "report.json").read_text())
    assert len(report["videos"]) == 1 and (ev / next(iter(report["videos"].values()))).stat().st_size > 0



def test_a_state_may_name_robosuites_live_name_for_robomimics(tmp_path) -> None:
    """``object-state[0:3]`` on a robomimic 0.3 file (robosuite 1.4.1; its column is ``object``) is
    robomimic's ``object[0:3]``: the same x_t as the file's own name, offline and live."""
    source = ROOT / "tests" / "data" / "robomimic" / "lift" / "low_dim_v141.hdf5"
    ds = stages.ingest(stage_settings("ingest", {}), tmp_path / "ds", source=source).path
    live_name = _task(ds, tmp_path / "a", state=("robot0_eef_pos", "object-state[0:3]"))
    file_name = _task(ds, tmp_path / "b", state=("robot0_eef_pos", "object[0:3]"))
    assert live_name.task.spec.state.entries == ("robot0_eef_pos", "object[0:3]")
    np.testing.assert_array_equal(dataset_demos(ds, live_name, None, None).Z,
                                  dataset_demos(ds, file_name, None, None).Z)
    task = live_name.task
    obs = task.restore(task.conditions("train")[0])
    np.testing.assert_allclose(task.spec.state.live()(obs, first=True)[3:], obs["cube_pos"], atol=1e-12)
