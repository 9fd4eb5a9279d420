"""Writing demonstrations as a LeRobot v3.0 dataset (the format of :mod:`gcl.datasets.schema`)
through lerobot's own ``LeRobotDataset.create/add_frame/save_episode/finalize`` (vcodec h264, pyav),
each episode checked against the schema of the first."""

from __future__ import annotations

import shutil
import time
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from gcl.datasets.schema import (ACTION_KEY, IMAGE_PREFIX, RESERVED_KEYS, SOURCE_META, STATE_KEY, Episode,
                                 image_key, split_ranges)
from gcl.datasets.validation import check_finite, check_images, check_lengths, check_matrix
from gcl.errors import UserError
from gcl.files import write_json
from gcl.video import reproducible_h264


def _features(state_names: list[str], action_names: list[str], cameras: dict[str, tuple[int, int]],
              extras: dict[str, tuple[str, int]] | None = None) -> dict:
    feats: dict[str, dict] = {
        STATE_KEY: {"dtype": "float32", "shape": (len(state_names),), "names": list(state_names)},
        ACTION_KEY: {"dtype": "float32", "shape": (len(action_names),), "names": list(action_names)},
    }
    for cam, (h, w) in cameras.items():
        feats[image_key(cam)] = {"dtype": "video", "shape": (h, w, 3), "names": ["height", "width", "channels"]}
    for key, (dtype, width) in (extras or {}).items():
        names = None if width == 1 else [f"{key.rsplit('.', 1)[-1]}_{i}" for i in range(width)]
        feats[key] = {"dtype": dtype, "shape": (width,), "names": names}
    return feats


_EXTRA_KINDS = "fiub"  # float, signed/unsigned int, bool: what lerobot's parquet columns hold


def _extra_schema(ep: Episode, source: str, name: Any, cameras: list[str]) -> dict[str, tuple[str, int]]:
    """(dtype, width) of each extra feature of the first episode."""
    schema = {}
    taken = {STATE_KEY, ACTION_KEY, *(image_key(c) for c in cameras)} | RESERVED_KEYS
    for key, values in ep.extras.items():
        if key in taken or key.startswith(IMAGE_PREFIX):
            raise UserError(f"{source}: episode {name}: {key}: extra feature name is reserved")
        arr = np.asarray(values)
        if arr.dtype.kind not in _EXTRA_KINDS or arr.ndim not in (1, 2):
            raise UserError(f"{source}: episode {name}: {key}: expected a numeric (T,) or (T, d) array, "
                            f"got {arr.dtype} {arr.shape}")
        schema[key] = (arr.dtype.name, 1 if arr.ndim == 1 else int(arr.shape[1]))
    return schema


def _checked_extras(ep: Episode, source: str, name: Any, schema: dict[str, tuple[str, int]]) -> dict[str, np.ndarray]:
    """The episode's extras as (T, d) arrays of the schema's dtypes, or a UserError."""
    unknown = [k for k in ep.extras if k not in schema]
    if unknown:
        raise UserError(f"{source}: episode {name}: {unknown[0]}: extra feature not in the first episode")
    out = {}
    for key, (dtype, width) in schema.items():
        if key not in ep.extras:
            raise UserError(f"{source}: episode {name}: {key}: missing (the first episode has it)")
        arr = np.asarray(ep.extras[key])
        if arr.ndim == 1:
            arr = arr[:, None]
        if arr.ndim != 2 or arr.shape[1] != width or arr.dtype.kind not in _EXTRA_KINDS:
            raise UserError(f"{source}: episode {name}: {key}: shape {arr.shape} {arr.dtype}, expected (T, {width}) {dtype}")
        check_finite(arr, source, name, key)
        out[key] = np.ascontiguousarray(arr.astype(dtype, copy=False))
    return out


def _check_files(ep: Episode, source: str, name: Any, written: set[str]) -> None:
    for rel in ep.files:
        parts = Path(rel).parts
        if Path(rel).is_absolute() or ".." in parts or not parts or parts[0] != "meta" or rel == SOURCE_META:
            raise UserError(f"{source}: episode {name}: file {rel}: must be a path under meta/ inside the dataset")
        if len(parts) < 3 or not parts[1].startswith("gcl_"):
            raise UserError(f"{source}: episode {name}: file {rel}: must lie in a meta/gcl_* folder")
        if rel in written:
            raise UserError(f"{source}: episode {name}: file {rel}: written by an earlier episode already")


def _splits(episode_meta: list[dict[str, Any]]) -> dict[str, str] | None:
    """``splits`` for meta/info.json from the episodes' ``masks``, or None if no episode has any."""
    members: dict[str, list[int]] = {}
    for i, meta in enumerate(episode_meta):
        for mask in meta.get("masks") or []:
            members.setdefault(str(mask), []).append(i)
    return {k: split_ranges(v) for k, v in members.items()} or None


