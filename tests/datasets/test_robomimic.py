"""robomimic HDF5 → LeRobot v3.0: numbers, frames, names, masks; bad files are one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import assert_frames_match, write_robomimic

from gcl.cli.main import main
from gcl.config import SettingError
from gcl.datasets import IngestSettings, detect_format, ingest, load_dataset
from gcl.errors import UserError
from gcl.files import staged_directory


def test_robomimic_round_trip(tmp_path):
    src = tmp_path / "low.hdf5"
    content = write_robomimic(src)
    assert detect_format(src) == "robomimic"
    summary = ingest(src, tmp_path / "out", IngestSettings(task="lift the cube"))
    assert summary["episodes"] == 2 and summary["frames"] == 10 and summary["cameras"] == ["agentview"]
    ds = load_dataset(tmp_path / "out")
    assert ds.fps == 10
    assert ds.state_names == [f"robot0_eef_pos_{i}" for i in range(3)] + ["robot0_gripper_qpos_0", "robot0_gripper_qpos_1"]
    frames = ds.load_frames("agentview")
    for ep, got, name in zip(ds.episodes, frames, ("demo_0", "demo_1"), strict=True):
        want = content[name]
        x = np.concatenate([want["obs/robot0_eef_pos"], want["obs/robot0_gripper_qpos"]], axis=1)
        np.testing.assert_array_equal(ep.states, x.astype(np.float32))
        np.testing.assert_array_equal(ep.actions, want["actions"].astype(np.float32))
        assert ep.task == "lift the cube"
        assert_frames_match(got, want["obs/agentview_image"])
    meta = json.loads((tmp_path / "out/meta/gcl_source.json").read_text())
    assert meta["masks"] == {"train": ["demo_0"], "valid": ["demo_1"]}
    assert [e["masks"] for e in meta["episodes"]] == [["train"], ["valid"]]
    assert meta["env_args"]["env_name"] == "Lift"
    assert meta["skipped_obs_keys"] == ["agentview_depth"]  # a depth map is neither a camera nor low-dim


def test_robomimic_resized_camera(tmp_path):
    src = tmp_path / "img.hdf5"
    write_robomimic(src, size=32)
    ingest(src, tmp_path / "out", IngestSettings(image_size=(16, 24), cameras=["agentview"]))
    assert load_dataset(tmp_path / "out").load_frames("agentview")[0].shape == (6, 16, 24, 3)


@pytest.mark.parametrize(
    ("kwargs", "expected"),
    [
        ({"nan_in": ("demo_1", "actions")}, "episode demo_1: actions: contains NaN (first at step 1)"),
        ({"nan_in": ("demo_0", "states")}, "episode demo_0: states: contains NaN (first at step 1)"),
        ({"short_obs": "demo_1"}, "episode demo_1: obs/robot0_eef_pos: length 3 differs from actions length 4"),
    ],
)
def test_robomimic_bad_episode(tmp_path, kwargs, expected):
    src = tmp_path / "bad.hdf5"
    write_robomimic(src, **kwargs)
    with pytest.raises(UserError) as err, staged_directory(tmp_path / "out") as target:  # a direct caller stages
        ingest(src, target, IngestSettings())
    assert str(err.value) == f"{src}: {expected}"
    assert "\n" not in str(err.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.hdf5"]


def test_missing_foreign_and_truncated_files(tmp_path):
    with pytest.raises(UserError, match=r"missing\.hdf5: input: no such file or directory"):
        ingest(tmp_path / "missing.hdf5", tmp_path / "out", IngestSettings())
    text = tmp_path / "notes.hdf5"
    text.write_text("not hdf5 at all")
    with pytest.raises(UserError, match=r"notes\.hdf5: input: not an HDF5 file, a bag or a LeRobot dataset"):
        ingest(text, tmp_path / "out", IngestSettings())
    with pytest.raises(UserError, match=r"notes\.hdf5: input: not a readable HDF5 file"):
        ingest(text, tmp_path / "out", IngestSettings(format="robomimic"))
    src = tmp_path / "full.hdf5"
    write_robomimic(src)
    cut = tmp_path / "cut.hdf5"
    cut.write_bytes(src.read_bytes()[: src.stat().st_size // 2])
    with pytest.raises(UserError, match=r"cut\.hdf5: ") as err:
        ingest(cut, tmp_path / "out", IngestSettings(format="robomimic"))
    assert "\n" not in str(err.value)
    assert not (tmp_path / "out").exists()
    with h5py.File(tmp_path / "empty.hdf5", "w") as f:
        f.create_group("other")
    with pytest.raises(UserError, match=r"empty\.hdf5: data: group missing"):
        ingest(tmp_path / "empty.hdf5", tmp_path / "out", IngestSettings())
    assert not (tmp_path / "out").exists()


def test_task_text_from_the_file(tmp_path):
    src = tmp_path / "run_sim.hdf5"
    write_robomimic(src, lengths=(3,), masks=False)
    ingest(src, tmp_path / "out", IngestSettings())
    assert load_dataset(tmp_path / "out").episodes[0].task == "Lift"  # env_args env_name, not the file stem
    with h5py.File(src, "r+") as f:  # LIBERO's robomimic-format files describe the task in problem_info
        f["data"].attrs["problem_info"] = json.dumps({"problem_name": "libero_tabletop_manipulation",
                                                      "language_instruction": "put the bowl on the plate"})
    ingest(src, tmp_path / "out2", IngestSettings())
    assert load_dataset(tmp_path / "out2").episodes[0].task == "put the bowl on the plate"
    ingest(src, tmp_path / "out3", IngestSettings(task="lift the cube"))
    assert load_dataset(tmp_path / "out3").episodes[0].task == "lift the cube"


ROBOMIMIC_LIFT = Path(__file__).resolve().parents[1] / "data/robomimic/lift/low_dim_v141.hdf5"


def _mask(path: Path, key: str) -> list[str]:
    with h5py.File(path, "r") as f:
        return [v.decode() for v in f["mask"][key][()]]


@pytest.mark.parametrize("key", ["valid", "train"])
def test_filter_key_keeps_exactly_the_mask(tmp_path, key):
    want = _mask(ROBOMIMIC_LIFT, key)
    ingest(ROBOMIMIC_LIFT, tmp_path / "out", IngestSettings(filter_key=key))
    meta = json.loads((tmp_path / "out/meta/gcl_source.json").read_text())
    assert [e["episode"] for e in meta["episodes"]] == want
    assert meta["filter_key"] == key and meta["demos"] == want
    assert all(key in e["masks"] for e in meta["episodes"])
    with h5py.File(ROBOMIMIC_LIFT, "r") as f:
        lengths = [len(f["data"][name]["actions"]) for name in want]
    assert [len(ep.actions) for ep in load_dataset(tmp_path / "out").episodes] == lengths


def test_unknown_filter_key_lists_the_masks(tmp_path):
    out = tmp_path / "out"
    code = main(["ingest", str(ROBOMIMIC_LIFT), "--filter-key", "20_percent", "--output", str(out)])
    assert code == 1 and list(tmp_path.iterdir()) == []  # no artifact, no lock file
    with pytest.raises(UserError) as err:
        ingest(ROBOMIMIC_LIFT, out, IngestSettings(filter_key="20_percent"))
    assert str(err.value) == f"{ROBOMIMIC_LIFT}: mask/20_percent: no such filter key (the file has: train, valid)"
    with pytest.raises(SettingError, match="filter_key"):
        IngestSettings(filter_key="train", generate="nav2d")
