"""The features stage on a synthetic moving-blob video written through lerobot's own writer."""

from __future__ import annotations

import json
from pathlib import Path

import av
import numpy as np
import pyarrow.parquet as pq
import pytest
from safetensors.numpy import load_file

from gcl.errors import UserError
from gcl.perception import AutoencoderSettings, FeatureSettings, FeatureTracker, load_feature_encoder, read_features
from gcl.pipelines.features import extract_features
from perception_blobs import blob_episode

FPS = 10
EPISODES, LENGTH, SIZE = 4, 40, 40


def write_lerobot(root: Path, episodes: list[tuple[np.ndarray, np.ndarray]], camera: str | None) -> None:
    """A LeRobot v3.0 dataset via LeRobotDataset.create/add_frame/save_episode/finalize (h264, pyav)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    features = {
        "observation.state": {"dtype": "float32", "shape": (2,), "names": ["x", "y"]},
        "action": {"dtype": "float32", "shape": (2,), "names": ["vx", "vy"]},
    }
    if camera is not None:
        features[f"observation.images.{camera}"] = {
            "dtype": "video", "shape": (SIZE, SIZE, 3), "names": ["height", "width", "channels"],
        }
    ds = LeRobotDataset.create(repo_id="local/blobs", fps=FPS, features=features, root=root,
                               use_videos=camera is not None, vcodec="h264", video_backend="pyav")
    for frames, centres in episodes:
        for t in range(len(centres)):
            frame = {"observation.state": centres[t].astype(np.float32),
                     "action": np.zeros(2, dtype=np.float32), "task": "follow the blob"}
            if camera is not None:
                frame[f"observation.images.{camera}"] = frames[t]
            ds.add_frame(frame)
        ds.save_episode(parallel_encoding=False)
    ds.finalize()


@pytest.fixture(scope="module")
def blob_data(tmp_path_factory) -> tuple[Path, np.ndarray, Path]:
    """(dataset root, blob centres of all frames (N,2), a features dir trained on it)."""
    base = tmp_path_factory.mktemp("blobs")
    episodes = [blob_episode(LENGTH, phase, SIZE) for phase in range(EPISODES)]
    write_lerobot(base / "ds", episodes, "top")
    settings = FeatureSettings(autoencoder={"points": 16, "channels": (16, 16)},
                               training={"epochs": 30, "batch_size": 8, "lr": 1e-3}, seed=0)
    summary = extract_features(base / "ds", base / "features", settings)
    (base / "summary.json").write_text(json.dumps(summary))
    return base / "ds", np.concatenate([c for _, c in episodes]), base / "features"


def test_trained_point_tracks_the_blob_and_loss_halves(blob_data) -> None:
    _, centres, out = blob_data
    summary = json.loads((out.parent / "summary.json").read_text())
    assert sorted(p.name for p in out.iterdir()) == [
        "config.json", "encoder.safetensors", "features.parquet", "overlay.mp4", "training_curve.png",
    ]
    assert summary["trained"] and summary["camera"] == "top" and summary["frames"] == EPISODES * LENGTH
    assert summary["reconstruction_last_epoch"] <= 0.5 * summary["reconstruction_first_epoch"]
    table = pq.read_table(out / "features.parquet")
    assert table.column_names == ["index", "episode_index", "frame_index", "feature_points",
                                  "feature_velocities", "kept"]
    assert table.column("index").to_pylist() == list(range(EPISODES * LENGTH))
    kept = np.asarray(table.column("kept")[0].as_py())
    assert kept.shape == (32,) and kept.any()
    features = read_features(out)
    assert sorted(features) == list(range(EPISODES))
    n_kept = int(kept.sum())
    points = np.concatenate([features[e][0] for e in range(EPISODES)])
    velocities = np.concatenate([features[e][1] for e in range(EPISODES)])
    assert points.shape == velocities.shape == (EPISODES * LENGTH, n_kept)
    one_points, one_velocities = read_features(out, 2)
    assert np.array_equal(one_points, features[2][0]) and np.array_equal(one_velocities, features[2][1])
    with pytest.raises(UserError, match="episode 9: episode_index"):
        read_features(out, 9)
    corr = [abs(np.corrcoef(points[:, j], centres[:, j % 2])[0, 1]) for j in range(n_kept)]
    assert max(corr) >= 0.95, corr
    config = json.loads((out / "config.json").read_text())
    assert config["image_size"] == [SIZE, SIZE] and config["camera"] == "top" and config["fps"] == FPS
    dropped = config["training"]["pruning"]["dropped"]
    assert set(map(int, dropped)) | set(config["kept"]) == set(range(16))
    assert all(r.split(":")[0] in {"static", "absent", "inconsistent", "duplicate", "surplus"} for r in dropped.values())
    assert summary["kept"] == config["kept"] and np.array_equal(np.flatnonzero(kept[::2]), config["kept"])


def test_velocities_and_live_tracker_match_the_parquet(blob_data) -> None:
    root, _, out = blob_data
    from gcl.datasets import load_dataset

    frames = load_dataset(root).load_frames("top")
    features = read_features(out)
    encoder = load_feature_encoder(out)
    tracker = FeatureTracker(encoder, dt=1.0 / FPS)
    d = tracker.dim
    for e in (0, 3):
        tracker.reset()
        live = np.stack([np.concatenate(tracker(f)) for f in frames[e]])
        pts, vel = features[e]
        # One frame at a time or 40 in a batch: float32 convolutions round differently (~1e-6).
        np.testing.assert_allclose(live[:, :d], pts, atol=1e-5)
        np.testing.assert_allclose(live[:, d:], vel, atol=1e-3)
        assert np.array_equal(vel[0], np.zeros(d))
        assert np.abs(vel[1:]).max() > 0  # Kalman-filtered velocities of a moving blob


def test_overlay_and_curve_are_readable(blob_data) -> None:
    _, _, out = blob_data
    with av.open(str(out / "overlay.mp4")) as container:
        stream = container.streams.video[0]
        assert stream.codec_context.name == "h264"
        decoded = [f.to_ndarray(format="rgb24") for f in container.decode(stream)]
    assert len(decoded) == EPISODES * LENGTH
    assert decoded[0].shape[0] >= 192 and decoded[0].shape[0] % 2 == 0
    assert (out / "training_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_applying_a_trained_encoder_reproduces_its_features(blob_data, tmp_path) -> None:
    root, _, out = blob_data
    summary = extract_features(root, tmp_path / "applied", FeatureSettings(encoder=out))
    assert not summary["trained"]
    assert summary["kept"] == json.loads((out / "config.json").read_text())["kept"]
    a, b = read_features(out), read_features(tmp_path / "applied")
    assert sorted(a) == sorted(b)
    assert all(np.array_equal(a[e][0], b[e][0]) and np.array_equal(a[e][1], b[e][1]) for e in a)
    w1, w2 = load_file(str(out / "encoder.safetensors")), load_file(str(tmp_path / "applied/encoder.safetensors"))
    assert all(np.array_equal(w1[k], w2[k]) for k in w1)


def test_same_seed_same_artifacts(blob_data, tmp_path) -> None:
    root, _, _ = blob_data
    settings = FeatureSettings(autoencoder={"points": 4, "channels": (8, 8)}, training={"epochs": 2, "batch_size": 16},
                               seed=7)
    extract_features(root, tmp_path / "a", settings)
    extract_features(root, tmp_path / "b", settings)
    w1, w2 = load_file(str(tmp_path / "a/encoder.safetensors")), load_file(str(tmp_path / "b/encoder.safetensors"))
    assert sorted(w1) == sorted(w2) and all(np.array_equal(w1[k], w2[k]) for k in w1)
    assert pq.read_table(tmp_path / "a/features.parquet").equals(pq.read_table(tmp_path / "b/features.parquet"))


def test_bad_input_is_one_line_and_writes_nothing(blob_data, tmp_path) -> None:
    root, _, out = blob_data
    cases = [
        (FeatureSettings(cameras=["wrist"], training={"epochs": 1}), r"--camera wrist: no such camera \(have top\)"),
        (FeatureSettings(cameras=["top", "top"], training={"epochs": 1}), r"--camera top: given twice"),
        (FeatureSettings(autoencoder={"image_size": (20, 20)}, training={"epochs": 1}), r"image size 20x20: too small"),
        (FeatureSettings(encoder=out, autoencoder={"image_size": (48, 48)}),
         r"features.autoencoder.image_size 48x48: the encoder takes 40x40"),
        (FeatureSettings(encoder=tmp_path / "nope"), r"config.json: not found"),
    ]
    for i, (settings, message) in enumerate(cases):
        target = tmp_path / f"out{i}"
        with pytest.raises(UserError, match=message) as err:
            extract_features(root, target, settings)
        assert "\n" not in str(err.value)
        assert not target.exists()
    assert list(tmp_path.iterdir()) == []  # no staging directory left behind either


def test_dataset_without_camera_is_a_user_error(tmp_path) -> None:
    centres = np.zeros((5, 2))
    write_lerobot(tmp_path / "ds", [(np.zeros((5, SIZE, SIZE, 3), np.uint8), centres)], camera=None)
    with pytest.raises(UserError, match="no video camera"):
        extract_features(tmp_path / "ds", tmp_path / "out", FeatureSettings(training={"epochs": 1}))
    assert not (tmp_path / "out").exists()


def test_decoder_scale_sets_the_reconstruction_size() -> None:
    assert AutoencoderSettings(image_size=(64, 64)).resolved_decoder_size() == (16, 16)  # paper's 1/4
    assert AutoencoderSettings(image_size=(64, 48), decoder_scale=0.5).resolved_decoder_size() == (32, 24)
    for bad in (0.0, 1.5):
        with pytest.raises(UserError, match="^autoencoder.decoder_scale: "):
            FeatureSettings(autoencoder={"decoder_scale": bad})