def _checked(ep: Episode, index: int, cameras: list[str], dims: tuple[int, int],
             sizes: dict[str, tuple[int, int]] | None = None,
             extras: dict[str, tuple[str, int]] | None = None) -> Episode:
    """Validate one episode against the dataset's schema (UserError naming file, episode, field)."""
    source = str(ep.meta.get("source_file", "<episodes>"))
    name = ep.meta.get("episode", index)
    states = check_matrix(ep.states, source, name, STATE_KEY)
    actions = check_matrix(ep.actions, source, name, ACTION_KEY)
    lengths = {STATE_KEY: len(states), ACTION_KEY: len(actions)}
    missing = [c for c in cameras if c not in ep.images]
    if missing:
        raise UserError(f"{source}: episode {name}: {image_key(missing[0])}: camera missing")
    images = {c: check_images(ep.images[c], source, name, image_key(c)) for c in cameras}
    for c, frames in images.items():
        if sizes is not None and tuple(frames.shape[1:3]) != tuple(sizes[c]):
            raise UserError(f"{source}: episode {name}: {image_key(c)}: frame size {frames.shape[1]}x"
                            f"{frames.shape[2]} differs from the first episode's {sizes[c][0]}x{sizes[c][1]}")
    lengths.update({image_key(c): len(v) for c, v in images.items()})
    extra = _checked_extras(ep, source, name, extras if extras is not None else _extra_schema(ep, source, name, cameras))
    lengths.update({k: len(v) for k, v in extra.items()})
    check_lengths(lengths, source, name)
    for key, arr, d in ((STATE_KEY, states, dims[0]), (ACTION_KEY, actions, dims[1])):
        if arr.shape[1] != d:
            raise UserError(f"{source}: episode {name}: {key}: width {arr.shape[1]}, expected {d}")
    return Episode(states, actions, images, ep.task, ep.meta, extra, dict(ep.files))


@dataclass(frozen=True)
class DatasetSpec:
    """What a written dataset declares besides its episodes: lerobot's ``repo_id``, the frame rate
    ``fps`` (lerobot stores it rounded; a non-integer rate is kept as ``fps_exact`` in
    meta/gcl_source.json), ``task_text`` for the episodes without one, the names of the state x_t
    and action u_t coordinates, the ``cameras``, the ``robot_type``, ``source_meta`` (the
    provenance of meta/gcl_source.json, read once the last episode is written: a source may add to
    it while it yields its episodes) and ``image_size``, each camera's frame size (default: the
    first episode's)."""

    repo_id: str
    fps: float
    task_text: str
    state_names: tuple[str, ...]
    action_names: tuple[str, ...]
    cameras: tuple[str, ...] = ()
    robot_type: str | None = None
    source_meta: dict[str, Any] | None = None
    image_size: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        for name in ("state_names", "action_names", "cameras"):
            object.__setattr__(self, name, tuple(getattr(self, name)))


@dataclass(frozen=True)
class _Schema:
    """What every episode is checked against: the first episode's frame sizes and extra features."""

    cameras: list[str]
    dims: tuple[int, int]
    sizes: dict[str, tuple[int, int]]
    extras: dict[str, tuple[str, int]]

    def checked(self, ep: Episode, index: int) -> Episode:
        return _checked(ep, index, self.cameras, self.dims, self.sizes, self.extras)


def _first_schema(first: Episode, spec: DatasetSpec) -> tuple[Episode, _Schema]:
    """The first episode, checked, and the schema it sets for the others."""
    cameras = list(spec.cameras)
    dims = (len(spec.state_names), len(spec.action_names))
    first = _checked(first, 0, cameras, dims)
    sizes = {c: tuple(spec.image_size or first.images[c].shape[1:3]) for c in cameras}
    source, name = str(first.meta.get("source_file", "<episodes>")), first.meta.get("episode", 0)
    extras = _extra_schema(first, source, name, cameras)
    schema = _Schema(cameras, dims, sizes, extras)
    return schema.checked(first, 0), schema


