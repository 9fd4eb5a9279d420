"""LeRobot folders and cached repo ids (written by lerobot's own writer) → a v3.0 copy."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_frames_match, moving_square

from gcl.datasets import IngestSettings, detect_format, ingest, load_dataset
from gcl.errors import UserError


def _lerobot_dataset(root: Path) -> dict:
    """Two episodes via LeRobotDataset.create/add_frame/save_episode/finalize: a video and a PNG camera."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    features = {
        "observation.state": {"dtype": "float32", "shape": (2,), "names": {"axes": ["q0", "q1"]}},
        "action": {"dtype": "float32", "shape": (2,), "names": ["a0", "a1"]},
        "observation.images.top": {"dtype": "video", "shape": (32, 32, 3), "names": ["height", "width", "channels"]},
        "observation.images.hand": {"dtype": "image", "shape": (32, 32, 3), "names": ["height", "width", "channels"]},
        "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
    }
    ds = LeRobotDataset.create("user/pushT", fps=15, features=features, root=root, use_videos=True,
                               vcodec="h264", video_backend="pyav")
    rng = np.random.default_rng(3)
    written = []
    for e, T in enumerate((5, 4)):
        ep = {"x": rng.normal(size=(T, 2)).astype(np.float32), "u": rng.normal(size=(T, 2)).astype(np.float32),
              "top": moving_square(T, phase=e), "hand": moving_square(T, phase=3 + e), "task": f"push {e}"}
        for t in range(T):
            ds.add_frame({"observation.state": ep["x"][t], "action": ep["u"][t], "observation.images.top": ep["top"][t],
                          "observation.images.hand": ep["hand"][t], "next.reward": np.zeros(1, np.float32),
                          "task": ep["task"]})
        ds.save_episode()
        written.append(ep)
    ds.finalize()
    return written


def test_lerobot_folder_copy(tmp_path):
    written = _lerobot_dataset(tmp_path / "src")
    assert detect_format(tmp_path / "src") == "lerobot"
    summary = ingest(tmp_path / "src", tmp_path / "out", IngestSettings())
    assert summary["episodes"] == 2 and summary["frames"] == 9
    ds = load_dataset(tmp_path / "out")
    assert ds.state_names == ["q0", "q1"] and ds.action_names == ["a0", "a1"] and ds.fps == 15
    assert ds.cameras == ["hand", "top"]
    for e, ep in enumerate(ds.episodes):
        np.testing.assert_array_equal(ep.states, written[e]["x"])
        np.testing.assert_array_equal(ep.actions, written[e]["u"])
        assert ep.task == written[e]["task"]
        assert_frames_match(ds.load_frames("hand", [e])[0], written[e]["hand"])
        assert_frames_match(ds.load_frames("top", [e])[0], written[e]["top"], tol=8.0)  # encoded twice
    meta = json.loads((tmp_path / "out/meta/gcl_source.json").read_text())
    assert meta["format"] == "lerobot" and meta["codebase_version"] == "v3.0"


def test_repo_id_from_cache(tmp_path):
    cache = Path(os.environ["HF_LEROBOT_HOME"])
    root = cache / "user" / "pushT"
    shutil.rmtree(root, ignore_errors=True)
    written = _lerobot_dataset(root)
    try:
        assert detect_format("user/pushT") == "lerobot"
        ingest("user/pushT", tmp_path / "out", IngestSettings(cameras=["top"], task="push it"))
        ds = load_dataset(tmp_path / "out")
        assert ds.cameras == ["top"] and ds.episodes[1].task == "push it"
        np.testing.assert_array_equal(ds.episodes[1].actions, written[1]["u"])
    finally:
        shutil.rmtree(root, ignore_errors=True)


def test_repo_id_not_cached(tmp_path):
    with pytest.raises(UserError) as err:
        ingest("nobody/nothing", tmp_path / "out", IngestSettings())
    assert str(err.value).startswith("nobody/nothing: repo id: not in the local hub cache")
    assert not (tmp_path / "out").exists()


def test_old_version_and_missing_video(tmp_path):
    _lerobot_dataset(tmp_path / "src")
    info_path = tmp_path / "src/meta/info.json"
    video = next((tmp_path / "src/videos").rglob("*.mp4"))
    video.rename(video.with_suffix(".bak"))
    with pytest.raises(UserError, match=r"src: episode 0: observation.images.top: video file .* missing"):
        ingest(tmp_path / "src", tmp_path / "out", IngestSettings())
    info = json.loads(info_path.read_text())
    info["codebase_version"] = "v2.1"  # but laid out as v3.0: lerobot's converter finds no total_chunks
    info_path.write_text(json.dumps(info))
    with pytest.raises(UserError, match=r"src: meta: v2.1 → v3.0 conversion failed \(KeyError: 'total_chunks'\)"):
        ingest(tmp_path / "src", tmp_path / "out", IngestSettings(format="lerobot"))
    info["codebase_version"] = "v1.6"
    info_path.write_text(json.dumps(info))
    with pytest.raises(UserError, match=r"meta/info.json: codebase_version 'v1.6' is not supported"):
        ingest(tmp_path / "src", tmp_path / "out", IngestSettings(format="lerobot"))
    assert not (tmp_path / "out").exists()


