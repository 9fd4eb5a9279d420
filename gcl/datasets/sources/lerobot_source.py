"""LeRobot datasets as input: a folder, or a repo id (``user/name``) in the local hub cache.

The dataset is checked with lerobot's own metadata loader (network off), then copied as
v3.0 through :func:`~gcl.datasets.writer.write_dataset`: ``observation.state``, ``action``,
every camera (video or PNG ``image`` features), each episode's task text (``--task`` replaces it)
and every other numeric per-frame vector feature (``next.reward``, ``next.done``,
``observation.sim_state``…) as is. A missing metadata or data file is one line naming it.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pyarrow.parquet as pq

from gcl.datasets.options import IngestSettings
from gcl.datasets.reader import DemoDataset, inside_relative, load_dataset, read_info, read_layout
from gcl.datasets.schema import IMAGE_PREFIX, SOURCE_META, Episode, model_path
from gcl.datasets.sources.base import SourceData, resize_frames
from gcl.errors import UserError

REPO_ID = re.compile(r"^[A-Za-z0-9._-]+/[A-Za-z0-9._-]+$")


def is_repo_id(text: str) -> bool:
    """``owner/name`` of letters, digits, ``.``, ``_``, ``-``; no ``..`` and no part ``.``: a repo id
    never leads out of the hub cache."""
    return bool(REPO_ID.match(text)) and ".." not in text and "." not in text.split("/")


def repo_id_error(text: str) -> str:
    """The one line for an input that is neither an existing path nor a valid repo id."""
    return (f"{text}: input: no such file or directory, and not a repo id (owner/name of letters, digits, "
            "'.', '_' and '-', without '..')")


def hub_cache() -> Path:
    """Where lerobot 0.4.4 keeps downloaded datasets: ``$HF_LEROBOT_HOME`` (``$HF_HOME/lerobot``)."""
    from lerobot.utils.constants import HF_LEROBOT_HOME

    return Path(os.environ.get("HF_LEROBOT_HOME", HF_LEROBOT_HOME)).expanduser()


def resolve_root(input: Path | str) -> tuple[Path, str]:
    """(dataset folder, repo id) for a folder or a cached repo id."""
    p = Path(str(input)).expanduser()
    if p.is_dir():
        return p, f"local/{p.name}"
    if is_repo_id(str(input)):
        cached = hub_cache() / str(input)
        if (cached / "meta/info.json").is_file():
            return cached, str(input)
        raise UserError(f"{input}: repo id: not in the local hub cache {hub_cache()} (ingest works offline)")
    raise UserError(repo_id_error(str(input)))


def convert_v21(root: Path, new_root: Path) -> None:
    """Convert a v2.1 folder into a v3.0 one at ``new_root`` with lerobot's converter steps
    (info, tasks, data, videos, episodes metadata), leaving ``root`` untouched and the hub alone."""
    from lerobot.datasets.utils import DEFAULT_DATA_FILE_SIZE_IN_MB, DEFAULT_VIDEO_FILE_SIZE_IN_MB
    from lerobot.datasets.v30 import convert_dataset_v21_to_v30 as v30

    try:
        v30.convert_info(root, new_root, DEFAULT_DATA_FILE_SIZE_IN_MB, DEFAULT_VIDEO_FILE_SIZE_IN_MB)
        v30.convert_tasks(root, new_root)
        episodes = v30.convert_data(root, new_root, DEFAULT_DATA_FILE_SIZE_IN_MB)
        videos = v30.convert_videos(root, new_root, DEFAULT_VIDEO_FILE_SIZE_IN_MB)
        v30.convert_episodes_metadata(root, new_root, episodes, videos)
    except Exception as exc:  # KeyError/ValueError/OSError from a malformed v2.1 layout
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise UserError(f"{root}: meta: v2.1 → v3.0 conversion failed ({type(exc).__name__}: {text})") from None


def _validate(root: Path, repo_id: str) -> dict[str, Any]:
    info = read_info(root)
    version = info.get("codebase_version")
    if version != "v3.0":
        raise UserError(f"{root}: meta/info.json: codebase_version {version!r} is not supported, only "
                        "'v3.0' and 'v2.1'")
    read_layout(root, info)  # a missing file is named here; lerobot would try the hub for it
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    try:
        meta = LeRobotDatasetMetadata(repo_id, root=root)
    except Exception as exc:  # lerobot raises many kinds (hub, parquet, json) for a broken folder
        raise UserError(f"{root}: meta: lerobot cannot load the metadata ({type(exc).__name__}: "
                        f"{str(exc).strip().splitlines()[0] if str(exc).strip() else '-'})") from None
    for key in meta.video_keys:
        for ep in range(meta.total_episodes):
            rel = str(meta.get_video_file_path(ep, key))
            if not inside_relative(rel):
                raise UserError(f"{root / 'meta/info.json'}: video_path: {rel!r} (episode {ep}, {key}) is not a "
                                "relative path inside the dataset folder")
            video = root / rel
            if not video.is_file():
                raise UserError(f"{root}: episode {ep}: {key}: video file {video.relative_to(root)} missing")
    return info


def _png_frames(root: Path, ds: DemoDataset, key: str, episode: int) -> np.ndarray:
    """Frames of an ``image``-dtype feature (PNG bytes inside the data parquet files)."""
    rows = []
    for f in sorted((root / "data").glob("*/*.parquet")):
        table = pq.read_table(f, columns=[key, "episode_index", "frame_index"], filters=[("episode_index", "==", episode)])
        rows += table.to_pylist()
    rows.sort(key=lambda r: r["frame_index"])
    frames = []
    for r in rows:
        img = cv2.imdecode(np.frombuffer(r[key]["bytes"], np.uint8), cv2.IMREAD_COLOR)
        if img is None:
            raise UserError(f"{root}: episode {episode}: {key}: frame {r['frame_index']} is not a decodable image")
        frames.append(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
    return np.stack(frames)


def open_lerobot(input: Path | str, options: IngestSettings) -> SourceData:
    """Open and validate a LeRobot v3.0 dataset for copying."""
    root, repo_id = resolve_root(input)
    original, scratch = root, None
    version = read_info(root).get("codebase_version")
    if version == "v2.1":
        scratch = Path(tempfile.mkdtemp(prefix="gcl-v21-"))
        try:
            convert_v21(root, scratch / "v30")
        except BaseException:
            shutil.rmtree(scratch, ignore_errors=True)
            raise
        root = scratch / "v30"
    try:
        info = _validate(root, repo_id)
    except BaseException:
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)
        raise
    ds = load_dataset(root)
    feats = info["features"]
    image_keys = sorted(k[len(IMAGE_PREFIX):] for k, v in feats.items()
                        if k.startswith(IMAGE_PREFIX) and v["dtype"] == "image")
    available = ds.cameras + image_keys
    cameras = list(options.cameras) if options.cameras else available
    missing = [c for c in cameras if c not in available]
    if missing:
        raise UserError(f"{root}: meta/info.json: {IMAGE_PREFIX}{missing[0]}: no such camera "
                        f"(has: {', '.join(available) or 'none'})")
    meta = {"format": "lerobot", "source_file": str(original), "repo_id": repo_id,
            "codebase_version": version, "converted_from_v21": scratch is not None,
            "source_episodes": len(ds.episodes), "source_meta": ds.source_meta or None}
    return SourceData(
        format="lerobot", fps=ds.fps, state_names=ds.state_names, action_names=ds.action_names,
        cameras=cameras, task=options.task or next((e.task for e in ds.episodes if e.task), ""),
        episodes=_episodes(root, ds, cameras, image_keys, options, original, scratch),
        meta=meta, robot_type=info.get("robot_type"),
    )


def _episodes(root: Path, ds: DemoDataset, cameras: list[str], image_keys: list[str],
              options: IngestSettings, original: Path, scratch: Path | None) -> Iterator[Episode]:
    try:
        for i, ep in enumerate(ds.episodes):
            images = {}
            for cam in cameras:
                frames = (_png_frames(root, ds, IMAGE_PREFIX + cam, i) if cam in image_keys
                          else ds.load_frames(cam, episodes=[i])[0])
                images[cam] = resize_frames(frames, options.image_size)
            meta = {"episode": i, "source_file": str(original), "source_episode_index": i}
            files = {}
            for key in ("masks", "initial_sim_state"):  # what our own ingest recorded, kept on a copy
                if key in ep.meta:
                    meta[key] = ep.meta[key]
            model = ep.meta.get("model_file")
            if isinstance(model, str) and not inside_relative(model):
                raise UserError(f"{original}/{SOURCE_META}: episode {i}: model_file: {model!r} is not a relative "
                                "path inside the dataset folder")
            if isinstance(model, str) and (root / model).is_file():
                meta["model_file"] = model_path(i)
                files[model_path(i)] = (root / model).read_text(encoding="utf-8")
            yield Episode(ep.states, ep.actions, images, options.task or ep.task, meta, ep.extras, files)
    finally:
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)