def write_dataset(root: Path | str, episodes: Iterable[Episode], spec: DatasetSpec, *,
                  streaming: bool = False) -> dict[str, Any]:
    """Write demonstrations as a LeRobot v3.0 dataset at ``root`` (created; must not exist).

    Episodes are consumed lazily (a generator may render while we encode). Per-episode ``meta``
    dicts and ``spec.source_meta`` go to ``meta/gcl_source.json``, each episode's ``files`` into
    the dataset, its ``extras`` become features and the episodes' ``masks`` the ``splits`` of
    ``meta/info.json`` (:mod:`gcl.datasets.schema`). ``root`` is written in place: a failure
    leaves what was written so far, so the caller stages it (the stage cache does;
    a direct caller wraps the call in :func:`gcl.files.staged_directory`).
    ``streaming`` feeds frames to lerobot's encoder threads instead of PNG files. The videos are
    bit-reproducible (libx264 without B-frames, see :mod:`gcl.video`). Returns a summary: episodes, frames,
    seconds, encode_seconds (time in ``save_episode``: encoding, parquet, stats) and
    add_frame_seconds (time in ``add_frame``, mostly writing PNG frames).
    """
    from datasets.utils.logging import disable_progress_bar
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = Path(root)
    if root.exists():
        raise UserError(f"{root}: output exists already")
    root.parent.mkdir(parents=True, exist_ok=True)
    disable_progress_bar()  # lerobot's per-episode "Map" bars; ours counts episodes
    start = time.perf_counter()
    iterator = iter(episodes)
    summary = {"episodes": 0, "frames": 0, "encode_seconds": 0.0, "add_frame_seconds": 0.0,
               "cameras": list(spec.cameras)}
    with reproducible_h264():
        first = next(iterator, None)
        if first is None:
            raise UserError(f"{root}: no episodes to write")
        first, schema = _first_schema(first, spec)
        ds = LeRobotDataset.create(
            repo_id=spec.repo_id, fps=int(round(spec.fps)),
            features=_features(spec.state_names, spec.action_names, schema.sizes, schema.extras),
            root=root, robot_type=spec.robot_type, use_videos=True, vcodec="h264", video_backend="pyav",
            streaming_encoding=streaming,
        )
        bar = tqdm(desc="write episodes", unit="ep", disable=None, leave=False)
        try:
            episode_meta = _write_episodes(ds, root, first, iterator, schema, spec.task_text, summary, bar)
        finally:
            bar.close()
            ds.finalize()
        shutil.rmtree(root / "images", ignore_errors=True)  # lerobot's per-frame PNG scratch space
        _write_meta(root, spec, episode_meta)
    summary["seconds"] = time.perf_counter() - start
    return summary


def _write_episodes(ds: Any, root: Path, first: Episode, rest: Iterator[Episode], schema: _Schema, task_text: str,
                    summary: dict[str, Any], bar: tqdm) -> list[dict[str, Any]]:
    """Check and write ``first`` and then every episode of ``rest``; their meta dicts, with length and task."""
    episode_meta: list[dict[str, Any]] = []
    written: set[str] = set()
    ep: Episode | None = first
    index = 0
    while ep is not None:
        if index:
            ep = schema.checked(ep, index)
        _check_files(ep, str(ep.meta.get("source_file", "<episodes>")), ep.meta.get("episode", index), written)
        task = ep.task or task_text
        _save_episode(ds, ep, task, schema.cameras, summary)
        for rel, text in ep.files.items():
            path = root / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text, encoding="utf-8")
            written.add(rel)
        episode_meta.append(dict(ep.meta, length=ep.length, task=task))
        summary["episodes"] += 1
        summary["frames"] += ep.length
        index += 1
        bar.update(1)
        ep = next(rest, None)
    return episode_meta


def _save_episode(ds: Any, ep: Episode, task: str, cameras: list[str], summary: dict[str, Any]) -> None:
    """Add the episode's frames to lerobot's buffer and save it (encode its videos, write its parquet)."""
    states32 = ep.states.astype(np.float32)
    actions32 = ep.actions.astype(np.float32)
    t0 = time.perf_counter()
    for t in range(ep.length):
        frame = {STATE_KEY: states32[t], ACTION_KEY: actions32[t], "task": task}
        for c in cameras:
            frame[image_key(c)] = ep.images[c][t]
        for key, values in ep.extras.items():
            frame[key] = values[t]
        ds.add_frame(frame)
    summary["add_frame_seconds"] += time.perf_counter() - t0
    t0 = time.perf_counter()
    _quiet_libav()
    with warnings.catch_warnings():  # lerobot's own handling of shape-(1,) and bool features
        warnings.filterwarnings("ignore", "Converting input from bool", RuntimeWarning)
        warnings.filterwarnings("ignore", "Conversion of an array with ndim > 0", DeprecationWarning)
        ds.save_episode(parallel_encoding=False)
    summary["encode_seconds"] += time.perf_counter() - t0


def _write_meta(root: Path, spec: DatasetSpec, episode_meta: list[dict[str, Any]]) -> None:
    """The episodes' ``splits`` into meta/info.json and the provenance into meta/gcl_source.json."""
    splits = _splits(episode_meta)
    if splits is not None:  # after finalize: lerobot rewrites "splits" as "0:N" on every save_episode
        from lerobot.datasets.utils import load_info, write_info

        info = load_info(root)
        info["splits"] = splits
        write_info(info, root)
    meta = dict(spec.source_meta or {})
    if abs(spec.fps - round(spec.fps)) > 1e-9:  # LeRobot stores an integer rate
        meta["fps_exact"] = spec.fps
    meta["episodes"] = episode_meta
    write_json(root / SOURCE_META, meta, sort_keys=False)


def _quiet_libav() -> None:
    """Keep libx264's per-file statistics off stderr (lerobot restores FFmpeg's verbose default)."""
    import av

    av.logging.set_level(av.logging.ERROR)
    av.logging.set_libav_level(av.logging.ERROR)
