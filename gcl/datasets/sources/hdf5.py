"""Shared HDF5 access for the robosuite and robomimic schemas (never unpickles anything)."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from gcl.errors import UserError

_DEMO = re.compile(r"^demo_?(\d+)$")


def open_hdf5(path: Path) -> h5py.File:
    """Open ``path`` read-only; a missing, foreign or truncated file is a one-line UserError."""
    if not path.is_file():
        raise UserError(f"{path}: input: no such file")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise UserError(f"{path}: input: not a readable HDF5 file ({str(exc).splitlines()[0]})") from None
    if "data" not in f or not isinstance(f["data"], h5py.Group):
        f.close()
        raise UserError(f"{path}: data: group missing (not a robosuite/robomimic demo file)")
    return f


def demo_names(f: h5py.File, path: Path) -> list[str]:
    """The ``data/demo_N`` groups in numeric order."""
    names = [k for k in f["data"].keys() if _DEMO.match(k)]
    if not names:
        raise UserError(f"{path}: data: no demo_N groups")
    return sorted(names, key=lambda k: int(_DEMO.match(k).group(1)))


def read_array(group: h5py.Group, key: str, path: Path, episode: str) -> np.ndarray:
    """Read dataset ``key`` of an episode; missing or unreadable (truncated) data is a UserError."""
    if key not in group:
        raise UserError(f"{path}: episode {episode}: {key}: dataset missing")
    try:
        return group[key][()]
    except (OSError, KeyError, ValueError) as exc:
        raise UserError(f"{path}: episode {episode}: {key}: unreadable ({str(exc).splitlines()[0]})") from None


def json_attr(obj: h5py.HLObject, key: str, path: Path, where: str) -> Any:
    """Parse a JSON string attribute (``env_info``, ``env_args``); absent → None."""
    if key not in obj.attrs:
        return None
    raw = obj.attrs[key]
    raw = raw.decode() if isinstance(raw, bytes) else str(raw)
    try:
        return json.loads(raw)
    except json.JSONDecodeError as exc:
        raise UserError(f"{path}: {where}: {key}: not valid JSON ({exc.msg})") from None


def hdf5_flavour(path: Path) -> str:
    """``robosuite`` (native collection: env_info + model_file, no obs) or ``robomimic``."""
    f = open_hdf5(path)
    try:
        data = f["data"]
        if "env_args" in data.attrs:
            return "robomimic"
        names = demo_names(f, path)
        first = data[names[0]]
        if "obs" in first:
            return "robomimic"
        if "env_info" in data.attrs or "model_file" in first.attrs:
            return "robosuite"
        raise UserError(f"{path}: data: neither robomimic (env_args/obs) nor robosuite (env_info/model_file) schema")
    finally:
        f.close()
