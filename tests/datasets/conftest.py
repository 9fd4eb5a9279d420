"""Small real fixtures for the dataset tests."""

from __future__ import annotations

import numpy as np
import pytest

from gcl.datasets.schema import Episode


def moving_square(T: int, h: int = 32, w: int = 32, phase: int = 0) -> np.ndarray:
    """A (T, h, w, 3) uint8 clip: a white square moving over a flat coloured background."""
    frames = np.zeros((T, h, w, 3), np.uint8)
    for t in range(T):
        frames[t] = (40 + 20 * ((t + phase) % 5), 80, 120)
        x = (2 * t + phase) % (w - 10)
        frames[t, 8:18, x : x + 10] = 255
    return frames


@pytest.fixture
def two_episodes() -> list[Episode]:
    """Two short episodes with different lengths, one camera, distinct task texts."""
    rng = np.random.default_rng(0)
    eps = []
    for e, T in enumerate((7, 5)):
        eps.append(
            Episode(
                states=rng.normal(size=(T, 3)),
                actions=rng.normal(size=(T, 2)),
                images={"front": moving_square(T, phase=e)},
                task=f"task {e}",
                meta={"episode": f"demo_{e}", "condition": e},
            )
        )
    return eps


def write_robomimic(path, lengths=(6, 4), size=32, nan_in=None, short_obs=None, masks=True):
    """A robomimic-schema HDF5 written with h5py: obs images + low-dim obs, states, rewards, dones, masks."""
    import json

    import h5py

    rng = np.random.default_rng(1)
    content = {}
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        data.attrs["env_args"] = json.dumps({"env_name": "Lift", "type": 1,
                                             "env_kwargs": {"control_freq": 10, "robots": ["Panda"]}})
        total = 0
        for e, T in enumerate(lengths):
            name = f"demo_{e}"
            g = data.create_group(name)
            ep = {
                "actions": rng.uniform(-1, 1, size=(T, 7)),
                "states": rng.normal(size=(T, 9)),
                "obs/robot0_eef_pos": rng.normal(size=(T, 3)),
                "obs/robot0_gripper_qpos": rng.normal(size=(T, 2)),
                "obs/agentview_image": moving_square(T, size, size, phase=e),
                "obs/agentview_depth": rng.uniform(size=(T, size, size, 1)).astype(np.float32),
            }
            if nan_in is not None and nan_in[0] == name:
                ep[nan_in[1]][1, 0] = np.nan
            if short_obs is not None and short_obs == name:
                ep["obs/robot0_eef_pos"] = ep["obs/robot0_eef_pos"][:-1]
            for k, v in ep.items():
                g.create_dataset(k, data=v)
            g.create_dataset("rewards", data=np.zeros(T))
            g.create_dataset("dones", data=np.eye(T)[-1])
            g.attrs["num_samples"] = T
            total += T
            content[name] = ep
        data.attrs["total"] = total
        if masks:
            f.create_dataset("mask/train", data=np.array([b"demo_0"]))
            f.create_dataset("mask/valid", data=np.array([b"demo_1"]))
    return content


