"""What a simulator task needs from a demo file survives ingest: per-frame rewards, dones and MuJoCo
states, each demo's initial state and model XML, and the robomimic masks as LeRobot ``splits``.

The robomimic file is made by ``gcl.pipelines.lift_file`` (robosuite + h5py only).
"""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import write_robomimic

from gcl.datasets import IngestSettings, ingest, load_dataset
from gcl.datasets.schema import DONE_KEY, REWARD_KEY, SIM_STATE_KEY, Episode, parse_split, split_ranges
from gcl.datasets.writer import DatasetSpec, write_dataset
from gcl.errors import UserError
from gcl.files import staged_directory
from gcl.pipelines import lift_file as lift_file_module



@pytest.fixture(scope="module")
def lift_file(tmp_path_factory):
    """The script's command: three successful scripted demos, low-dimensional, the last one valid (~6 s)."""
    path = tmp_path_factory.mktemp("lift") / "lift.hdf5"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert lift_file_module.main(["--output", str(path), "--demos", "3", "--valid", "1", "--no-images"]) == 0
    return path, printed.getvalue()


@pytest.fixture(scope="module")
def lift_dataset(lift_file, tmp_path_factory):
    root = tmp_path_factory.mktemp("lift_ds") / "ds"
    ingest(lift_file[0], root, IngestSettings())
    return root


def _demo(path, name):
    with h5py.File(path) as f:
        g = f["data"][name]
        out = {k: g[k][()] for k in ("actions", "states", "rewards", "dones")}
        out["model_file"] = g.attrs["model_file"]
        out["image"] = g["obs/agentview_image"][()] if "obs/agentview_image" in g else None
        out["env_args"] = json.loads(f["data"].attrs["env_args"])
    return out


def test_lift_file_has_robomimic_schema(lift_file):
    path, printed = lift_file
    line = printed.strip()
    assert line.startswith(f"{path}: 3 demos (1 valid), scripted expert success rate 3/") and "\n" not in line
    names = ("demo_0", "demo_1", "demo_2")
    with h5py.File(path) as f:
        data = f["data"]
        args = json.loads(data.attrs["env_args"])
        assert args["env_name"] == "Lift" and args["type"] == 1
        kw = args["env_kwargs"]
        assert kw["controller_configs"]["body_parts"]["right"]["type"] == "OSC_POSE" and kw["robots"] == "Panda"
        assert (kw["control_freq"], kw["use_object_obs"], kw["reward_shaping"], kw["ignore_done"]) == (20, True, True, True)
        assert (kw["use_camera_obs"], kw["has_offscreen_renderer"]) == (False, False)
        assert [bytes(x) for x in f["mask/train"][()]] == [b"demo_0", b"demo_1"]
        assert [bytes(x) for x in f["mask/valid"][()]] == [b"demo_2"]
        lengths = [int(data[n].attrs["num_samples"]) for n in names]
        assert data.attrs["total"] == sum(lengths)
        for name, T in zip(names, lengths, strict=True):
            g = data[name]
            assert g["actions"].shape == (T, 7) and g["states"].shape == (T, 32)  # 1 + nq 16 + nv 15
            assert g["rewards"].shape == (T,) and g["dones"].dtype.kind == "i" and g["dones"][-1] == 1
            assert "<mujoco" in g.attrs["model_file"]
            obs = g["obs"]
            assert {"robot0_eef_pos", "robot0_joint_pos", "robot0_gripper_qpos", "cube_pos", "cube_quat",
                    "gripper_to_cube_pos", "robot0_proprio-state", "object-state"} <= set(obs)
            assert not any(k.endswith("_image") for k in obs)
            assert all(len(obs[k]) == T for k in obs)


def test_lift_demos_replay_exactly_from_model_and_initial_state(lift_file):
    """env_args rebuild the env; model_file + states[0] + the actions give back every state
    (robosuite's own restore: edit_model_xml, reset_from_xml_string, set_state_from_flattened)."""
    import robosuite

    path, _ = lift_file
    args = _demo(path, "demo_0")["env_args"]
    env = robosuite.make(args["env_name"], **args["env_kwargs"])
    try:
        for name in ("demo_0", "demo_1", "demo_2"):
            demo = _demo(path, name)
            env.reset_from_xml_string(env.edit_model_xml(demo["model_file"]))
            env.sim.reset()
            env.sim.set_state_from_flattened(demo["states"][0])
            env.sim.forward()
            for t in range(len(demo["actions"]) - 1):
                env.step(demo["actions"][t])
                np.testing.assert_allclose(env.sim.get_state().flatten(), demo["states"][t + 1], atol=1e-9)
            env.step(demo["actions"][-1])
            assert env._check_success()
    finally:
        env.close()


