"""Write robomimic-schema HDF5 from arrays (pure h5py + numpy + json).

The layout is the one robomimic 0.3's ``scripts/dataset_states_to_obs.py`` writes after
``scripts/conversion/convert_robosuite.py`` (see tests/data/robomimic/README.md, whose files were made
with those tools under robosuite 1.4.1)::

    data                       attrs: total (int64, sum of num_samples),
                                      env_args (str: JSON {"env_name", "env_version", "type": 1,
                                      "env_kwargs"}, indent 4 as robomimic dumps it)
    data/demo_N                attrs: model_file (str, MuJoCo XML), num_samples (int64)
    data/demo_N/actions        float64 (T, A)
    data/demo_N/states         float64 (T, 1 + nq + nv)  flattened MuJoCo state [time, qpos, qvel]
    data/demo_N/rewards        float64 (T,)              reward of the transition (s_t, a_t, s_t+1)
    data/demo_N/dones          int64 (T,)
    data/demo_N/obs/<key>      float64 (T, d), or uint8 (T, H, W, 3) for ``*_image`` (upright);
                               written with the dtype given
    data/demo_N/next_obs/<key> the same keys, the observation after action t
    mask/<name>                bytes (``S``) arrays of demo names, e.g. mask/train, mask/valid

``obs`` and ``next_obs`` come from one array of T + 1 observations per key (the observation
after the last action included), or ``next_obs`` is given; :func:`robomimic_observation` turns a
robosuite observation dict into robomimic's env-wrapper view (``object`` for ``object-state``,
the ``robot0_*`` keys but not ``robot0_proprio-state``, the camera images).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

ROBOSUITE_ENV_TYPE = 1  # robomimic.envs.env_base.EnvType.ROBOSUITE_TYPE


@dataclass
class Demo:
    """One demo's arrays. ``obs`` maps each key to T + 1 rows (the last one the observation after
    the final action) unless ``next_obs`` is given, in which case both have T rows; with
    ``next_obs=None`` and T rows in ``obs`` no ``next_obs`` group is written (robomimic's
    ``--exclude-next-obs``)."""

    actions: np.ndarray
    obs: Mapping[str, np.ndarray]
    states: np.ndarray | None = None
    rewards: np.ndarray | None = None
    dones: np.ndarray | None = None
    model_file: str | None = None
    next_obs: Mapping[str, np.ndarray] | None = None
    attrs: Mapping[str, Any] = field(default_factory=dict)


def robomimic_env_args(env_name: str, env_kwargs: Mapping[str, Any], env_version: str) -> dict[str, Any]:
    """``env_args`` as robomimic's ``EnvRobosuite.serialize()`` gives it."""
    return {"env_name": env_name, "env_version": env_version, "type": ROBOSUITE_ENV_TYPE,
            "env_kwargs": dict(env_kwargs)}


def robomimic_observation(raw: Mapping[str, Any], robot_prefixes: Sequence[str] = ("robot0_",),
                          flip_images: bool = False) -> dict[str, np.ndarray]:
    """robomimic's ``EnvRobosuite.get_observation`` view of a robosuite observation dict: every
    ``*_image`` (turned upside down when ``flip_images``: robomimic flips robosuite's OpenGL-convention
    frames, so pass already-upright frames with the default), ``object`` = ``object-state``, and every
    key with a robot prefix except ``*proprio-state``."""
    out: dict[str, np.ndarray] = {}
    for key, value in raw.items():
        if key.endswith("_image"):
            out[key] = np.array(value[::-1] if flip_images else value)
    if "object-state" in raw:
        out["object"] = np.array(raw["object-state"])
    for prefix in robot_prefixes:
        for key, value in raw.items():
            if key.startswith(prefix) and key not in out and not key.endswith("proprio-state"):
                out[key] = np.array(value)
    return out


def robomimic_split(names: Sequence[str], valid_ratio: float = 0.1) -> dict[str, list[str]]:
    """``{"train", "valid"}`` as robomimic's ``scripts/split_train_val.py`` makes them (it seeds numpy
    with 0; here a private ``RandomState(0)`` gives the same draw without touching the global RNG).
    With fewer than 1 / ``valid_ratio`` demos ``valid`` is empty, as in robomimic."""
    demos = sorted(names)
    num_val = int(valid_ratio * len(demos))
    mask = np.zeros(len(demos))
    mask[:num_val] = 1.0
    np.random.RandomState(0).shuffle(mask)
    return {"train": [d for d, m in zip(demos, mask, strict=True) if m == 0],
            "valid": [d for d, m in zip(demos, mask, strict=True) if m == 1]}


def _obs_array(arr: Any) -> np.ndarray:
    """Observations keep their dtype, as robomimic's ``np.array(traj["obs"][k])`` does (robosuite's are
    float64, its frames uint8)."""
    return np.asarray(arr)


