"""Checks on demonstrations before they are written (bad input -> one-line :class:`UserError`)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from gcl.errors import UserError


def where(source: str, episode: str | int | None, field: str) -> str:
    """The ``file: episode E: field`` prefix every bad-input message starts with."""
    parts = [str(source)]
    if episode is not None:
        parts.append(f"episode {episode}")
    parts.append(field)
    return ": ".join(parts)


def check_finite(values: np.ndarray, source: str, episode: str | int | None, field: str) -> None:
    """Raise if ``values`` holds NaN or inf (the IOC objective, Eq. 1, is undefined on them)."""
    arr = np.asarray(values)
    if arr.dtype.kind in "fc" and not np.all(np.isfinite(arr)):
        bad = "NaN" if np.isnan(arr).any() else "inf"
        step = int(np.argwhere(~np.isfinite(arr))[0][0])
        raise UserError(f"{where(source, episode, field)}: contains {bad} (first at step {step})")


def check_matrix(values: np.ndarray, source: str, episode: str | int | None, field: str) -> np.ndarray:
    """Return ``values`` as a finite float64 (T, d) array; 1-D input becomes (T, 1)."""
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise UserError(f"{where(source, episode, field)}: not numeric ({exc})") from None
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise UserError(f"{where(source, episode, field)}: expected a (T, d) array, got shape {arr.shape}")
    check_finite(arr, source, episode, field)
    return arr


def check_lengths(lengths: dict[str, int], source: str, episode: str | int | None) -> int:
    """Raise unless every per-step field of an episode has the same length T; return T."""
    distinct = set(lengths.values())
    if len(distinct) > 1:
        ref = next(iter(lengths))
        for name, n in lengths.items():
            if n != lengths[ref]:
                raise UserError(
                    f"{where(source, episode, name)}: length {n} differs from {ref} length {lengths[ref]}"
                )
    if not distinct or 0 in distinct:
        raise UserError(f"{where(source, episode, 'length')}: episode is empty")
    return distinct.pop()


def check_images(frames: np.ndarray, source: str, episode: str | int | None, field: str) -> np.ndarray:
    """Return ``frames`` as uint8 (T, H, W, 3) with even H and W (h264 yuv420p needs them)."""
    arr = np.asarray(frames)
    if arr.ndim != 4 or arr.shape[-1] != 3:
        raise UserError(f"{where(source, episode, field)}: expected (T, H, W, 3) RGB frames, got shape {arr.shape}")
    if arr.dtype != np.uint8:
        raise UserError(f"{where(source, episode, field)}: expected uint8 frames, got {arr.dtype}")
    if arr.shape[1] % 2 or arr.shape[2] % 2:
        raise UserError(
            f"{where(source, episode, field)}: frame size {arr.shape[1]}x{arr.shape[2]} must be even for h264"
        )
    return arr


# -- robomimic files: checked once, before any demo is read in full or written -----------------
ROBOSUITE_ENV_TYPE = 1  # robomimic's EnvType.ROBOSUITE_TYPE (2: gym, 3: iGibson), env_args["type"]
PER_STEP = ("actions", "states", "rewards", "dones")  # a demo's per-step datasets besides obs/*


def check_robomimic_file(f: Any, path: Path, names: list[str], env_args: Any) -> None:
    """Refuse a robomimic file whose metadata or low-dimensional data cannot make a task, in one
    line naming the file, the demo and the field: per demo its lengths (every per-step dataset and
    ``num_samples``), action width, finite actions and states, and ``model_file`` parsing as MJCF;
    for a robosuite env its ``env_args`` (a known env name, a controller config robosuite 1.5
    takes or :func:`gcl.robosuite_compat.convert_env_kwargs` converts) and the built env's action
    dimension against the demos'. Images are checked as they stream (:func:`check_images`)."""
    env = _robosuite_env(path, env_args)
    with env_dimension(path, "data: env_args", env) as dimension:  # robosuite works while the demos are read
        width = None
        for name in names:
            width = _check_demo(f["data"][name], path, name, width)
        if env is not None and width is not None:
            check_action_width(path, "data: env_args", env, width, dimension())


def _check_demo(grp: Any, path: Path, name: str, width: tuple[str, int] | None) -> tuple[str, int]:
    """One demo's lengths, finite actions and states, ``model_file``, and its action width against
    ``width`` (the first demo's); returns the width to hold the next demos to."""
    steps = check_demo_steps(grp, path, name)
    actions = grp["actions"]
    cols = actions.shape[1] if actions.ndim == 2 else 1
    if width is not None and cols != width[1]:
        raise UserError(f"{where(path, name, 'actions')}: {cols} columns, {width[0]} has {width[1]}")
    for key in ("actions", "states"):
        if key in grp:
            check_finite(_read(grp, key, path, name), str(path), name, key)
    if "num_samples" in grp.attrs and int(grp.attrs["num_samples"]) != steps:
        raise UserError(f"{where(path, name, 'num_samples')}: {int(grp.attrs['num_samples'])}, "
                        f"the demo has {steps} steps")
    if "model_file" in grp.attrs:
        check_mjcf(grp.attrs["model_file"], path, name)
    return width or (name, cols)