def test_lift_images_are_upright(tmp_path, capsys):
    """A stored frame equals a right-side-up render of the demo's model at its initial state; the maker
    shows its progress (demos kept, attempts) on stderr."""
    import mujoco

    from gcl.render import CameraRenderer

    path = tmp_path / "img.hdf5"
    summary = lift_file_module.make_lift_file(path, demos=1, valid=0, seed=1, image_size=32, progress=True)
    assert summary["demos"] == 1 and 0 < summary["success_rate"] <= 1
    bar = capsys.readouterr().err
    assert "Lift demos -> img.hdf5" in bar and "1/1" in bar and f"attempts={summary['attempts']}" in bar
    demo = _demo(path, "demo_0")
    assert demo["image"].shape == (len(demo["actions"]), 32, 32, 3) and demo["image"].dtype == np.uint8
    model = mujoco.MjModel.from_xml_string(demo["model_file"])
    data = mujoco.MjData(model)
    state = demo["states"][0]  # [time, qpos, qvel]
    data.time, data.qpos[:], data.qvel[:] = state[0], state[1:1 + model.nq], state[1 + model.nq:]
    mujoco.mj_forward(model, data)
    renderer = CameraRenderer(model, data, fast=False, hide_groups=(0,))
    try:
        frame = renderer.render("agentview", 32, 32).astype(int)
    finally:
        renderer.close()
    assert np.abs(frame - demo["image"][0]).mean() < 1.0
    assert np.abs(frame[::-1] - demo["image"][0]).mean() > 10.0


def test_ingest_keeps_rewards_dones_states_models_and_masks(lift_file, lift_dataset):
    path, _ = lift_file
    ds = load_dataset(lift_dataset)
    info = json.loads((lift_dataset / "meta/info.json").read_text())
    feats = info["features"]
    assert feats[REWARD_KEY]["dtype"] == "float32" and feats[REWARD_KEY]["shape"] == [1]
    assert feats[DONE_KEY]["dtype"] == "bool" and feats[DONE_KEY]["shape"] == [1]
    assert feats[SIM_STATE_KEY]["dtype"] == "float64" and feats[SIM_STATE_KEY]["shape"] == [32]
    assert info["splits"] == {"train": "0:2", "valid": "2:3"}
    assert ds.cameras == [] and "observation.images.agentview" not in feats
    assert {"robot0_eef_pos_0", "cube_pos_2", "object-state_9"} <= set(ds.state_names)
    meta = json.loads((lift_dataset / "meta/gcl_source.json").read_text())
    assert meta["env_args"] == _demo(path, "demo_0")["env_args"]
    assert meta["masks"] == {"train": ["demo_0", "demo_1"], "valid": ["demo_2"]}
    for ep, name, mask in zip(ds.episodes, ("demo_0", "demo_1", "demo_2"), ("train", "train", "valid"), strict=True):
        demo = _demo(path, name)
        assert ep.meta["episode"] == name and ep.meta["masks"] == [mask]
        np.testing.assert_array_equal(ep.extras[REWARD_KEY][:, 0], demo["rewards"].astype(np.float32))
        np.testing.assert_array_equal(ep.extras[DONE_KEY][:, 0], demo["dones"].astype(bool))
        assert ep.extras[DONE_KEY].dtype == bool and ep.extras[SIM_STATE_KEY].dtype == np.float64
        np.testing.assert_array_equal(ep.extras[SIM_STATE_KEY], demo["states"])  # float64: bit-exact
        assert ep.meta["initial_sim_state"] == demo["states"][0].tolist()
        assert ep.meta["model_file"] == f"meta/gcl_models/{name}.xml"
        assert (lift_dataset / ep.meta["model_file"]).read_text() == demo["model_file"]


