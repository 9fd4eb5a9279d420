"""robomimic HDF5 (``data/demo_N/{actions, states, rewards, dones, obs/*}``, ``env_args``, ``mask/*``).

Image observations (uint8 (T, H, W, 3)) become video features named after the key without
``_image``; every low-dimensional observation is concatenated into ``observation.state`` in
key order, with names ``<key>_<i>``. With no ``obs`` group the flattened MuJoCo ``states`` are used.

What a simulator task needs to rebuild the demos is kept too: per frame ``rewards`` → ``next.reward``
(float32), ``dones`` → ``next.done`` (bool) and ``states`` (flattened MuJoCo state [time, qpos,
qvel]) → ``observation.sim_state`` (float64); per episode ``initial_sim_state`` (``states[0]``) and,
when the demo has a ``model_file`` attribute, its model XML as ``meta/gcl_models/<demo>.xml``
(``model_file`` in the episode meta, relative to the dataset root); ``masks`` → the episode's
``masks`` and ``meta/info.json`` ``splits`` (see :mod:`gcl.datasets.schema`).

Task text: ``--task``, else the file's ``data.attrs["problem_info"]`` ``language_instruction`` (as
LIBERO's robomimic-format files carry it), else the env name from ``env_args``.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from gcl.datasets.options import IngestSettings
from gcl.datasets.schema import DONE_KEY, REWARD_KEY, SIM_STATE_KEY, Episode, model_path
from gcl.datasets.sources.base import SourceData, resize_frames, vector_names
from gcl.datasets.sources.hdf5 import demo_names, json_attr, open_hdf5, read_array
from gcl.datasets.validation import check_lengths, check_matrix, check_robomimic_file
from gcl.errors import UserError

DEFAULT_FPS = 20.0


def _is_image(ds: h5py.Dataset) -> bool:
    return ds.dtype == np.uint8 and ds.ndim == 4 and ds.shape[-1] == 3


def _camera(key: str) -> str:
    return key[: -len("_image")] if key.endswith("_image") else key


def _schema(f: h5py.File, path: Path, first: str) -> tuple[list[str], dict[str, str], list[str], list[str]]:
    """(low-dim obs keys, camera → obs key, state names, skipped keys) from the first demo.

    Low-dimensional means (T,) or (T, d); other arrays that are not RGB frames (depth maps,
    segmentation) are skipped and listed in the provenance."""
    grp = f["data"][first]
    if "obs" not in grp:
        states = read_array(grp, "states", path, first)
        return [], {}, vector_names("sim_state", states.shape[1] if states.ndim == 2 else 1), []
    obs = grp["obs"]
    low = [k for k in obs.keys() if not _is_image(obs[k]) and obs[k].ndim <= 2]
    skipped = [k for k in obs.keys() if not _is_image(obs[k]) and obs[k].ndim > 2]
    cams = {_camera(k): k for k in obs.keys() if _is_image(obs[k])}
    names: list[str] = []
    for k in low:
        width = int(np.prod(obs[k].shape[1:])) if obs[k].ndim > 1 else 1
        names += vector_names(k, width)
    return low, cams, names, skipped


def _masks(f: h5py.File) -> dict[str, list[str]]:
    if "mask" not in f:
        return {}
    out = {}
    for key, ds in f["mask"].items():
        out[key] = [v.decode() if isinstance(v, bytes) else str(v) for v in ds[()]]
    return out


def _filtered(names: list[str], masks: dict[str, list[str]], key: str, path: Path) -> list[str]:
    """The demos of ``mask/<key>`` in file order, as robomimic's ``filter_key`` selects them."""
    if key not in masks:
        raise UserError(f"{path}: mask/{key}: no such filter key (the file has: "
                        f"{', '.join(sorted(masks)) or 'no masks'})")
    members = set(masks[key])
    missing = sorted(members - set(names))
    if missing:
        raise UserError(f"{path}: mask/{key}: names {missing[0]}, which is not a data/demo_N group")
    if not members:
        raise UserError(f"{path}: mask/{key}: the mask is empty")
    return [n for n in names if n in members]


def task_text(env_args: Any, problem: Any) -> str:
    """The file's own task text: ``problem_info`` ``language_instruction``, else ``env_args``
    ``env_name``, else "" (none)."""
    for value in ((problem or {}).get("language_instruction") if isinstance(problem, dict) else None,
                  env_args.get("env_name") if isinstance(env_args, dict) else None):
        if isinstance(value, str) and value.strip():
            return value.strip()
    return ""


