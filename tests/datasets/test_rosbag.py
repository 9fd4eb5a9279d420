"""ROS1 and ROS2 (sqlite3, mcap) bags → resampled LeRobot episodes; bad bags are one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import assert_frames_match, resample_expected, write_bag

from gcl.datasets import IngestSettings, detect_format, ingest, load_dataset
from gcl.errors import UserError


def _check(out, written, fps, cams=("cam_rgb", "wrist_compressed")):
    ds = load_dataset(out)
    want = resample_expected(written, fps)
    assert ds.fps == fps and ds.cameras == sorted(cams)
    ep = ds.episodes[0]
    assert ep.length == len(want["state"])
    np.testing.assert_allclose(ep.states, want["state"], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(ep.actions, want["action"], rtol=1e-6, atol=1e-6)
    topic = {"cam_rgb": "/cam/rgb", "wrist_compressed": "/wrist/compressed"}
    for cam in cams:
        frames = ds.load_frames(cam)[0]
        assert_frames_match(frames, want[topic[cam]])
    return ds


@pytest.mark.parametrize("kind", ["ros1", "sqlite3", "mcap"])
def test_bag_round_trip(tmp_path, kind):
    bag = tmp_path / ("run.bag" if kind == "ros1" else "run")
    written = write_bag(bag, kind=kind, encoding="bgr8" if kind == "mcap" else "rgb8")
    assert detect_format(bag) == "rosbag"
    ingest(bag, tmp_path / "out", IngestSettings(task="wave"))
    ds = _check(tmp_path / "out", written, fps=10)  # default clock: the action topic's rate
    assert ds.state_names == ["j1.pos", "j2.pos", "j1.vel", "j2.vel"]
    assert ds.action_names == ["action_0", "action_1", "action_2"]
    assert ds.episodes[0].task == "wave"
    meta = json.loads((tmp_path / "out/meta/gcl_source.json").read_text())
    assert meta["topics"]["state"] == "/joint_states" and meta["topics"]["action"] == "/cmd"


def test_folder_of_bags_twist_fps_and_renamed_camera(tmp_path):
    folder = tmp_path / "bags"
    folder.mkdir()
    first = write_bag(folder / "a.bag", kind="ros1", seed=1, action_type="twist", encoding="mono8")
    write_bag(folder / "b.bag", kind="ros1", seed=2, action_type="twist", encoding="mono8")
    opts = IngestSettings(fps=20, image_topics=["/cam/rgb=front"], state_topic="/joint_states", action_topic="/cmd")
    summary = ingest(folder, tmp_path / "out", opts)
    assert summary["episodes"] == 2
    ds = load_dataset(tmp_path / "out")
    assert ds.cameras == ["front"]
    assert ds.action_names[:2] == ["linear.x", "linear.y"]
    want = resample_expected({k: first[k] for k in ("state", "action", "/cam/rgb")}, 20)
    np.testing.assert_allclose(ds.episodes[0].actions, want["action"], atol=1e-6)
    frames = ds.load_frames("front")[0]
    assert_frames_match(frames, want["/cam/rgb"])


def test_missing_topic_lists_topics(tmp_path):
    bag = tmp_path / "run"
    write_bag(bag, compressed=False)
    with pytest.raises(UserError) as err:
        ingest(bag, tmp_path / "out", IngestSettings(state_topic="/nope"))
    assert str(err.value) == (
        f"{bag}: episode run: --state-topic /nope: topic not in bag (has: /cam/rgb [sensor_msgs/msg/Image], "
        "/cmd [std_msgs/msg/Float64MultiArray], /joint_states [sensor_msgs/msg/JointState])"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_camera_selection(tmp_path):
    bag = tmp_path / "run"
    written = write_bag(bag)
    ingest(bag, tmp_path / "out", IngestSettings(cameras=["wrist_compressed"]))
    _check(tmp_path / "out", written, fps=10, cams=("wrist_compressed",))
    with pytest.raises(UserError, match=r"--camera side: no image topic of that name \(cameras: cam_rgb=/cam/rgb"):
        ingest(bag, tmp_path / "out2", IngestSettings(cameras=["side"]))
    assert not (tmp_path / "out2").exists()


def test_unknown_image_encoding(tmp_path):
    bag = tmp_path / "run.bag"
    write_bag(bag, kind="ros1", encoding="16UC1", compressed=False)
    with pytest.raises(UserError) as err:
        ingest(bag, tmp_path / "out", IngestSettings())
    assert str(err.value).startswith(f"{bag}: episode run.bag: /cam/rgb: encoding '16UC1' unknown")
    assert not (tmp_path / "out").exists()


def test_not_a_bag(tmp_path):
    fake = tmp_path / "x.bag"
    fake.write_bytes(b"#ROSBAG V2.0\n" + b"\0" * 10)
    with pytest.raises(UserError, match=r"x\.bag: input: not a readable bag") as err:
        ingest(fake, tmp_path / "out", IngestSettings())
    assert "\n" not in str(err.value)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("kind", ["ros1", "mcap"])
def test_truncated_bag(tmp_path, kind):
    bag = tmp_path / ("run.bag" if kind == "ros1" else "run")
    write_bag(bag, kind=kind, compressed=False)
    data = bag if kind == "ros1" else next(bag.glob("*.mcap"))
    data.write_bytes(data.read_bytes()[: data.stat().st_size // 2])
    with pytest.raises(UserError) as err:
        ingest(bag, tmp_path / "out", IngestSettings())
    assert str(err.value).startswith(f"{bag}: ") and "\n" not in str(err.value)
    assert not (tmp_path / "out").exists()
