"""Two cameras on reach_visual: points per camera in the order given, the live side renders both,
and ``--write-dataset`` gives a dataset with the points that lerobot loads as a state input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gcl.envs import get_task, rollout
from gcl.perception import FeatureSettings, FeatureTracker, load_feature_encoder, read_features
from gcl.pipelines.features import extract_features, write_feature_dataset
from gcl.algorithms.rollouts import LiveFeatures, initial_state, sample_trajectory

SIZE = 32
CAMERAS = ("reachview", "agentview")
ORDER = ["agentview", "reachview"]  # the order the features stage is asked for


@pytest.fixture(scope="module")
def two_camera_run(tmp_path_factory) -> tuple[Path, Path, object, list]:
    """reach_visual expert demos of 2 conditions with both cameras, written by lerobot's writer,
    and a features folder trained on them with --camera agentview --camera reachview."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    base = tmp_path_factory.mktemp("cams")
    task = get_task("reach_visual")
    conditions = task.conditions("train")[:2]
    features = {
        "observation.state": {"dtype": "float32", "shape": (task.dX,), "names": list(task.state_names)},
        "action": {"dtype": "float32", "shape": (task.dU,), "names": list(task.action_names)},
        **{f"observation.images.{c}": {"dtype": "video", "shape": (SIZE, SIZE, 3),
                                       "names": ["height", "width", "channels"]} for c in CAMERAS},
    }
    ds = LeRobotDataset.create(repo_id="local/cams", fps=int(round(1 / task.dt)), features=features,
                               root=base / "ds", use_videos=True, vcodec="h264", video_backend="pyav")
    seen = []

    def record(expert):
        def policy(t, x, frames):
            seen.append(frames)
            return expert(t, x)
        return policy

    for cond in conditions:
        seen.clear()
        r = rollout(task, cond, record(task.expert(cond, np.random.default_rng(0))), camera=CAMERAS,
                    image_size=(SIZE, SIZE))
        assert all(isinstance(f, tuple) and len(f) == 2 for f in seen)
        np.testing.assert_array_equal(r.frames, np.stack([f[0] for f in seen]))  # the first camera's
        for t in range(task.horizon):
            ds.add_frame({"observation.state": r.X[t].astype(np.float32), "action": r.U[t].astype(np.float32),
                          "task": "reach", **{f"observation.images.{c}": seen[t][i] for i, c in enumerate(CAMERAS)}})
        ds.save_episode(parallel_encoding=False)
    ds.finalize()
    settings = FeatureSettings(cameras=ORDER, seed=0, autoencoder={"points": 4, "channels": (8, 8)},
                               training={"epochs": 2, "batch_size": 8}, pruning={"min_kept": 1})
    summary = extract_features(base / "ds", base / "features", settings)
    return base / "ds", base / "features", task, summary


def test_points_per_camera_in_the_order_given(two_camera_run) -> None:
    root, out, _, summary = two_camera_run
    config = json.loads((out / "config.json").read_text())
    assert config["cameras"] == ORDER and summary["cameras"] == ORDER and config["camera"] == "agentview"
    assert set(config["training"]["history"]) == set(ORDER)
    assert set(config["training"]["pruning"]["cameras"]) == set(ORDER)
    kept = config["kept"]
    assert all(0 <= i < 8 for i in kept)
    assert any(i < 4 for i in kept) and any(i >= 4 for i in kept)  # min_kept holds per camera
    encoder = load_feature_encoder(out)
    assert encoder.cameras == tuple(ORDER) and encoder.points == 8
    from gcl.datasets import load_dataset

    ds = load_dataset(root)
    frames = {c: ds.load_frames(c) for c in ORDER}
    # camera c's points are the c-th block of K: the one-camera encoders give them alone
    both = encoder.encode([frames[c][0] for c in ORDER])
    for c, camera in enumerate(ORDER):
        from gcl.perception.encoder import FeatureEncoder

        alone = FeatureEncoder(encoder.settings, [encoder.modules[c]], np.ones(4, bool), cameras=(camera,))
        np.testing.assert_array_equal(alone.encode(frames[camera][0]), both[:, 8 * c : 8 * (c + 1)])
    tracker = FeatureTracker(encoder, dt=ds.info["fps"] ** -1)
    points, velocities = tracker.track([frames[c][1] for c in ORDER])
    stored = read_features(out, 1)
    np.testing.assert_allclose(points, stored[0], atol=1e-5)
    with pytest.raises(ValueError, match="2 camera"):
        encoder.encode(frames["agentview"][0])