def write_bag(path, kind="sqlite3", seconds=1.0, seed=0, encoding="rgb8", compressed=True, action_type="array",
              action_rate=10, drop=None, task=None):
    """A bag written with rosbags' own writers: joint states ~50 Hz, actions ~``action_rate`` Hz
    (10), images ~15 Hz.

    Every topic has its own jittered timestamps. ``drop`` maps "state", "action" or an image topic
    to (start_s, stop_s) windows, seconds after the recording's start, in which that topic sends
    nothing (stop_s None: to the end). ``task`` goes into a ROS2 bag's metadata ``custom_data``.
    Returns what was written, per topic:
    ``{"state": (t_ns, rows), "action": (t_ns, rows), "/cam/rgb": (t_ns, frames), ...}``.
    """
    import cv2
    from rosbags.typesys import Stores, get_typestore

    rng = np.random.default_rng(seed)
    ros1 = kind == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    T = ts.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    base = 1_700_000_000 * 10**9

    def stamps(rate, key):
        n = int(seconds * rate) + 1
        t = base + (np.arange(n) * 1e9 / rate + rng.uniform(-0.2, 0.2, n) * 1e9 / rate).astype(np.int64)
        t = np.sort(t) + int(rng.integers(0, 5_000_000))
        for start, stop in (drop or {}).get(key, ()):
            rel = (t - base) * 1e-9
            t = t[(rel < start) | (rel >= (np.inf if stop is None else stop))]
        return t

    def header(t, seq):
        stamp = Time(sec=int(t // 10**9), nanosec=int(t % 10**9))
        return Header(seq=seq, stamp=stamp, frame_id="base") if ros1 else Header(stamp=stamp, frame_id="base")

    if ros1:
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
        ser = ts.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(path, version=9, storage_plugin=plugin)
        ser = ts.serialize_cdr
    written = {}
    JS, Arr, Twist, Vec = (T[n] for n in ("sensor_msgs/msg/JointState", "std_msgs/msg/Float64MultiArray",
                                           "geometry_msgs/msg/Twist", "geometry_msgs/msg/Vector3"))
    Img, CImg = T["sensor_msgs/msg/Image"], T["sensor_msgs/msg/CompressedImage"]
    Layout = T["std_msgs/msg/MultiArrayLayout"]
    if task is not None:
        writer.set_custom_data("task", task)
    with writer:
        cj = writer.add_connection("/joint_states", JS.__msgtype__, typestore=ts)
        atype = {"array": Arr, "twist": Twist}[action_type]
        ca = writer.add_connection("/cmd", atype.__msgtype__, typestore=ts)
        ci = writer.add_connection("/cam/rgb", Img.__msgtype__, typestore=ts)
        cc = writer.add_connection("/wrist/compressed", CImg.__msgtype__, typestore=ts) if compressed else None
        t_j = stamps(50, "state")
        rows = np.stack([np.sin(t_j * 1e-9 * 3 + k) for k in range(2)] + [np.cos(t_j * 1e-9 * 3 + k) for k in range(2)], 1)
        for i, t in enumerate(t_j):
            msg = JS(header(t, i), ["j1", "j2"], rows[i, :2].copy(), rows[i, 2:].copy(), np.zeros(0))
            writer.write(cj, int(t), ser(msg, JS.__msgtype__))
        written["state"] = (t_j, rows)
        t_a = stamps(action_rate, "action")
        width = 3 if action_type == "array" else 6
        acts = rng.normal(size=(len(t_a), width))
        for i, t in enumerate(t_a):
            if action_type == "array":
                msg = Arr(Layout(dim=[], data_offset=0), acts[i].copy())
            else:
                msg = Twist(Vec(*acts[i, :3]), Vec(*acts[i, 3:]))
            writer.write(ca, int(t), ser(msg, atype.__msgtype__))
        written["action"] = (t_a, acts)
        t_i = stamps(15, "/cam/rgb")
        frames = np.stack([moving_square(1, 32, 32, phase=i)[0] for i in range(len(t_i))])
        for i, t in enumerate(t_i):
            f = frames[i]
            if encoding == "bgr8":
                data = f[..., ::-1]
            elif encoding == "mono8":
                data = f[..., 1]
            elif encoding == "16UC1":
                data = f[..., :2]
            else:
                data = f
            data = np.ascontiguousarray(data).reshape(-1)
            step = data.size // 32
            writer.write(ci, int(t), ser(Img(header(t, i), 32, 32, encoding, 0, step, data), Img.__msgtype__))
        written["/cam/rgb"] = (t_i, frames if encoding != "mono8" else np.repeat(frames[..., 1:2], 3, -1))
        if compressed:
            t_c = stamps(10, "/wrist/compressed")
            cframes = np.stack([moving_square(1, 32, 32, phase=2 * i)[0] for i in range(len(t_c))])
            for i, t in enumerate(t_c):
                ok, png = cv2.imencode(".png", cframes[i][..., ::-1])
                msg = CImg(header(t, i), "png", np.asarray(png, dtype=np.uint8).reshape(-1))
                writer.write(cc, int(t), ser(msg, CImg.__msgtype__))
            written["/wrist/compressed"] = (t_c, cframes)
    return written


def resample_expected(written, fps, action_interp="zoh"):
    """The clock and values the bag reader must produce: state interpolated, actions held (zoh) or
    interpolated (linear), images the latest at or before each tick."""
    image_topics = [k for k in written if k.startswith("/")]
    t0 = max(written[k][0][0] for k in written)
    t1 = min(written["state"][0][-1], written["action"][0][-1])
    n = int(np.floor((t1 - t0) * 1e-9 * fps + 1e-6)) + 1
    ticks = t0 + np.round(np.arange(n) * 1e9 / fps).astype(np.int64)
    out = {}
    for key in ("state", "action"):
        t, rows = written[key]
        if key == "action" and action_interp == "zoh":
            out[key] = rows[np.searchsorted(t, ticks, side="right") - 1]
            continue
        out[key] = np.stack([np.interp((ticks - t0) * 1e-9, (t - t0) * 1e-9, rows[:, j]) for j in range(rows.shape[1])], 1)
    for key in image_topics:
        t, frames = written[key]
        out[key] = frames[np.searchsorted(t, ticks, side="right") - 1]
    return out


def assert_frames_match(got, want, tol=6.0, distinct=True):
    """Decoded frames equal ``want`` within h264 loss and (``distinct``) each is nearest to its own source."""
    got = np.asarray(got).astype(np.int16)
    want = np.asarray(want).astype(np.int16)
    assert got.shape == want.shape, (got.shape, want.shape)
    dist = np.abs(got[:, None] - want[None]).mean(axis=(2, 3, 4))
    own = np.diag(dist)
    assert own.max() < tol, own.max()
    if distinct:
        assert np.all(own <= dist.min(axis=1) + 1e-9), "a decoded frame is closer to another source frame"


@pytest.fixture(scope="session")
def robosuite_demo(tmp_path_factory):
    """One native robosuite demo file for the session (recording it takes a while)."""
    return collect_robosuite(tmp_path_factory.mktemp("robosuite"))


def collect_robosuite(tmp_path, episodes=2, steps=4, size=32, camera="agentview", camera_obs=True):
    """Demos recorded with robosuite's DataCollectionWrapper on Lift (Panda), gathered into the
    native HDF5 exactly as ``collect_human_demonstrations.gather_demonstrations_as_hdf5`` does
    (minus its success filter: random actions never lift the cube).

    Returns (hdf5 path, per-demo list of the live env's observations before each action).
    """
    import glob
    import json
    import os

    import h5py
    import robosuite
    import robosuite.macros as macros
    from robosuite.controllers import load_composite_controller_config
    from robosuite.wrappers import DataCollectionWrapper

    config = {"env_name": "Lift", "robots": "Panda",
              "controller_configs": load_composite_controller_config(robot="Panda")}
    env = robosuite.make(**config, has_renderer=False, has_offscreen_renderer=camera_obs, use_camera_obs=camera_obs,
                         camera_names=[camera], camera_heights=size, camera_widths=size, ignore_done=True,
                         reward_shaping=True, control_freq=20)
    raw = tmp_path / "raw"
    env = DataCollectionWrapper(env, str(raw))
    rng = np.random.default_rng(0)
    flip = macros.IMAGE_CONVENTION == "opengl"
    seen = []
    for _ in range(episodes):
        obs = env.reset()
        record = []
        for _ in range(steps):
            record.append({k: (v[::-1] if flip and k.endswith("_image") else v).copy() for k, v in obs.items()})
            obs, _, _, _ = env.step(rng.uniform(-1, 1, size=env.action_dim))
        seen.append(record)
    env.close()
    path = tmp_path / "demo.hdf5"
    with h5py.File(path, "w") as f:
        grp = f.create_group("data")
        dirs = sorted(os.listdir(raw))
        for num, ep_directory in enumerate(dirs, start=1):
            states, actions = [], []
            for state_file in sorted(glob.glob(os.path.join(raw, ep_directory, "state_*.npz"))):
                dic = np.load(state_file, allow_pickle=True)  # our own fixture files, written just above
                env_name = str(dic["env"])
                states.extend(dic["states"])
                actions.extend(ai["actions"] for ai in dic["action_infos"])
            del states[-1]
            ep = grp.create_group(f"demo_{num}")
            ep.attrs["model_file"] = (raw / ep_directory / "model.xml").read_text()
            ep.create_dataset("states", data=np.array(states))
            ep.create_dataset("actions", data=np.array(actions))
        grp.attrs["repository_version"] = robosuite.__version__
        grp.attrs["env"] = env_name
        grp.attrs["env_info"] = json.dumps(config)
    return path, seen