def test_lerobot_loads_the_provenance_features(lift_file, lift_dataset):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata

    path, _ = lift_file
    lr = LeRobotDataset("local/lift", root=lift_dataset, video_backend="pyav")
    demos = [_demo(path, n) for n in ("demo_0", "demo_1", "demo_2")]
    assert len(lr) == sum(len(d["actions"]) for d in demos)
    assert LeRobotDatasetMetadata("local/lift", root=lift_dataset).info["splits"] == {"train": "0:2", "valid": "2:3"}
    T0, T1 = len(demos[0]["actions"]), len(demos[1]["actions"])
    for i, (e, t) in ((0, (0, 0)), (T0 - 1, (0, T0 - 1)), (T0 + 3, (1, 3)), (T0 + T1 + 7, (2, 7))):
        item = lr[i]
        assert int(item["episode_index"]) == e and int(item["frame_index"]) == t
        assert float(item[REWARD_KEY]) == np.float32(demos[e]["rewards"][t])
        assert bool(item[DONE_KEY]) == bool(demos[e]["dones"][t])
        # lerobot hands float features out as float32 tensors; the parquet column is float64
        np.testing.assert_allclose(item[SIM_STATE_KEY].numpy(), demos[e]["states"][t], rtol=1e-6, atol=1e-6)


def test_copying_the_dataset_keeps_provenance(lift_dataset, tmp_path):
    """A LeRobot dataset as input: the extras, masks, initial states and model files come along."""
    ingest(lift_dataset, tmp_path / "copy", IngestSettings())
    src, dst = load_dataset(lift_dataset), load_dataset(tmp_path / "copy")
    assert json.loads((tmp_path / "copy/meta/info.json").read_text())["splits"] == {"train": "0:2", "valid": "2:3"}
    for a, b in zip(src.episodes, dst.episodes, strict=True):
        assert sorted(b.extras) == sorted(a.extras)
        for key in a.extras:
            np.testing.assert_array_equal(b.extras[key], a.extras[key])
        assert b.meta["initial_sim_state"] == a.meta["initial_sim_state"] and b.meta["masks"] == a.meta["masks"]
        assert (tmp_path / "copy" / b.meta["model_file"]).read_text() == (lift_dataset / a.meta["model_file"]).read_text()


