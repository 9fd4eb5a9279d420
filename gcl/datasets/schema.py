"""The LeRobot v3.0 dataset layout, the one exchange format of the pipeline (docs/design.md §1): its
feature keys and file names, and the :class:`Episode` that :mod:`gcl.datasets.writer` writes and
:mod:`gcl.datasets.reader` loads back. A demonstration is a trajectory
τ = {x_1, u_1, …, x_T, u_T} (paper §3): ``Episode.states`` are the x_t, ``actions`` the u_t.

Beyond those, an episode may carry:

- ``extras``: more per-frame LeRobot features, feature key → (T,) or (T, d) array, written with
  the array's dtype (float32, float64, bool, int…; shape (1,) for (T,)) and read back by
  :func:`~gcl.datasets.reader.load_dataset` as (T, d) arrays of the stored dtype. The robomimic reader writes
  ``next.reward`` (float32), ``next.done`` (bool) and ``observation.sim_state`` (float64, the
  flattened MuJoCo state [time, qpos, qvel]). The schema comes from the first episode; every
  later one must have the same keys and widths.
- ``files``: text files to keep inside the dataset, path relative to the dataset root →
  content (the readers save each demo's MuJoCo model XML as ``meta/gcl_models/<episode>.xml``
  and put that path in the episode's ``meta["model_file"]``).
- ``meta["masks"]``: the named subsets (robomimic's ``mask/*``) the episode belongs to. When any
  episode has one, ``meta/info.json`` ``splits`` lists each non-empty subset as comma-separated
  ``start:stop`` ranges of episode indices (stop exclusive; lerobot's own ``"0:N"`` form when
  contiguous, e.g. ``{"train": "0:3,5:8", "valid": "3:5"}``); without masks lerobot's default
  ``{"train": "0:N"}`` stays. lerobot 0.4.4 stores ``splits`` but never parses it; the
  per-episode ``masks`` lists in ``meta/gcl_source.json`` are the machine-readable truth.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

STATE_KEY = "observation.state"
ACTION_KEY = "action"
IMAGE_PREFIX = "observation.images."
SOURCE_META = "meta/gcl_source.json"
INFO_PATH = "meta/info.json"
TASKS_PATH = "meta/tasks.parquet"
EPISODES_DIR = "meta/episodes"
MODELS_DIR = "meta/gcl_models"
REWARD_KEY = "next.reward"
DONE_KEY = "next.done"
SIM_STATE_KEY = "observation.sim_state"
# lerobot's own per-frame columns (lerobot.datasets.utils.DEFAULT_FEATURES) and the frame's task
RESERVED_KEYS = frozenset({"timestamp", "frame_index", "episode_index", "index", "task_index", "task"})


@dataclass
class Episode:
    """One demonstration τ: states x_t (T, dS), actions u_t (T, dU), camera frames, task text;
    ``extras`` more per-frame features (key → (T,) or (T, d)), ``files`` text files kept in the
    dataset (relative path → content); see the module docstring."""

    states: np.ndarray
    actions: np.ndarray
    images: dict[str, np.ndarray] = field(default_factory=dict)
    task: str = ""
    meta: dict[str, Any] = field(default_factory=dict)
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    files: dict[str, str] = field(default_factory=dict)

    @property
    def length(self) -> int:
        """Number of time steps T."""
        return int(len(self.actions))


def image_key(camera: str) -> str:
    """LeRobot feature key of a camera."""
    return IMAGE_PREFIX + camera


def model_path(episode: str | int) -> str:
    """Where a demo's MuJoCo model XML is kept, relative to the dataset root."""
    safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in str(episode))
    return f"{MODELS_DIR}/{safe}.xml"


def split_ranges(indices: Iterable[int]) -> str:
    """Episode indices as lerobot's ``start:stop`` ranges (stop exclusive), comma-separated:
    [0, 1, 2, 5, 6] → ``"0:3,5:7"``."""
    out: list[str] = []
    run: list[int] = []
    for i in sorted(set(int(i) for i in indices)):
        if run and i == run[1]:
            run[1] = i + 1
        else:
            if run:
                out.append(f"{run[0]}:{run[1]}")
            run = [i, i + 1]
    if run:
        out.append(f"{run[0]}:{run[1]}")
    return ",".join(out)


def parse_split(text: str) -> list[int]:
    """Inverse of :func:`split_ranges`: ``"0:3,5:7"`` → [0, 1, 2, 5, 6]."""
    out: list[int] = []
    for part in filter(None, (p.strip() for p in str(text).split(","))):
        start, _, stop = part.partition(":")
        out += range(int(start), int(stop)) if stop else [int(start)]
    return out
