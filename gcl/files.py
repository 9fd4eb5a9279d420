"""Crash-safe files and folders: every writer goes through a temporary name and an atomic rename,
so a kill at any moment leaves the old file (or none) or the new one, never a torn one."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import sys
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from gcl.errors import UserError


def log(message: str) -> None:
    """One progress line on stderr (stdout carries the results)."""
    print(message, file=sys.stderr, flush=True)


def jsonable(value: Any) -> Any:
    """``value`` as plain JSON types: paths as strings, numpy scalars and arrays as Python numbers and
    lists, tuples as lists, mappings and dataclass instances as dicts with string keys."""
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    return value


@contextmanager
def replacing(path: Path | str) -> Iterator[Path]:
    """Yield a hidden temporary path beside ``path`` to write; on success it replaces ``path``.

    On any exception the temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_json(path: Path | str, data: Any, *, sort_keys: bool = True) -> None:
    """Write ``jsonable(data)`` as indented JSON, fsynced, atomically."""
    with replacing(path) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        json.dump(jsonable(data), fh, indent=2, sort_keys=sort_keys)
        fh.write("\n")
        fh.flush()
        os.fsync(fh.fileno())


def read_json(path: Path | str) -> Any:
    """Read a JSON file; a missing or corrupt file is a one-line :class:`UserError` naming it."""
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except FileNotFoundError:
        raise UserError(f"{path}: no such file") from None
    except json.JSONDecodeError as exc:
        raise UserError(f"{path}: invalid JSON: {exc.msg} at line {exc.lineno}") from None
    except (OSError, ValueError) as exc:
        raise UserError(f"{path}: unreadable JSON ({exc})") from None


def write_arrays(path: Path | str, arrays: Mapping[str, np.ndarray]) -> None:
    """Write named numpy arrays as one safetensors file (never a pickle), fsynced, atomically."""
    from safetensors.numpy import save_file

    with replacing(path) as tmp:
        save_file({k: np.ascontiguousarray(v) for k, v in arrays.items()}, str(tmp))
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())


def read_arrays(path: Path | str) -> dict[str, np.ndarray]:
    """Read a safetensors file into numpy arrays; a missing or corrupt file is a :class:`UserError`."""
    from safetensors.numpy import load_file

    try:
        return dict(load_file(str(path)))
    except FileNotFoundError:
        raise UserError(f"{path}: no such file") from None
    except Exception as exc:  # safetensors raises its own error types on a bad header
        raise UserError(f"{path}: unreadable safetensors ({exc})") from None


def fsync_dir(path: Path | str) -> None:
    """Make the renames inside folder ``path`` durable."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextmanager
def staged_directory(root: Path | str, *, in_place: bool = False) -> Iterator[Path]:
    """Yield a not-yet-existing folder to create and fill; it becomes ``root`` complete or not at all.

    The folder is built in a hidden temporary sibling and renamed to ``root`` on success. With
    ``in_place`` the caller already builds in a folder of its own that it renames afterwards (the
    stage cache's partial directory), so ``root`` itself is yielded. On any exception what was
    written is removed and ``root`` does not exist.
    """
    root = Path(root)
    if root.exists():
        raise UserError(f"{root}: output exists already")
    root.parent.mkdir(parents=True, exist_ok=True)
    if in_place:
        try:
            yield root
        except BaseException:
            shutil.rmtree(root, ignore_errors=True)
            raise
        return
    area = Path(tempfile.mkdtemp(prefix=f".{root.name}.partial-", dir=root.parent))
    try:
        target = area / root.name
        yield target
        if not target.is_dir():
            raise RuntimeError(f"staging for {root} produced no directory")
        target.rename(root)
    finally:
        shutil.rmtree(area, ignore_errors=True)
