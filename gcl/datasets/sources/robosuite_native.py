"""robosuite's native demo HDF5 (``collect_human_demonstrations.py``: ``data/demo_N/{states, actions}``,
``model_file``, ``env_info``), replayed state by state and rendered with OSMesa.

Per episode: rebuild the env from ``env_info``, reset it from the demo's model XML
(``edit_model_xml`` + ``reset_from_xml_string``), set each flattened MuJoCo state [time, qpos,
qvel], ``forward``, and read the observations: every ``--camera`` at ``--image-size`` and the
proprioceptive + object observables concatenated into ``observation.state``. Episodes are
rendered in a spawned process pool, one env per worker, by ``gcl.render.CameraRenderer``
(robosuite's own frames when ``fast_render`` is off; MSAA, shadows, reflections and skybox off
and a frame-sized buffer when on, about 2x faster: rendering is the slow stage, docs/design.md §4).

The demo itself is kept for a simulator task to restore it: the file's ``states`` become the
``observation.sim_state`` feature (float64), ``states[0]`` the episode's ``initial_sim_state``, and
the demo's ``model_file`` XML is saved as ``meta/gcl_models/<demo>.xml`` (episode meta
``model_file``, relative to the dataset root).
"""

from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gcl.datasets.options import DEFAULT_IMAGE_SIZE, IngestSettings
from gcl.datasets.schema import SIM_STATE_KEY, Episode, model_path
from gcl.datasets.sources.base import SourceData, vector_names
from gcl.datasets.sources.hdf5 import demo_names, json_attr, open_hdf5, read_array
from gcl.datasets.validation import check_env_info, check_lengths, check_matrix, check_mjcf
from gcl.errors import UserError
from gcl.processes import spawn_pool

DEFAULT_CAMERA = "agentview"
DEFAULT_FPS = 20.0
FRAMES_PER_WORKER = 1000  # ~25 s of rendering at 84x84: well above a worker's start-up cost


@dataclass(frozen=True)
class RenderJob:
    """One episode to replay: file, demo group, env description, cameras and size."""

    path: str
    demo: str
    env_info: str
    cameras: tuple[str, ...]
    size: tuple[int, int]
    fast_render: bool


_ENVS: dict[tuple, Any] = {}
_LOADED: dict[str, Any] = {}  # the model XML the worker's env holds now, and its camera renderer


def _env(job: RenderJob) -> Any:
    """The worker's env for this job's description (built once per worker)."""
    key = (job.env_info,)
    if key not in _ENVS:
        from gcl import robosuite_compat as compat

        robosuite = compat.import_robosuite()
        info = json.loads(job.env_info)
        name = info.pop("env_name", None)
        try:  # a file of robosuite <= 1.4: its controller config in robosuite 1.5's composite form
            kwargs, _ = compat.convert_env_kwargs(str(name), info)
        except UserError as exc:
            raise UserError(f"{job.path}: data: env_info: {exc}") from None
        try:
            env = robosuite.make(  # frames come from our CameraRenderer, not robosuite's observables
                name, **kwargs, has_renderer=False, has_offscreen_renderer=False, use_camera_obs=False,
                ignore_done=True, hard_reset=False,
            )
        except Exception as exc:  # robosuite raises bare Exception/ValueError/KeyError for bad configs
            raise UserError(f"{job.path}: data: env_info: robosuite cannot build the env ({_first_line(exc)})") from None
        if compat.recorded_layout(info) == compat.OLD_LAYOUT:
            compat.accept_old_models(env, compat.robot_names(kwargs))  # its demos' 1.4 model XMLs
        _ENVS.clear()
        _ENVS[key] = env
        _unload()
    return _ENVS[key]


def model_cameras(xml: str, path: Path, demo: str) -> list[str]:
    """Camera names declared in a demo's model XML."""
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        raise UserError(f"{path}: episode {demo}: model_file: not valid XML ({exc})") from None
    return [c.get("name") for c in root.iter("camera") if c.get("name")]


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _unload() -> None:
    if "renderer" in _LOADED:
        _LOADED["renderer"].close()
    _LOADED.clear()


def _low_dim_keys(obs: dict[str, np.ndarray]) -> list[str]:
    return [k for k in obs if not k.endswith(("-state", "_image", "_depth", "_segmentation"))]


def render_episode(job: RenderJob) -> dict[str, Any]:
    """Replay one demo's states; return observation names/values and frames (runs in a worker)."""
    import h5py

    from gcl.render import CameraRenderer

    with h5py.File(job.path, "r") as f:
        grp = f[f"data/{job.demo}"]
        states = grp["states"][()]
        xml = grp.attrs["model_file"]
    xml = xml.decode() if isinstance(xml, bytes) else str(xml)
    env = _env(job)
    xml = env.edit_model_xml(xml)
    if _LOADED.get("key") != (xml, job.fast_render):  # demos may share the model: load it once per worker
        _unload()
        try:
            env.reset_from_xml_string(xml)
        except Exception as exc:  # mujoco's XML errors
            raise UserError(f"{job.path}: episode {job.demo}: model_file: cannot load ({_first_line(exc)})") from None
        _LOADED["key"] = (xml, job.fast_render)
        # group 0 holds robosuite's collision geoms, which its own renderer hides too
        _LOADED["renderer"] = CameraRenderer(env.sim.model._model, env.sim.data._data, fast=job.fast_render,
                                             hide_groups=(0,))
    renderer = _LOADED["renderer"]
    env.sim.reset()
    width = 1 + env.sim.model.nq + env.sim.model.nv
    if states.ndim != 2 or states.shape[1] != width:
        raise UserError(f"{job.path}: episode {job.demo}: states: width {states.shape[-1]} does not fit the "
                        f"model (1 + nq + nv = {width})")

    frames = {c: np.zeros((len(states), *job.size, 3), np.uint8) for c in job.cameras}
    rows, keys = [], None
    for t, state in enumerate(states):
        env.sim.set_state_from_flattened(state)
        env.sim.forward()
        obs = env._get_observations(force_update=True)
        if keys is None:
            keys = _low_dim_keys(obs)
        rows.append(np.concatenate([np.asarray(obs[k], dtype=np.float64).reshape(-1) for k in keys]))
        for c in job.cameras:
            frames[c][t] = renderer.render(c, *job.size)
    names = [n for k in keys for n in vector_names(k, int(np.asarray(obs[k]).size))]
    return {"names": names, "states": np.stack(rows), "frames": frames}


