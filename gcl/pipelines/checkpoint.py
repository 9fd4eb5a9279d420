"""Crash-safe files for the GCL loop: arrays in safetensors, the rest in JSON, written then renamed.

A checkpoint is a directory ``ckpt-NNNN`` (NNNN = iterations completed) holding ``arrays.safetensors``
and ``state.json``. It is built in a hidden ``.ckpt-NNNN.tmp`` sibling and renamed into place, so a
kill at any moment leaves either the previous checkpoint or the new one, never a torn one.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path
from typing import Any

import numpy as np
from safetensors.numpy import load_file, save_file

from gcl.errors import UserError

ARRAYS = "arrays.safetensors"
STATE = "state.json"
_CKPT = re.compile(r"^ckpt-(\d{4,})$")


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as JSON to ``path`` through a temporary file and an atomic rename."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(obj, fh, indent=1, sort_keys=True)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def read_json(path: Path) -> Any:
    """Read a JSON file, turning a missing or corrupt file into one-line :class:`UserError`."""
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except FileNotFoundError:
        raise UserError(f"{path}: no such file") from None
    except (OSError, ValueError) as exc:
        raise UserError(f"{path}: unreadable JSON ({exc})") from None


def write_arrays(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write named arrays to a safetensors file through a temporary file and an atomic rename."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    save_file({k: np.ascontiguousarray(v) for k, v in arrays.items()}, str(tmp))
    os.replace(tmp, path)


def read_arrays(path: Path) -> dict[str, np.ndarray]:
    """Read a safetensors file (never a pickle) into numpy arrays."""
    try:
        return dict(load_file(str(path)))
    except FileNotFoundError:
        raise UserError(f"{path}: no such file") from None
    except Exception as exc:  # safetensors raises its own error types on a bad header
        raise UserError(f"{path}: unreadable safetensors ({exc})") from None


def save_checkpoint(work_dir: Path, iteration: int, arrays: dict[str, np.ndarray],
                    state: dict[str, Any]) -> Path:
    """Write checkpoint ``ckpt-{iteration}`` atomically and delete the older ones."""
    work_dir = Path(work_dir)
    final = work_dir / f"ckpt-{iteration:04d}"
    tmp = work_dir / f".ckpt-{iteration:04d}.tmp"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    save_file({k: np.ascontiguousarray(v) for k, v in arrays.items()}, str(tmp / ARRAYS))
    with open(tmp / STATE, "w", encoding="utf-8") as fh:
        json.dump(state, fh, sort_keys=True)
        fh.flush()
        os.fsync(fh.fileno())
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    _fsync_dir(work_dir)
    for old, n in _checkpoints(work_dir):
        if n < iteration:
            shutil.rmtree(old, ignore_errors=True)
    return final


def _checkpoints(work_dir: Path) -> list[tuple[Path, int]]:
    found = []
    for p in Path(work_dir).iterdir() if Path(work_dir).is_dir() else []:
        m = _CKPT.match(p.name)
        if m and p.is_dir():
            found.append((p, int(m.group(1))))
    return sorted(found, key=lambda item: item[1])


def load_latest_checkpoint(work_dir: Path) -> tuple[int, dict[str, np.ndarray], dict[str, Any]] | None:
    """(iterations completed, arrays, state) of the newest complete checkpoint, or None."""
    found = _checkpoints(work_dir)
    if not found:
        return None
    path, iteration = found[-1]
    return iteration, read_arrays(path / ARRAYS), read_json(path / STATE)


def remove_checkpoints(work_dir: Path) -> None:
    """Delete every checkpoint once the run's final artifacts are written."""
    for path, _ in _checkpoints(work_dir):
        shutil.rmtree(path, ignore_errors=True)


def prefixed(prefix: str, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Namespace a dict of arrays as ``prefix/name`` for one flat safetensors file."""
    return {f"{prefix}/{k}": v for k, v in arrays.items()}


def unprefixed(prefix: str, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Inverse of :func:`prefixed`: the arrays under ``prefix/``, with the prefix removed."""
    head = prefix + "/"
    return {k[len(head):]: v for k, v in arrays.items() if k.startswith(head)}