_DIMENSIONS: dict[str, int] = {}  # an env description's action dimension, found once per process


@contextmanager
def env_dimension(path: Path, field: str, env: tuple[str, dict[str, Any], Any] | None) -> Iterator[Callable[[], int]]:
    """Have robosuite check the file's env description ``env`` (name, constructor arguments,
    recording version) and build the env in a worker process
    (:func:`gcl.robosuite_compat.describe_env`), so neither weighs on this process's memory; yields
    the call that waits for the env's action dimension (a UserError naming ``field`` if robosuite
    refuses the description)."""
    import json

    key = json.dumps([field, env], sort_keys=True, default=str)
    worker = None
    if env is not None and key not in _DIMENSIONS:
        from gcl import robosuite_compat as compat
        from gcl.processes import WorkerProcess

        worker = WorkerProcess()
        worker.send(compat.describe_env, *env, f"{path}: {field}")

    def dimension() -> int:
        if key not in _DIMENSIONS:
            assert worker is not None, "no env description to build"
            _DIMENSIONS[key] = int(worker.receive())
        return _DIMENSIONS[key]

    try:
        yield dimension
    finally:
        if worker is not None:
            worker.close(wait=key in _DIMENSIONS)


def check_action_width(path: Path, field: str, env: tuple[str, dict[str, Any], Any], width: tuple[str, int],
                       expected: int) -> None:
    """The demos' action width (``width``: a demo and its column count) against the ``expected``
    action dimension of the env built from the file's description."""
    if width[1] != expected:
        what = field.rsplit(": ", 1)[-1]
        raise UserError(f"{where(path, width[0], 'actions')}: {width[1]} columns, but the {env[0]} env "
                        f"built from {what} takes {expected} actions")


def check_env_info(path: Path, env_info: dict[str, Any], width: tuple[str, int]) -> None:
    """A robosuite native file's ``env_info``: a known env name, a controller config robosuite 1.5
    takes or converts, and the demos' action width against the built env's."""
    env = (str(env_info["env_name"]), {k: v for k, v in env_info.items() if k not in ("env_name", "type")}, None)
    with env_dimension(path, "data: env_info", env) as dimension:
        check_action_width(path, "data: env_info", env, width, dimension())


def _robosuite_env(path: Path, env_args: Any) -> tuple[str, dict[str, Any], Any] | None:
    """(env name, constructor arguments, recording version) of a robosuite ``env_args``; None for
    another kind of env or a file that names none (ingest keeps such a file for learners without a
    simulator)."""
    if env_args is None:
        return None
    if not isinstance(env_args, dict):
        raise UserError(f"{path}: data: env_args: expected a JSON object, got {type(env_args).__name__}")
    if env_args.get("type", ROBOSUITE_ENV_TYPE) != ROBOSUITE_ENV_TYPE or "env_name" not in env_args:
        return None
    name, kwargs = env_args["env_name"], env_args.get("env_kwargs", {})
    if not isinstance(name, str):
        raise UserError(f"{path}: data: env_args.env_name: expected a string, got {name!r}")
    if not isinstance(kwargs, dict):
        raise UserError(f"{path}: data: env_args.env_kwargs: expected a JSON object, got {type(kwargs).__name__}")
    return name, kwargs, env_args.get("env_version")


def check_demo_steps(grp: Any, path: Path, name: str) -> int:
    """A demo's step count T: every per-step dataset (``actions``, ``states``, ``rewards``, ``dones``,
    ``obs/*``) has T rows, read from the file's shapes alone."""
    if "actions" not in grp:
        raise UserError(f"{where(path, name, 'actions')}: dataset missing")
    lengths = {k: _rows(grp[k]) for k in PER_STEP if k in grp}
    if "obs" in grp:
        lengths.update({f"obs/{k}": _rows(ds) for k, ds in grp["obs"].items() if hasattr(ds, "shape")})
    return check_lengths(lengths, str(path), name)


def _rows(ds: Any) -> int:
    return int(ds.shape[0]) if ds.shape else 0


def _read(grp: Any, key: str, path: Path, name: str) -> np.ndarray:
    try:
        return grp[key][()]
    except (OSError, KeyError, ValueError) as exc:
        raise UserError(f"{where(path, name, key)}: unreadable ({str(exc).splitlines()[0]})") from None


def check_mjcf(xml: Any, path: Path, name: str) -> None:
    """A demo's ``model_file`` must be an MJCF document (a ``<mujoco>`` root with a worldbody)."""
    import xml.etree.ElementTree as ET

    text = xml.decode() if isinstance(xml, bytes) else str(xml)
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise UserError(f"{where(path, name, 'model_file')}: not MJCF: XML does not parse ({exc})") from None
    if root.tag != "mujoco" or root.find("worldbody") is None:
        raise UserError(f"{where(path, name, 'model_file')}: not MJCF: root <{root.tag}>"
                        f"{'' if root.tag != 'mujoco' else ' has no <worldbody>'} (expected <mujoco>)")