def open_robomimic(path: Path, options: IngestSettings) -> SourceData:
    """Open a robomimic file; its masks and env_args go to the provenance."""
    f = open_hdf5(path)
    try:
        names = demo_names(f, path)
        env_args = json_attr(f["data"], "env_args", path, "data") or {}
        problem = json_attr(f["data"], "problem_info", path, "data") or {}
        masks = _masks(f)
        if options.filter_key is not None:
            names = _filtered(names, masks, options.filter_key, path)
        # the demos ingest keeps are checked: a broken demo outside the filter key is not read
        check_robomimic_file(f, path, names, json_attr(f["data"], "env_args", path, "data"))
        low, cams, state_names, skipped = _schema(f, path, names[0])
        first_actions = read_array(f["data"][names[0]], "actions", path, names[0])
    except BaseException:
        f.close()
        raise
    if options.cameras:
        missing = [c for c in options.cameras if c not in cams]
        if missing:
            f.close()
            raise UserError(f"{path}: episode {names[0]}: obs/{missing[0]}_image: camera not in file "
                            f"(has: {', '.join(cams) or 'none'})")
        cams = {c: cams[c] for c in options.cameras}
    kwargs = env_args.get("env_kwargs", {}) if isinstance(env_args, dict) else {}
    fps = options.fps or float(kwargs.get("control_freq", DEFAULT_FPS))
    robots = kwargs.get("robots")
    meta: dict[str, Any] = {
        "format": "robomimic", "source_file": str(path), "env_args": env_args, "masks": masks,
        **({"problem_info": problem} if problem else {}),
        **({"filter_key": options.filter_key} if options.filter_key is not None else {}),
        "low_dim_keys": low, "camera_keys": dict(cams), "skipped_obs_keys": skipped, "demos": names,
    }
    return SourceData(
        format="robomimic", fps=fps, state_names=state_names,
        action_names=vector_names("action", first_actions.shape[1] if first_actions.ndim == 2 else 1),
        cameras=list(cams), task=options.task or task_text(env_args, problem),
        episodes=_episodes(f, path, names, low, cams, masks, options), meta=meta,
        robot_type=str(robots[0] if isinstance(robots, list) else robots) if robots else None,
    )


def _episodes(f: h5py.File, path: Path, names: list[str], low: list[str], cams: dict[str, str],
              masks: dict[str, list[str]], options: IngestSettings) -> Iterator[Episode]:
    with f:
        for name in names:
            grp = f["data"][name]
            actions = check_matrix(read_array(grp, "actions", path, name), str(path), name, "actions")
            states = check_matrix(read_array(grp, "states", path, name), str(path), name, "states") \
                if "states" in grp else None
            lengths = {"actions": len(actions)}
            if states is not None:
                lengths["states"] = len(states)
            extras: dict[str, np.ndarray] = {}
            sums: dict[str, float] = {}
            for key, feature in (("rewards", REWARD_KEY), ("dones", DONE_KEY)):
                if key in grp:
                    arr = check_matrix(read_array(grp, key, path, name), str(path), name, key)
                    if arr.shape[1] != 1:
                        raise UserError(f"{path}: episode {name}: {key}: expected one value per step, got shape {arr.shape}")
                    extras[feature] = arr.astype(np.float32) if key == "rewards" else arr != 0
                    sums[f"sum_{key}"] = float(np.sum(arr))
                    lengths[key] = len(arr)
            if states is not None:
                extras[SIM_STATE_KEY] = states
            parts = []
            for k in low:
                arr = read_array(grp, f"obs/{k}", path, name)
                arr = check_matrix(arr.reshape(len(arr), -1), str(path), name, f"obs/{k}")
                lengths[f"obs/{k}"] = len(arr)
                parts.append(arr)
            images = {}
            for cam, k in cams.items():
                images[cam] = resize_frames(read_array(grp, f"obs/{k}", path, name), options.image_size)
                lengths[f"obs/{k}"] = len(images[cam])
            check_lengths(lengths, str(path), name)
            if low:
                x = np.concatenate(parts, axis=1)
            elif states is not None:
                x = states
            else:
                raise UserError(f"{path}: episode {name}: obs: neither obs/* nor states present")
            split = [k for k, members in masks.items() if name in members]
            meta: dict[str, Any] = {"episode": name, "source_file": str(path), "masks": split}
            meta.update(sums)
            if states is not None:
                meta["initial_sim_state"] = states[0].tolist()
            files = {}
            if "model_file" in grp.attrs:
                xml = grp.attrs["model_file"]
                files[model_path(name)] = xml.decode() if isinstance(xml, bytes) else str(xml)
                meta["model_file"] = model_path(name)
            yield Episode(x, actions, images, "", meta, extras, files)
