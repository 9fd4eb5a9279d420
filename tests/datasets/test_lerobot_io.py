"""Round trip through lerobot's writer and our loader; frames match lerobot's own pyav and default
(torchcodec) decoding."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import assert_frames_match, write_robomimic

from gcl.datasets import IngestSettings, ingest
from gcl.datasets.reader import load_dataset
from gcl.datasets.schema import Episode
from gcl.datasets.writer import DatasetSpec, write_dataset
from gcl.errors import UserError
from gcl.files import staged_directory


SPEC = DatasetSpec(repo_id="local/test", fps=10, task_text="default task", state_names=["s0", "s1", "s2"],
                   action_names=["u0", "u1"], cameras=["front"], source_meta={"source": "unit"})


def _write(tmp_path, episodes):
    """``write_dataset`` as a direct caller that wants the dataset complete or not at all calls it."""
    root = tmp_path / "ds"
    with staged_directory(root) as target:
        summary = write_dataset(target, episodes, SPEC)
    return root, summary


def test_round_trip(tmp_path, two_episodes):
    root, summary = _write(tmp_path, two_episodes)
    assert summary["episodes"] == 2 and summary["frames"] == 12
    assert sorted(p.name for p in root.iterdir()) == ["data", "meta", "videos"]  # no PNG scratch left
    ds = load_dataset(root)
    assert ds.fps == 10 and ds.cameras == ["front"]
    assert ds.state_names == ["s0", "s1", "s2"] and ds.action_names == ["u0", "u1"]
    assert [e.length for e in ds.episodes] == [7, 5]
    for got, want in zip(ds.episodes, two_episodes, strict=True):
        np.testing.assert_array_equal(got.states, want.states.astype(np.float32))
        np.testing.assert_array_equal(got.actions, want.actions.astype(np.float32))
        assert got.task == want.task
        assert got.meta["condition"] == want.meta["condition"]
    assert ds.source_meta["source"] == "unit"
    frames = ds.load_frames("front")
    for got, want in zip(frames, two_episodes, strict=True):
        assert got.dtype == np.uint8
        assert_frames_match(got, want.images["front"])
    second = ds.load_frames("front", episodes=[1])[0]
    np.testing.assert_array_equal(second, frames[1])


def test_frames_match_lerobot_pyav(tmp_path, two_episodes):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root, _ = _write(tmp_path, two_episodes)
    frames = load_dataset(root).load_frames("front")
    lr = LeRobotDataset("local/test", root=root, video_backend="pyav")
    flat = [(e, k) for e, f in enumerate(frames) for k in range(len(f))]
    assert len(lr) == len(flat)
    for i in (0, 3, 6, 7, 11):
        item = lr[i]
        e, k = flat[i]
        theirs = (item["observation.images.front"].permute(1, 2, 0).numpy() * 255).round()
        assert np.abs(theirs - frames[e][k]).max() <= 1
        np.testing.assert_allclose(item["action"].numpy(), two_episodes[e].actions[k], rtol=1e-6, atol=1e-6)
        assert item["task"] == two_episodes[e].task


def test_lerobot_default_video_backend_decodes_an_ingested_dataset(tmp_path):
    """lerobot's default decoder (torchcodec, on the FFmpeg libraries `make` installs) reads what
    `ingest` wrote, frame for frame as our own PyAV loader does."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    write_robomimic(tmp_path / "demo.hdf5")
    ingest(tmp_path / "demo.hdf5", tmp_path / "ds", IngestSettings())
    ours = load_dataset(tmp_path / "ds")
    frames = ours.load_frames("agentview")
    lr = LeRobotDataset("local/demo", root=tmp_path / "ds")
    assert lr.video_backend == "torchcodec"
    flat = [(e, k) for e, f in enumerate(frames) for k in range(len(f))]
    assert len(lr) == len(flat)
    for i in range(len(lr)):
        e, k = flat[i]
        theirs = (lr[i]["observation.images.agentview"].permute(1, 2, 0).numpy() * 255).round()
        assert np.abs(theirs - frames[e][k]).max() <= 1, (e, k)


def test_nan_action_leaves_nothing(tmp_path, two_episodes):
    two_episodes[1].actions[2, 1] = np.nan
    two_episodes[1].meta["source_file"] = "demo.hdf5"
    with pytest.raises(UserError) as err:
        _write(tmp_path, two_episodes)
    msg = str(err.value)
    assert msg == "demo.hdf5: episode demo_1: action: contains NaN (first at step 2)"
    assert not (tmp_path / "ds").exists() and list(tmp_path.iterdir()) == []


def test_length_mismatch_and_existing_output(tmp_path, two_episodes):
    bad = Episode(two_episodes[0].states[:-1], two_episodes[0].actions, two_episodes[0].images, "t", {"episode": "e"})
    with pytest.raises(UserError, match="episode e: action: length 7 differs from observation.state length 6"):
        _write(tmp_path, [bad])
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "ds").mkdir()
    with pytest.raises(UserError, match="output exists already"):
        write_dataset(tmp_path / "ds", two_episodes, SPEC)


def test_frame_size_must_not_change(tmp_path, two_episodes):
    from conftest import moving_square

    two_episodes[1].images["front"] = moving_square(5, 16, 16)
    with pytest.raises(UserError, match="episode demo_1: observation.images.front: frame size 16x16 differs "
                                        "from the first episode's 32x32"):
        _write(tmp_path, two_episodes)
    assert list(tmp_path.iterdir()) == []
