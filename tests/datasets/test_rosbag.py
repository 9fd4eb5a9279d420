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


def _source_meta(out):
    return json.loads((out / "meta/gcl_source.json").read_text())


def test_gaps_and_staleness_are_warned_and_recorded(tmp_path, capsys):
    bag = tmp_path / "run"
    written = write_bag(bag, seconds=3.0, compressed=False, action_rate=20,
                        drop={"action": [(1.0, 2.0)], "/cam/rgb": [(1.0, None)]})
    capsys.readouterr()
    ingest(bag, tmp_path / "out", IngestSettings(task="wave"))
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("warning:")]
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"warning: {bag}: episode run: ")
    assert "/cmd 1 gap over 0.5 s (longest 1.0" in lines[0]
    assert "/cam/rgb stops 2.0" in lines[0] and "before the end of the recording" in lines[0]
    assert "/joint_states" not in lines[0]
    ep = _source_meta(tmp_path / "out")["episodes"][0]
    assert ep["timing_warning"] == lines[0].split(": episode run: ", 1)[1]
    cmd, cam, joints = (ep["topics"][t] for t in ("/cmd", "/cam/rgb", "/joint_states"))
    assert len(cmd["gaps"]) == 1 and 1.0 < cmd["gaps"][0]["seconds"] < 1.15 and 0.9 < cmd["gaps"][0]["at_s"] < 1.05
    assert cmd["messages"] == len(written["action"][0]) and cam["gaps"] == [] and joints["gaps"] == []
    assert 1.9 < cam["stops_before_end_s"] < 2.1 and joints["stops_before_end_s"] < 0.05
    ds = load_dataset(tmp_path / "out")
    frames = ds.load_frames("cam_rgb")[0]
    t_cam = written["/cam/rgb"][0]
    ticks = ep["start_ns"] + np.round(np.arange(ds.episodes[0].length) * 1e9 / ds.fps).astype(np.int64)
    frozen = int(np.sum(ticks > t_cam[-1]))
    assert cam["frames_after_last"] == frozen and frozen > 0.6 * len(ticks)
    assert_frames_match(frames[-frozen:], np.repeat(written["/cam/rgb"][1][-1:], frozen, 0), distinct=False)
    in_gap = (ticks > ep["recording_start_ns"] + 1.0e9) & (ticks < ep["recording_start_ns"] + 2.0e9)
    assert abs(cmd["frames_in_gaps"] - int(in_gap.sum())) <= 2

    # a threshold above the gap: only the stale camera is left to warn about
    ingest(bag, tmp_path / "out2", IngestSettings(task="wave", max_gap=1.5))
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("warning:")]
    assert len(lines) == 1 and "/cmd" not in lines[0] and "/cam/rgb stops" in lines[0]
    assert _source_meta(tmp_path / "out2")["episodes"][0]["topics"]["/cmd"]["gaps"] == []


def test_a_clean_bag_warns_nothing(tmp_path, capsys):
    bag = tmp_path / "run"
    write_bag(bag, seconds=1.0, compressed=False)
    capsys.readouterr()
    ingest(bag, tmp_path / "out", IngestSettings(task="wave"))
    assert capsys.readouterr().err.count("warning:") == 0
    assert "timing_warning" not in _source_meta(tmp_path / "out")["episodes"][0]


def test_fps_from_the_median_period_of_a_jittery_topic_with_a_gap(tmp_path):
    bag = tmp_path / "run"
    write_bag(bag, seconds=3.0, compressed=False, action_rate=20, drop={"action": [(1.0, 2.0)]})
    ingest(bag, tmp_path / "out", IngestSettings(task="wave"))
    meta = _source_meta(tmp_path / "out")
    cmd = meta["episodes"][0]["topics"]["/cmd"]
    assert load_dataset(tmp_path / "out").fps == 20 and meta["fps"] == 20
    assert abs(cmd["rate_hz"] - 20) < 0.5
    assert round(cmd["mean_rate_hz"]) == 14  # what the mean rate would have picked
    assert meta["fps_from"] == "median message period of /cmd in run"


@pytest.mark.parametrize("interp", ["zoh", "linear"])
def test_actions_held_or_interpolated(tmp_path, interp):
    bag = tmp_path / "run.bag"
    written = write_bag(bag, kind="ros1", seconds=2.0, compressed=False, action_rate=7)
    opts = IngestSettings(task="wave", fps=20, **({} if interp == "zoh" else {"action_interp": interp}))
    assert opts.action_interp == interp
    ingest(bag, tmp_path / "out", opts)
    got = load_dataset(tmp_path / "out").episodes[0].actions
    want = resample_expected(written, 20, action_interp=interp)
    np.testing.assert_allclose(got, want["action"], rtol=1e-6, atol=1e-6)
    sent = written["action"][1].astype(np.float32)
    is_sent = [bool(np.any(np.all(row.astype(np.float32) == sent, axis=1))) for row in got]
    if interp == "zoh":
        assert all(is_sent)  # only values that were sent
        assert len(np.unique(got, axis=0)) < len(got)  # held over several ticks at 20 fps
    else:
        assert sum(is_sent) < len(got) / 2
    assert _source_meta(tmp_path / "out")["action_interp"] == interp


def test_task_text_from_bag_metadata_or_the_setting(tmp_path, capsys):
    bag = tmp_path / "run"
    write_bag(bag, compressed=False, task="stack the red block")
    ingest(bag, tmp_path / "out", IngestSettings())
    assert load_dataset(tmp_path / "out").episodes[0].task == "stack the red block"
    ingest(bag, tmp_path / "out2", IngestSettings(task="wave"))
    assert load_dataset(tmp_path / "out2").episodes[0].task == "wave"
    ros1 = tmp_path / "run_ros1.bag"  # ROS1 bags keep no task text: not the file stem
    write_bag(ros1, kind="ros1", compressed=False)
    capsys.readouterr()
    ingest(ros1, tmp_path / "out3", IngestSettings())
    assert load_dataset(tmp_path / "out3").episodes[0].task == "unspecified task"
    assert f"ingest: {ros1}: the source has no task text" in capsys.readouterr().err