def test_live_features_render_each_camera(two_camera_run) -> None:
    _, out, task, _ = two_camera_run
    from gcl.pipelines.demos import load_live_features
    from gcl.policy import LinearGaussianController

    live = load_live_features(out, task)
    assert live.cameras == tuple(ORDER) and live.view == tuple(ORDER)
    cond = task.conditions("train")[0]
    encoder = live.encoder
    d = int(encoder.kept.sum()) * 2
    z0 = initial_state(task, cond, live)
    assert z0.shape == (task.dX + 2 * d,)
    # the first frame's points are the tracker's output on both cameras' renders, in order
    env = task.make_env(cond)
    try:
        env.reset()
        shots = [env.render(c, SIZE, SIZE) for c in ORDER]
    finally:
        env.close()
    expected, _ = FeatureTracker(encoder, live.dt)(tuple(shots))
    np.testing.assert_array_equal(z0[task.dX : task.dX + d], expected)
    T, dZ = task.horizon, task.dX + 2 * d
    controller = LinearGaussianController(np.zeros((T, task.dU, dZ)), np.zeros((T, task.dU)),
                                          np.tile(1e-4 * np.eye(task.dU), (T, 1, 1)))
    traj = sample_trajectory(task, cond, controller, np.random.default_rng(0), live)
    assert traj.Z.shape == (T, dZ) and traj.frames.shape == (T, SIZE, SIZE, 3)
    np.testing.assert_array_equal(traj.Z[0], z0)
    np.testing.assert_array_equal(traj.frames[0], shots[0])  # videos show the first camera


ENV = "observation.environment_state"


