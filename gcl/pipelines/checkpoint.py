"""Checkpoints of the GCL loop: arrays in safetensors, the rest in JSON (files from :mod:`gcl.files`).

A checkpoint is a directory ``ckpt-NNNN`` (NNNN = iterations completed) holding ``arrays.safetensors``
and ``state.json``. It is built in a hidden ``.ckpt-NNNN.tmp`` sibling and renamed into place, so a
kill at any moment leaves either the previous checkpoint or the new one, never a torn one.
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from gcl.files import fsync_dir, read_arrays, read_json, write_arrays, write_json

ARRAYS = "arrays.safetensors"
STATE = "state.json"
_CKPT = re.compile(r"^ckpt-(\d{4,})$")


def save_checkpoint(work_dir: Path, iteration: int, arrays: dict[str, np.ndarray],
                    state: dict[str, Any]) -> Path:
    """Write checkpoint ``ckpt-{iteration}`` atomically and delete the older ones."""
    work_dir = Path(work_dir)
    final = work_dir / f"ckpt-{iteration:04d}"
    tmp = work_dir / f".ckpt-{iteration:04d}.tmp"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    write_arrays(tmp / ARRAYS, arrays)
    write_json(tmp / STATE, state)
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    fsync_dir(work_dir)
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
