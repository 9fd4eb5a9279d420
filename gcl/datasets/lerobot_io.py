"""LeRobot v3.0 datasets: the one exchange format of the pipeline (docs/design.md §1).

Writing goes through lerobot's own ``LeRobotDataset.create/add_frame/save_episode/finalize``
(vcodec h264, pyav); reading uses pyarrow on the parquet files and decodes each
video file once with PyAV, splitting it into episodes by the ``from/to_timestamp``
that lerobot recorded in ``meta/episodes``. A demonstration is a trajectory
τ = {x_1, u_1, …, x_T, u_T} (paper §3): ``Episode.states`` are the x_t, ``actions`` the u_t.

Beyond those, an episode may carry:

- ``extras``: more per-frame LeRobot features, feature key → (T,) or (T, d) array, written with
  the array's dtype (float32, float64, bool, int…; shape (1,) for (T,)) and read back by
  :func:`load_dataset` as (T, d) arrays of the stored dtype. The robomimic reader writes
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

import json
import shutil
import time
import warnings
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm import tqdm

from gcl.datasets.validation import check_finite, check_images, check_lengths, check_matrix
from gcl.errors import UserError
from gcl.files import staged_directory, write_json
from gcl.video import reproducible_h264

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


def write_dataset(
    root: Path | str,
    episodes: Iterable[Episode],
    fps: float,
    task_text: str,
    repo_id: str,
    state_names: list[str],
    action_names: list[str],
    cameras: list[str],
    source_meta: dict[str, Any] | None = None,
    robot_type: str | None = None,
    image_size: tuple[int, int] | None = None,
    streaming: bool = False,
    in_place: bool = False,
) -> dict[str, Any]:
    """Write demonstrations as a LeRobot v3.0 dataset at ``root`` (created; must not exist).

    Episodes are consumed lazily (a generator may render while we encode). The frame size of
    each camera is taken from the first episode unless ``image_size`` is given. Per-episode
    ``meta`` dicts and ``source_meta`` go to ``meta/gcl_source.json``, each episode's ``files``
    into the dataset, its ``extras`` become features and the episodes' ``masks`` the ``splits``
    of ``meta/info.json`` (module docstring). Written through
    ``staged_directory`` (``in_place`` as there), so a failure leaves nothing at ``root``.
    ``streaming`` feeds frames to lerobot's encoder threads instead of PNG files. The videos are
    bit-reproducible (libx264 without B-frames, see :mod:`gcl.video`). Returns a summary: episodes, frames,
    seconds, encode_seconds (time in ``save_episode``: encoding, parquet, stats) and
    add_frame_seconds (time in ``add_frame``, mostly writing PNG frames).
    """
    from datasets.utils.logging import disable_progress_bar
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    disable_progress_bar()  # lerobot's per-episode "Map" bars; ours counts episodes
    start = time.perf_counter()
    cameras = list(cameras)
    dims = (len(state_names), len(action_names))
    iterator = iter(episodes)
    summary = {"episodes": 0, "frames": 0, "encode_seconds": 0.0, "add_frame_seconds": 0.0, "cameras": cameras}
    with staged_directory(root, in_place=in_place) as target, reproducible_h264():
        first = next(iterator, None)
        if first is None:
            raise UserError(f"{root}: no episodes to write")
        first = _checked(first, 0, cameras, dims)
        sizes = {c: tuple(image_size or first.images[c].shape[1:3]) for c in cameras}
        schema = _extra_schema(first, str(first.meta.get("source_file", "<episodes>")), first.meta.get("episode", 0), cameras)
        first = _checked(first, 0, cameras, dims, sizes, schema)
        ds = LeRobotDataset.create(
            repo_id=repo_id, fps=int(round(fps)), features=_features(state_names, action_names, sizes, schema),
            root=target, robot_type=robot_type, use_videos=True, vcodec="h264", video_backend="pyav",
            streaming_encoding=streaming,
        )
        episode_meta: list[dict[str, Any]] = []
        written: set[str] = set()
        bar = tqdm(desc="write episodes", unit="ep", disable=None, leave=False)
        ep: Episode | None = first
        index = 0
        try:
            while ep is not None:
                if index:
                    ep = _checked(ep, index, cameras, dims, sizes, schema)
                _check_files(ep, str(ep.meta.get("source_file", "<episodes>")), ep.meta.get("episode", index), written)
                states32 = ep.states.astype(np.float32)
                actions32 = ep.actions.astype(np.float32)
                task = ep.task or task_text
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
                for rel, text in ep.files.items():
                    path = target / rel
                    path.parent.mkdir(parents=True, exist_ok=True)
                    path.write_text(text, encoding="utf-8")
                    written.add(rel)
                episode_meta.append(dict(ep.meta, length=ep.length, task=task))
                summary["episodes"] += 1
                summary["frames"] += ep.length
                index += 1
                bar.update(1)
                ep = next(iterator, None)
        finally:
            bar.close()
            ds.finalize()
        shutil.rmtree(target / "images", ignore_errors=True)  # lerobot's per-frame PNG scratch space
        splits = _splits(episode_meta)
        if splits is not None:  # after finalize: lerobot rewrites "splits" as "0:N" on every save_episode
            from lerobot.datasets.utils import load_info, write_info

            info = load_info(target)
            info["splits"] = splits
            write_info(info, target)
        meta = dict(source_meta or {})
        if abs(fps - round(fps)) > 1e-9:  # LeRobot stores an integer rate
            meta["fps_exact"] = fps
        meta["episodes"] = episode_meta
        write_json(target / SOURCE_META, meta, sort_keys=False)
    summary["seconds"] = time.perf_counter() - start
    return summary


META_PATH_FIELDS = ("data_path", "video_path")  # meta/info.json path templates, relative to the root


def inside_relative(rel: str) -> bool:
    """Whether ``rel`` is a relative path that cannot leave the folder it is joined to."""
    if not isinstance(rel, str) or not rel or "\0" in rel or "\\" in rel:
        return False
    parts = rel.split("/")
    return not rel.startswith("/") and ".." not in parts


def read_info(root: Path) -> dict[str, Any]:
    """``meta/info.json`` of a LeRobot dataset folder, its paths checked to stay inside it."""
    info_path = Path(root) / INFO_PATH
    if not info_path.is_file():
        raise UserError(f"{root}: {INFO_PATH}: file missing (every LeRobot dataset has it)")
    try:
        info = json.loads(info_path.read_text())
    except json.JSONDecodeError as exc:
        raise UserError(f"{info_path}: not valid JSON ({exc.msg})") from None
    if not isinstance(info, dict):
        raise UserError(f"{info_path}: not a JSON object")
    check_meta_paths(Path(root), info)
    return info


def _reason(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def read_parquet(path: Path, columns: list[str] | None = None, **kwargs: Any) -> pa.Table:
    """A parquet file of the dataset, or one line naming it when it cannot be read."""
    try:
        return pq.read_table(path, columns=columns, **kwargs)
    except (pa.ArrowException, OSError) as exc:
        raise UserError(f"{path}: not a readable parquet file ({_reason(exc)})") from None


def read_layout(root: Path, info: dict[str, Any]) -> list[dict[str, Any]]:
    """Check that the files a LeRobot v3.0 dataset needs are there (``meta/tasks.parquet``, the
    ``meta/episodes`` parquet files covering every episode of ``meta/info.json``, each episode's
    data file) and return the episode rows sorted by index. A missing file is one line naming it,
    where lerobot would fall back to downloading it from the hub."""
    root = Path(root)
    if not isinstance(info.get("features"), dict):
        raise UserError(f"{root / INFO_PATH}: features: missing or not an object")
    if not (root / TASKS_PATH).is_file():
        raise UserError(f"{root}: {TASKS_PATH}: file missing (the dataset's task texts)")
    ep_files = sorted((root / EPISODES_DIR).glob("*/*.parquet"))
    if not ep_files:
        raise UserError(f"{root}: {EPISODES_DIR}/chunk-*/file-*.parquet: files missing (the episode index)")
    rows = [r for f in ep_files for r in read_parquet(f).to_pylist()]
    for r in rows:
        if "episode_index" not in r or "length" not in r:
            raise UserError(f"{root}: {EPISODES_DIR}: column episode_index or length missing")
    rows.sort(key=lambda r: r["episode_index"])
    total = info.get("total_episodes")
    listed = [int(r["episode_index"]) for r in rows]
    if isinstance(total, int) and listed != list(range(total)):
        absent = sorted(set(range(total)) - set(listed))
        raise UserError(f"{root}: {EPISODES_DIR}: episode {absent[0] if absent else listed[-1]} missing from the "
                        f"episode index ({len(listed)} listed, {INFO_PATH} says {total}; a file under "
                        f"{EPISODES_DIR}/ is missing)")
    template = info.get("data_path")
    for r in rows:
        if isinstance(template, str) and "data/chunk_index" in r and "data/file_index" in r:
            rel = template.format(chunk_index=int(r["data/chunk_index"]), file_index=int(r["data/file_index"]))
            if not (root / rel).is_file():
                raise UserError(f"{root}: episode {r['episode_index']}: {rel}: data file missing")
    return rows


def check_meta_paths(root: Path, info: dict[str, Any]) -> None:
    """``meta/info.json``'s path templates must stay inside the dataset folder (one line naming the
    file and the field otherwise): a template is joined to the root and opened."""
    for field_name in META_PATH_FIELDS:
        value = info.get(field_name)
        if value is None and field_name == "video_path":
            continue  # no video features
        if not isinstance(value, str) or not inside_relative(value):
            raise UserError(f"{Path(root) / 'meta/info.json'}: {field_name}: {value!r} is not a relative path "
                            "inside the dataset folder")


def _quiet_libav() -> None:
    """Keep libx264's per-file statistics off stderr (lerobot restores FFmpeg's verbose default)."""
    import av

    av.logging.set_level(av.logging.ERROR)
    av.logging.set_libav_level(av.logging.ERROR)


def _names(feature: dict, fallback: str) -> list[str]:
    names = feature.get("names")
    if isinstance(names, dict):
        names = next(iter(names.values()), None)
    n = int(np.prod(feature["shape"]))
    if not isinstance(names, list) or len(names) != n:
        return [f"{fallback}_{i}" for i in range(n)]
    return [str(x) for x in names]


@dataclass
class DemoDataset:
    """A loaded LeRobot v3.0 dataset: numeric episodes eagerly, camera frames on demand."""

    root: Path
    fps: float
    state_names: list[str]
    action_names: list[str]
    cameras: list[str]
    episodes: list[Episode]
    source_meta: dict[str, Any]
    info: dict[str, Any]
    episode_index: list[dict[str, Any]]

    def load_frames(self, camera: str, episodes: list[int] | None = None) -> list[np.ndarray]:
        """Decode whole episodes of ``camera`` as uint8 (T, H, W, 3) arrays, one PyAV pass per file."""
        if camera not in self.cameras:
            raise UserError(f"{self.root}: {image_key(camera)}: no such camera (have {', '.join(self.cameras) or 'none'})")
        wanted = range(len(self.episodes)) if episodes is None else episodes
        key = image_key(camera)
        by_file: dict[Path, list[int]] = {}
        check_meta_paths(self.root, self.info)
        for i in wanted:
            row = self.episode_index[i]
            rel = self.info["video_path"].format(
                video_key=key, chunk_index=int(row[f"videos/{key}/chunk_index"]),
                file_index=int(row[f"videos/{key}/file_index"]),
            )
            if not inside_relative(rel):
                raise UserError(f"{self.root / 'meta/info.json'}: video_path: {rel!r} (for {key}) is not a "
                                "relative path inside the dataset folder")
            by_file.setdefault(self.root / rel, []).append(i)
        out: dict[int, np.ndarray] = {}
        for path, eps in by_file.items():
            spans = [
                (i, float(self.episode_index[i][f"videos/{key}/from_timestamp"]), self.episodes[i].length)
                for i in eps
            ]
            out.update(decode_episodes(path, spans, self.fps))
        return [out[i] for i in wanted]


def decode_episodes(path: Path, spans: list[tuple[int, float, int]], fps: float) -> dict[int, np.ndarray]:
    """Decode ``path`` once; frame k of span (i, t0, T) is the frame whose time is t0 + k/fps.

    Slice threading only, never frame threading: with ``thread_type`` "AUTO"/"FRAME", leaving the
    decode loop before the end of the file (as soon as the last wanted frame is out) makes
    ``avcodec_free_context`` wait for frame workers that block on the GIL in PyAV's log callback,
    which lerobot's writer and :func:`_quiet_libav` install: a deadlock (PyAV issues 1849, 1861).
    The packet generator and the container are closed explicitly in every case, so no codec
    context outlives this call.
    """
    import av

    spans = sorted(spans, key=lambda s: s[1])
    result = {i: [None] * n for i, _, n in spans}
    t_first = spans[0][1]
    t_end = spans[-1][1] + spans[-1][2] / fps
    try:
        container = av.open(str(path))
    except (av.error.FFmpegError, OSError) as exc:
        raise UserError(f"{path}: video: cannot open ({exc})") from None
    try:
        if not container.streams.video:
            raise UserError(f"{path}: video: no video stream")
        stream = container.streams.video[0]
        stream.thread_type = "SLICE"
        if t_first > 0:
            container.seek(int(t_first / stream.time_base), stream=stream, backward=True, any_frame=False)
        decoded = container.decode(stream)
        try:
            j = 0
            for frame in decoded:
                ts = float(frame.pts * stream.time_base)
                if ts >= t_end - 0.5 / fps:
                    break
                while j < len(spans) and ts >= spans[j][1] + (spans[j][2] - 0.5) / fps:
                    j += 1
                if j == len(spans):
                    break
                i, t0, n = spans[j]
                k = int(round((ts - t0) * fps))
                if 0 <= k < n:
                    result[i][k] = frame.to_ndarray(format="rgb24")
        finally:
            decoded.close()
    except (av.error.FFmpegError, OSError) as exc:
        raise UserError(f"{path}: video: cannot decode ({exc})") from None
    finally:
        container.close()
    frames: dict[int, np.ndarray] = {}
    for i, _, n in spans:
        missing = [k for k, f in enumerate(result[i]) if f is None]
        if missing:
            raise UserError(f"{path}: episode {i}: video: frame {missing[0]} of {n} missing")
        frames[i] = np.stack(result[i])
    return frames


def _column(table: Any, key: str, feature: dict) -> np.ndarray:
    """A numeric feature column as a (N, d) array of its stored dtype (scalars, shape (1,), as (N, 1))."""
    col = table.column(key).combine_chunks()
    width = int(feature["shape"][0])
    if pa.types.is_list(col.type) or pa.types.is_fixed_size_list(col.type) or pa.types.is_large_list(col.type):
        col = col.flatten()
    values = col.to_numpy(zero_copy_only=False)
    if feature.get("dtype") == "bool":
        values = values.astype(bool)
    return values.reshape(table.num_rows, width)


def load_dataset(root: Path | str) -> DemoDataset:
    """Load a LeRobot v3.0 dataset folder (states and actions as float64; every other numeric
    per-frame feature, such as ``next.reward``, in ``Episode.extras`` with its stored dtype)."""
    root = Path(root)
    info = read_info(root)
    version = info.get("codebase_version")
    if version != "v3.0":
        raise UserError(f"{root}: meta/info.json: codebase_version {version!r}, expected 'v3.0'")
    ep_rows = read_layout(root, info)
    feats = info["features"]
    for key in (STATE_KEY, ACTION_KEY):
        if key not in feats:
            raise UserError(f"{root}: meta/info.json: {key}: feature missing")
    cameras = sorted(k[len(IMAGE_PREFIX):] for k, v in feats.items() if k.startswith(IMAGE_PREFIX) and v["dtype"] == "video")
    data_files = sorted((root / "data").glob("*/*.parquet"))
    if not data_files:
        raise UserError(f"{root}: data/chunk-*/file-*.parquet: files missing (the frames)")
    tasks = read_parquet(root / TASKS_PATH).to_pandas()
    if "task_index" not in tasks:
        raise UserError(f"{root / TASKS_PATH}: column task_index missing")
    task_of = {int(idx): str(name) for name, idx in zip(tasks.index, tasks["task_index"], strict=True)}
    try:
        stored = set(pq.read_schema(data_files[0]).names)
    except (pa.ArrowException, OSError) as exc:
        raise UserError(f"{data_files[0]}: not a readable parquet file ({_reason(exc)})") from None
    extra_keys = [k for k, v in feats.items() if k not in (STATE_KEY, ACTION_KEY) and k not in RESERVED_KEYS
                  and k in stored and v.get("dtype") not in ("video", "image", "string")
                  and len(v.get("shape", ())) == 1]
    cols = [STATE_KEY, ACTION_KEY, "episode_index", "frame_index", "task_index", *extra_keys]
    table = pa.concat_tables([read_parquet(f, columns=cols) for f in data_files])
    ep_idx = table.column("episode_index").to_numpy()
    order = np.lexsort((table.column("frame_index").to_numpy(), ep_idx))
    n = table.num_rows  # shape-(1,) features are stored as scalars: keep them (T, 1)
    states = np.asarray(table.column(STATE_KEY).to_pylist(), dtype=np.float64).reshape(n, -1)[order]
    actions = np.asarray(table.column(ACTION_KEY).to_pylist(), dtype=np.float64).reshape(n, -1)[order]
    extras = {k: _column(table, k, feats[k])[order] for k in extra_keys}
    task_idx = table.column("task_index").to_numpy()[order]
    ep_idx = ep_idx[order]
    source_path = root / SOURCE_META
    source_meta = json.loads(source_path.read_text()) if source_path.is_file() else {}
    per_ep = source_meta.get("episodes", [])
    episodes = []
    for row in ep_rows:
        e = int(row["episode_index"])
        sel = np.flatnonzero(ep_idx == e)
        if len(sel) != int(row["length"]):
            raise UserError(f"{root}: episode {e}: data: {len(sel)} frames, meta says {row['length']}")
        meta = dict(per_ep[e]) if e < len(per_ep) else {}
        episodes.append(Episode(states[sel], actions[sel], {}, task_of.get(int(task_idx[sel[0]]), ""), meta,
                                {k: v[sel] for k, v in extras.items()}))
    return DemoDataset(
        root=root, fps=float(info["fps"]), state_names=_names(feats[STATE_KEY], "state"),
        action_names=_names(feats[ACTION_KEY], "action"), cameras=cameras, episodes=episodes,
        source_meta=source_meta, info=info, episode_index=ep_rows,
    )