def open_robosuite(path: Path, options: IngestSettings) -> SourceData:
    """Check the file (lengths, NaN) and plan one render job per demo."""
    f = open_hdf5(path)
    with f:
        names = demo_names(f, path)
        env_info = json_attr(f["data"], "env_info", path, "data")
        if not isinstance(env_info, dict) or "env_name" not in env_info:
            raise UserError(f"{path}: data: env_info: attribute missing or without env_name")
        actions: dict[str, np.ndarray] = {}
        demos: dict[str, tuple[np.ndarray, str]] = {}  # the file's states and model XML per demo
        for name in names:
            grp = f["data"][name]
            if "model_file" not in grp.attrs:
                raise UserError(f"{path}: episode {name}: model_file: attribute missing")
            xml = grp.attrs["model_file"]
            xml = xml.decode() if isinstance(xml, bytes) else str(xml)
            check_mjcf(xml, path, name)
            have = model_cameras(xml, path, name)
            for cam in options.cameras or [DEFAULT_CAMERA]:
                if cam not in have:
                    raise UserError(f"{path}: episode {name}: camera {cam}: not in the model (has: {', '.join(have)})")
            states = check_matrix(read_array(grp, "states", path, name), str(path), name, "states")
            acts = check_matrix(read_array(grp, "actions", path, name), str(path), name, "actions")
            check_lengths({"states": len(states), "actions": len(acts)}, str(path), name)
            actions[name] = acts
            demos[name] = (states, xml)
        check_env_info(path, env_info, (names[0], actions[names[0]].shape[1]))
        attrs = {k: (v.decode() if isinstance(v, bytes) else str(v)) for k, v in f["data"].attrs.items()
                 if k in ("env", "repository_version", "date", "time")}
    cameras = tuple(options.cameras or [DEFAULT_CAMERA])
    size = tuple(options.image_size or DEFAULT_IMAGE_SIZE)
    info_json = json.dumps(env_info, sort_keys=True)
    jobs = [RenderJob(str(path), n, info_json, cameras, size, options.fast_render) for n in names]
    total = sum(len(a) for a in actions.values())
    workers = options.workers or auto_workers(total)
    results = _render_all(jobs, min(workers, len(jobs)))
    first = next(results)
    control_freq = env_info.get("control_freq", DEFAULT_FPS)
    robots = env_info.get("robots")
    meta = {"format": "robosuite", "source_file": str(path), "env_info": env_info, "attrs": attrs,
            "cameras": list(cameras), "image_size": list(size), "fast_render": options.fast_render,
            "demos": names, "state_keys": first["names"]}
    return SourceData(
        format="robosuite", fps=options.fps or float(control_freq), state_names=first["names"],
        action_names=vector_names("action", actions[names[0]].shape[1]), cameras=list(cameras),
        task=options.task or str(env_info["env_name"]), episodes=_episodes(jobs, actions, demos, first, results),
        meta=meta, robot_type=str(robots[0] if isinstance(robots, list) else robots) if robots else None,
    )


def auto_workers(frames: int) -> int:
    """Pool size for ``frames`` to render: a spawned worker costs seconds to start (robosuite import,
    env build), so each one gets at least ``FRAMES_PER_WORKER`` frames; at most one per core."""
    return max(1, min(os.cpu_count() or 1, frames // FRAMES_PER_WORKER))


def _render_all(jobs: list[RenderJob], workers: int) -> Iterator[dict[str, Any]]:
    """Render results in job order: in this process for one worker, else in a spawned pool."""
    if workers <= 1:
        for job in jobs:
            yield render_episode(job)
        return
    pool = spawn_pool(workers)
    try:
        futures = [pool.submit(render_episode, job) for job in jobs]
        for future in futures:
            yield future.result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _episode(job: RenderJob, result: dict[str, Any], actions: dict[str, np.ndarray],
             demos: dict[str, tuple[np.ndarray, str]]) -> Episode:
    states, xml = demos[job.demo]
    meta = {"episode": job.demo, "source_file": job.path, "initial_sim_state": states[0].tolist(),
            "model_file": model_path(job.demo)}
    return Episode(result["states"], actions[job.demo], result["frames"], "", meta,
                   extras={SIM_STATE_KEY: states}, files={model_path(job.demo): xml})


def _episodes(jobs: list[RenderJob], actions: dict[str, np.ndarray], demos: dict[str, tuple[np.ndarray, str]],
              first: dict[str, Any], results: Iterator[dict[str, Any]]) -> Iterator[Episode]:
    yield _episode(jobs[0], first, actions, demos)
    for job, result in zip(jobs[1:], results, strict=True):
        yield _episode(job, result, actions, demos)