def _split_obs(name: str, demo: Demo, steps: int) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray] | None]:
    obs = {k: _obs_array(v) for k, v in demo.obs.items()}
    if not obs:
        raise ValueError(f"{name}: obs: no observation keys")
    if demo.next_obs is not None:
        nxt = {k: _obs_array(v) for k, v in demo.next_obs.items()}
        if set(nxt) != set(obs):
            raise ValueError(f"{name}: next_obs keys {sorted(nxt)} differ from obs keys {sorted(obs)}")
        for group, arrays in (("obs", obs), ("next_obs", nxt)):
            for k, a in arrays.items():
                if len(a) != steps:
                    raise ValueError(f"{name}: {group}/{k}: {len(a)} rows for {steps} actions")
        return obs, nxt
    lengths = {len(a) for a in obs.values()}
    if lengths == {steps + 1}:
        return {k: a[:-1] for k, a in obs.items()}, {k: a[1:] for k, a in obs.items()}
    if lengths == {steps}:
        return obs, None
    raise ValueError(f"{name}: obs: rows per key {sorted(lengths)} for {steps} actions "
                     f"(need {steps + 1}, or {steps} with next_obs given or none wanted)")


def _check_rows(name: str, key: str, arr: np.ndarray, steps: int) -> np.ndarray:
    if len(arr) != steps:
        raise ValueError(f"{name}: {key}: {len(arr)} rows for {steps} actions")
    return arr


def write_robomimic(path: Path | str, demos: Mapping[str, Demo] | Sequence[Demo], env_args: Mapping[str, Any] | str,
                    masks: Mapping[str, Sequence[str]] | None = None, compress: bool = False,
                    data_attrs: Mapping[str, Any] | None = None) -> Path:
    """Write ``demos`` (name -> :class:`Demo`, or a sequence named ``demo_0``, ``demo_1``, ...) to ``path``
    atomically and return it.

    ``env_args``: a dict (dumped as robomimic dumps it, ``indent=4``) or a JSON string stored as is.
    ``masks``: filter keys (name -> demo names); None gives robomimic's own 90/10 split
    (:func:`robomimic_split`), ``{}`` no ``mask`` group. ``compress``: gzip ``obs``/``next_obs`` as
    robomimic's ``--compress`` does. ``data_attrs``: further ``data`` attributes (e.g. ``problem_info``)."""
    path = Path(path)
    named = dict(demos) if isinstance(demos, Mapping) else {f"demo_{i}": d for i, d in enumerate(demos)}
    if not named:
        raise ValueError(f"{path}: no demos")
    if masks is None:
        masks = robomimic_split(list(named))
    for key, members in masks.items():
        unknown = [m for m in members if m not in named]
        if unknown:
            raise ValueError(f"{path}: mask/{key}: {unknown[0]} is not a demo")
    args_text = env_args if isinstance(env_args, str) else json.dumps(dict(env_args), indent=4)
    json.loads(args_text)  # must be JSON
    kwargs = {"compression": "gzip"} if compress else {}
    tmp = path.with_name(f".{path.name}.tmp")
    total = 0
    try:
        with h5py.File(tmp, "w") as f:
            data = f.create_group("data")
            for name, demo in named.items():
                actions = np.asarray(demo.actions, dtype=np.float64)
                if actions.ndim != 2:
                    raise ValueError(f"{name}: actions: shape {actions.shape}, need (T, action_dim)")
                steps = len(actions)
                obs, nxt = _split_obs(name, demo, steps)
                g = data.create_group(name)
                g.create_dataset("actions", data=actions)
                for key, value, dtype, flat in (("states", demo.states, np.float64, False),
                                                ("rewards", demo.rewards, np.float64, True),
                                                ("dones", demo.dones, np.int64, True)):
                    if value is not None:
                        arr = np.asarray(value).astype(dtype)
                        g.create_dataset(key, data=_check_rows(name, key, arr.reshape(-1) if flat else arr, steps))
                for k, a in obs.items():
                    g.create_dataset(f"obs/{k}", data=a, **kwargs)
                    if nxt is not None:
                        g.create_dataset(f"next_obs/{k}", data=nxt[k], **kwargs)
                if demo.model_file is not None:
                    g.attrs["model_file"] = demo.model_file
                g.attrs["num_samples"] = np.int64(steps)
                for k, v in demo.attrs.items():
                    g.attrs[k] = v
                total += steps
            for key, members in masks.items():
                f.create_dataset(f"mask/{key}", data=np.array(list(members), dtype="S"))
            data.attrs["total"] = np.int64(total)
            data.attrs["env_args"] = args_text
            for k, v in (data_attrs or {}).items():
                data.attrs[k] = v
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