def test_interleaved_masks_become_comma_separated_ranges(tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    src = tmp_path / "masks.hdf5"
    content = write_robomimic(src, lengths=(3, 2, 4, 2, 3), masks=False)
    with h5py.File(src, "r+") as f:
        f["mask/train"] = np.array([b"demo_0", b"demo_1", b"demo_3"])
        f["mask/valid"] = np.array([b"demo_2", b"demo_4"])
        f["mask/all"] = np.array([f"demo_{i}".encode() for i in range(5)])
        f["mask/none"] = np.array([], dtype="S8")
    ingest(src, tmp_path / "out", IngestSettings())
    splits = json.loads((tmp_path / "out/meta/info.json").read_text())["splits"]
    assert splits == {"train": "0:2,3:4", "valid": "2:3,4:5", "all": "0:5"}  # an empty mask is left out
    assert parse_split(splits["train"]) == [0, 1, 3]
    ds = load_dataset(tmp_path / "out")
    assert [e.meta["masks"] for e in ds.episodes] == [["all", "train"], ["all", "train"], ["all", "valid"],
                                                      ["all", "train"], ["all", "valid"]]  # HDF5 key order
    for ep, name in zip(ds.episodes, content, strict=True):
        np.testing.assert_array_equal(ep.extras[DONE_KEY][:, 0], np.eye(len(ep.actions))[-1].astype(bool))
        np.testing.assert_array_equal(ep.extras[SIM_STATE_KEY], content[name]["states"])
        assert ep.meta["initial_sim_state"] == content[name]["states"][0].tolist() and "model_file" not in ep.meta
    lr = LeRobotDataset("local/masks", root=tmp_path / "out", video_backend="pyav")
    assert len(lr) == 14 and lr.meta.info["splits"] == splits


def test_split_ranges():
    assert split_ranges([0, 1, 2, 5, 6]) == "0:3,5:7"
    assert split_ranges([4, 0, 2, 1]) == "0:3,4:5"
    assert split_ranges([]) == "" and parse_split("") == []
    assert parse_split("0:3,5:7") == [0, 1, 2, 5, 6]


def _write(tmp_path, episodes, name="ds"):
    """``write_dataset`` as a direct caller that wants the dataset complete or not at all calls it."""
    spec = DatasetSpec(repo_id="local/t", fps=10, task_text="t", state_names=["s0", "s1", "s2"],
                       action_names=["u0", "u1"], cameras=["front"])
    with staged_directory(tmp_path / name) as target:
        return write_dataset(target, episodes, spec)


def test_extras_round_trip_with_their_dtypes(tmp_path, two_episodes):
    rng = np.random.default_rng(3)
    for ep in two_episodes:
        T = ep.length
        ep.extras = {"next.reward": rng.normal(size=T), "next.done": np.arange(T) == T - 1,
                     "observation.sim_state": rng.normal(size=(T, 4)) * 1e3, "count": np.arange(T)[:, None]}
        ep.extras["next.reward"] = ep.extras["next.reward"].astype(np.float32)
        ep.files = {f"meta/gcl_models/{ep.meta['episode']}.xml": f"<mujoco model='{ep.meta['episode']}'/>"}
    _write(tmp_path, two_episodes)
    info = json.loads((tmp_path / "ds/meta/info.json").read_text())
    assert {k: (info["features"][k]["dtype"], info["features"][k]["shape"]) for k in two_episodes[0].extras} == {
        "next.reward": ("float32", [1]), "next.done": ("bool", [1]), "observation.sim_state": ("float64", [4]),
        "count": ("int64", [1])}
    assert info["splits"] == {"train": "0:2"}  # no masks: lerobot's own
    ds = load_dataset(tmp_path / "ds")
    for got, want in zip(ds.episodes, two_episodes, strict=True):
        for key, values in want.extras.items():
            assert got.extras[key].dtype == values.dtype
            np.testing.assert_array_equal(got.extras[key], values.reshape(len(values), -1))
        assert (tmp_path / "ds/meta/gcl_models" / f"{want.meta['episode']}.xml").read_text() == want.files[
            next(iter(want.files))]


def test_datasets_without_extras_are_unchanged(tmp_path, two_episodes):
    _write(tmp_path, two_episodes)
    info = json.loads((tmp_path / "ds/meta/info.json").read_text())
    assert set(info["features"]) == {"observation.state", "action", "observation.images.front", "timestamp",
                                     "frame_index", "episode_index", "index", "task_index"}
    assert info["splits"] == {"train": "0:2"} and not (tmp_path / "ds/meta/gcl_models").exists()
    assert all(ep.extras == {} for ep in load_dataset(tmp_path / "ds").episodes)


def _set_nan(eps):
    eps[1].extras["next.reward"][2] = np.nan


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (lambda eps: eps[1].extras.pop("next.reward"),
         "episode demo_1: next.reward: missing (the first episode has it)"),
        (lambda eps: eps[1].extras.update(other=np.zeros(5)),
         "episode demo_1: other: extra feature not in the first episode"),
        (lambda eps: eps[1].extras.update({"next.reward": np.zeros(4)}),
         "episode demo_1: next.reward: length 4 differs from observation.state length 5"),
        (_set_nan, "episode demo_1: next.reward: contains NaN (first at step 2)"),
        (lambda eps: eps[0].extras.update({"timestamp": np.zeros(7)}),
         "episode demo_0: timestamp: extra feature name is reserved"),
        (lambda eps: eps[1].files.update({"meta/info.json": "{}"}),
         "episode demo_1: file meta/info.json: must lie in a meta/gcl_* folder"),
        (lambda eps: eps[1].files.update({"../x.xml": ""}), "episode demo_1: file ../x.xml: must be a path under meta/"),
    ],
)
def test_bad_extras_and_files_leave_nothing(tmp_path, two_episodes, edit, expected):
    for ep in two_episodes:
        ep.extras = {"next.reward": np.zeros(ep.length)}
        ep.meta["source_file"] = "demo.hdf5"
    edit(two_episodes)
    with pytest.raises(UserError) as err:
        _write(tmp_path, two_episodes)
    assert str(err.value).startswith(f"demo.hdf5: {expected}") and "\n" not in str(err.value)
    assert list(tmp_path.iterdir()) == []


def test_episode_extras_default_empty():
    ep = Episode(np.zeros((2, 1)), np.zeros((2, 1)))
    assert ep.extras == {} and ep.files == {}
