"""Small real fixtures for the dataset tests."""

from __future__ import annotations

import numpy as np
import pytest

from gcl.datasets.lerobot_io import Episode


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