def test_write_dataset_adds_the_points_as_lerobot_env_state(two_camera_run, tmp_path) -> None:
    from lerobot.configs.types import FeatureType
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.datasets.utils import dataset_to_policy_features

    root, out, _, _ = two_camera_run
    target = write_feature_dataset(root, out, tmp_path / "with_points")
    ds = LeRobotDataset("local/with_points", root=target, video_backend="pyav")
    kept = len(json.loads((out / "config.json").read_text())["kept"])
    d = 2 * kept
    info = ds.meta.features[ENV]
    assert info["dtype"] == "float32" and list(info["shape"]) == [2 * d]
    assert info["names"][:2] == ["p0_x", "p0_y"] and info["names"][d : d + 2] == ["p0_vx", "p0_vy"]
    assert info["names"][d - 1] == f"p{kept - 1}_y" and info["names"][-1] == f"p{kept - 1}_vy"
    assert not any(k.startswith("observation.feature") for k in ds.meta.features)
    features = read_features(out)
    item = ds[45]  # episode 1, frame 5
    assert int(item["episode_index"]) == 1 and int(item["frame_index"]) == 5
    np.testing.assert_allclose(item[ENV].numpy()[:d], features[1][0][5], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(item[ENV].numpy()[d:], features[1][1][5], rtol=1e-6, atol=1e-6)
    assert tuple(item["observation.images.agentview"].shape) == (3, SIZE, SIZE)
    policy = dataset_to_policy_features(ds.meta.features)
    assert policy[ENV].type == FeatureType.ENV and policy["observation.state"].type == FeatureType.STATE
    stats = ds.meta.stats[ENV]
    all_points = np.concatenate([features[e][0] for e in sorted(features)])
    np.testing.assert_allclose(stats["mean"][:d], all_points.mean(axis=0), atol=1e-5)
    assert (root / "meta" / "info.json").is_file() and len(ds) == 80
    from gcl.errors import UserError

    with pytest.raises(UserError, match="output exists already"):
        write_feature_dataset(root, out, target)
    with pytest.raises(UserError, match="apart from the dataset"):
        write_feature_dataset(root, out, root / "inside")
    assert not (root / "inside").exists()
    with pytest.raises(UserError, match="has this feature already"):
        write_feature_dataset(target, out, tmp_path / "twice")
    assert not (tmp_path / "twice").exists()


def _lerobot_policy(kind: str, inputs: dict):
    """A small ACT or Diffusion config of lerobot's own classes (sizes cut so a step takes a second)."""
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig

    if kind == "act":
        return ACTConfig(device="cpu", input_features=inputs, chunk_size=4, n_action_steps=4, dim_model=32,
                         n_heads=2, dim_feedforward=64, n_encoder_layers=1, n_decoder_layers=1,
                         n_vae_encoder_layers=1, latent_dim=4, push_to_hub=False)
    return DiffusionConfig(device="cpu", input_features=inputs, n_obs_steps=2, horizon=8, n_action_steps=4,
                           drop_n_last_frames=3, down_dims=(16, 32), n_groups=4, kernel_size=3,
                           diffusion_step_embed_dim=16, num_train_timesteps=10, push_to_hub=False)


@pytest.mark.parametrize("kind", ["act", "diffusion"])
def test_lerobot_act_and_diffusion_train_on_the_feature_points(two_camera_run, tmp_path, kind) -> None:
    """lerobot's own training step (policy.forward → loss, Adam) and select_action on a
    --write-dataset output: the points reach the policy as its env_state_feature."""
    import torch
    from lerobot.configs.types import FeatureType
    from lerobot.datasets.factory import resolve_delta_timestamps
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
    from lerobot.datasets.utils import dataset_to_policy_features
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    root, out, task, _ = two_camera_run
    target = write_feature_dataset(root, out, tmp_path / "with_points")
    meta = LeRobotDatasetMetadata("local/with_points", root=target)
    features = dataset_to_policy_features(meta.features)
    # the vectors only: the point is the ENV input, and the image backbones would dominate the time
    inputs = {k: f for k, f in features.items() if f.type in (FeatureType.STATE, FeatureType.ENV)}
    cfg = _lerobot_policy(kind, inputs)
    policy = make_policy(cfg, ds_meta=meta)
    assert cfg.env_state_feature is not None and cfg.env_state_feature.shape == meta.features[ENV]["shape"]
    assert tuple(cfg.robot_state_feature.shape) == (task.dX,)
    preprocess, postprocess = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    ds = LeRobotDataset("local/with_points", root=target, video_backend="pyav",
                        delta_timestamps=resolve_delta_timestamps(cfg, meta))
    torch.manual_seed(0)
    loader = torch.utils.data.DataLoader(ds, batch_size=4, shuffle=True, generator=torch.Generator().manual_seed(0))
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-3)
    before = [p.detach().clone() for p in policy.parameters()]
    policy.train()
    for _, batch in zip(range(2), loader, strict=False):
        loss, _ = policy.forward(preprocess(batch))
        assert torch.isfinite(loss)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert any(not torch.equal(a, b) for a, b in zip(before, policy.parameters(), strict=True))
    policy.eval()
    policy.reset()
    frame = LeRobotDataset("local/with_points", root=target, video_backend="pyav")[0]
    obs = {k: frame[k].unsqueeze(0) for k in inputs}
    with torch.no_grad():
        action = postprocess(policy.select_action(preprocess(obs)))
    assert tuple(action.shape) == (1, task.dU) and torch.isfinite(action).all()