def _v21_dataset(root: Path) -> list[dict]:
    """A LeRobot v2.1 folder (per-episode parquet/mp4, jsonl metadata) assembled from single-episode
    datasets written by lerobot's own writer (lerobot 0.4.4 writes only v3.0)."""
    import pandas as pd

    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    features = {
        "observation.state": {"dtype": "float32", "shape": (2,), "names": ["q0", "q1"]},
        "action": {"dtype": "float32", "shape": (1,), "names": ["a0"]},
        "observation.images.top": {"dtype": "video", "shape": (32, 32, 3), "names": ["height", "width", "channels"]},
    }
    rng = np.random.default_rng(5)
    written, offset = [], 0
    (root / "meta").mkdir(parents=True)
    for e, T in enumerate((4, 6)):
        one = root.parent / f"one{e}"
        ds = LeRobotDataset.create("user/old", fps=10, features=features, root=one, vcodec="h264", video_backend="pyav")
        ep = {"x": rng.normal(size=(T, 2)).astype(np.float32), "u": rng.normal(size=(T, 1)).astype(np.float32),
              "top": moving_square(T, phase=4 * e), "task": f"old task {e}"}
        for t in range(T):
            ds.add_frame({"observation.state": ep["x"][t], "action": ep["u"][t], "observation.images.top": ep["top"][t],
                          "task": ep["task"]})
        ds.save_episode()
        ds.finalize()
        df = pd.read_parquet(next((one / "data").rglob("*.parquet")))
        df["episode_index"], df["index"], df["task_index"] = e, np.arange(offset, offset + T), e
        (root / "data/chunk-000").mkdir(parents=True, exist_ok=True)
        df.to_parquet(root / f"data/chunk-000/episode_{e:06d}.parquet", index=False)
        video = root / f"videos/chunk-000/observation.images.top/episode_{e:06d}.mp4"
        video.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(next((one / "videos").rglob("*.mp4")), video)
        with open(root / "meta/episodes.jsonl", "a") as f:
            f.write(json.dumps({"episode_index": e, "tasks": [ep["task"]], "length": T}) + "\n")
        with open(root / "meta/tasks.jsonl", "a") as f:
            f.write(json.dumps({"task_index": e, "task": ep["task"]}) + "\n")
        with open(root / "meta/episodes_stats.jsonl", "a") as f:
            stats = json.loads((one / "meta/stats.json").read_text())
            f.write(json.dumps({"episode_index": e, "stats": stats}) + "\n")
        info = json.loads((one / "meta/info.json").read_text())
        offset += T
        written.append(ep)
    info.update(codebase_version="v2.1", total_episodes=2, total_frames=offset, total_tasks=2, total_chunks=1,
                total_videos=2, splits={"train": "0:2"},
                data_path="data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
                video_path="videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4")
    (root / "meta/info.json").write_text(json.dumps(info))
    return written


def test_v21_folder_is_converted(tmp_path):
    written = _v21_dataset(tmp_path / "old")
    before = sorted(str(p) for p in (tmp_path / "old").rglob("*"))
    ingest(tmp_path / "old", tmp_path / "out", IngestSettings())
    assert sorted(str(p) for p in (tmp_path / "old").rglob("*")) == before  # the input is left alone
    ds = load_dataset(tmp_path / "out")
    assert [e.length for e in ds.episodes] == [4, 6] and ds.state_names == ["q0", "q1"]
    frames = ds.load_frames("top")
    for e, ep in enumerate(ds.episodes):
        np.testing.assert_array_equal(ep.states, written[e]["x"])
        np.testing.assert_array_equal(ep.actions, written[e]["u"])
        assert ep.task == written[e]["task"]
        assert_frames_match(frames[e], written[e]["top"], tol=8.0)
    meta = json.loads((tmp_path / "out/meta/gcl_source.json").read_text())
    assert meta["codebase_version"] == "v2.1" and meta["converted_from_v21"] is True


@pytest.mark.parametrize("missing, message", [
    ("meta/info.json", "meta/info.json: file missing (every LeRobot dataset has it)"),
    ("meta/tasks.parquet", "meta/tasks.parquet: file missing (the dataset's task texts)"),
    ("meta/episodes/chunk-000/file-000.parquet",
     "meta/episodes/chunk-*/file-*.parquet: files missing (the episode index)"),
    ("data/chunk-000/file-000.parquet", "episode 0: data/chunk-000/file-000.parquet: data file missing"),
])
def test_broken_folder_names_the_missing_file(tmp_path, missing, message):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    src = tmp_path / "src"
    _lerobot_dataset(src)
    LeRobotDataset("user/pushT", root=src)  # whole, lerobot itself loads it
    (src / missing).unlink()
    for call in (lambda: ingest(src, tmp_path / "out", IngestSettings()), lambda: load_dataset(src)):
        with pytest.raises(UserError) as err:
            call()
        assert str(err.value) == f"{src}: {message}"
    assert not (tmp_path / "out").exists()
    assert not (src / missing).exists()  # nothing fetched or recreated in the user's folder


def test_episode_missing_from_the_index(tmp_path):
    import pyarrow.parquet as pq

    src = tmp_path / "src"
    _lerobot_dataset(src)
    index = src / "meta/episodes/chunk-000/file-000.parquet"
    table = pq.read_table(index)
    pq.write_table(table.slice(0, 1), index)
    with pytest.raises(UserError) as err:
        ingest(src, tmp_path / "out", IngestSettings())
    assert str(err.value).startswith(f"{src}: meta/episodes: episode 1 missing from the episode index (1 listed, "
                                     "meta/info.json says 2")
    assert not (tmp_path / "out").exists()


def test_task_text_comes_from_the_dataset(tmp_path, capsys):
    written = _lerobot_dataset(tmp_path / "src")
    capsys.readouterr()
    ingest(tmp_path / "src", tmp_path / "out", IngestSettings())
    assert [ep.task for ep in load_dataset(tmp_path / "out").episodes] == [w["task"] for w in written]
    assert "no task text" not in capsys.readouterr().err
