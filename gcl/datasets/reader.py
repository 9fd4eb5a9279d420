"""Loading a LeRobot v3.0 dataset folder (the format of :mod:`gcl.datasets.schema`): pyarrow on the
parquet files, each video file decoded once with PyAV and split into episodes by the
``from/to_timestamp`` that lerobot recorded in ``meta/episodes``. Every missing or unreadable file
is one line naming it."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from gcl.datasets.schema import (ACTION_KEY, EPISODES_DIR, IMAGE_PREFIX, INFO_PATH, RESERVED_KEYS, SOURCE_META,
                                 STATE_KEY, TASKS_PATH, Episode, image_key)
from gcl.errors import UserError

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
    which lerobot's writer and :mod:`gcl.datasets.writer` install: a deadlock (PyAV issues 1849, 1861).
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
