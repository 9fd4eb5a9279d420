"""The ``ingest`` stage body: any demo source → a LeRobot v3.0 dataset (docs/design.md §1)."""

from __future__ import annotations

import re
import time
from pathlib import Path
from typing import Any

from gcl.datasets.options import IngestSettings
from gcl.datasets.sources.base import SourceData
from gcl.datasets.sources.lerobot_source import REPO_ID
from gcl.datasets.writer import DatasetSpec, write_dataset
from gcl.errors import UserError
from gcl.files import log

HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
ROS1_MAGIC = b"#ROSBAG V2.0"
SQLITE_MAGIC = b"SQLite format 3\x00"
MCAP_MAGIC = b"\x89MCAP0\r\n"
NO_TASK = "unspecified task"  # LeRobot needs a task text per frame; a file name is not one


def _magic(path: Path) -> bytes:
    with path.open("rb") as fh:
        return fh.read(16)


def _is_bag_file(path: Path) -> bool:
    head = _magic(path)
    return head.startswith(ROS1_MAGIC) or head.startswith(SQLITE_MAGIC) or head.startswith(MCAP_MAGIC)


def detect_format(path: Path | str) -> str:
    """Recognise a source from its content: robosuite, robomimic, rosbag or lerobot."""
    p = Path(path)
    if not p.exists():
        if REPO_ID.match(str(path)):
            return "lerobot"
        raise UserError(f"{p}: input: no such file or directory")
    if p.is_dir():
        if (p / "meta/info.json").is_file():
            return "lerobot"
        if (p / "metadata.yaml").is_file() or any(
            (c.is_file() and _is_bag_file(c)) or (c.is_dir() and (c / "metadata.yaml").is_file())
            for c in p.iterdir()
        ):
            return "rosbag"
        if (p / "meta").is_dir():
            return "lerobot"  # a LeRobot folder missing meta/info.json: its reader names the file
        raise UserError(f"{p}: input: folder is neither a LeRobot dataset nor bags")
    head = _magic(p)
    if head.startswith(HDF5_MAGIC):
        from gcl.datasets.sources.hdf5 import hdf5_flavour

        return hdf5_flavour(p)
    if _is_bag_file(p):
        return "rosbag"
    raise UserError(f"{p}: input: not an HDF5 file, a bag or a LeRobot dataset")


def open_source(input: Path | str | None, options: IngestSettings) -> SourceData:
    """Open the reader for ``input``, by its detected format unless ``options.format`` names one."""
    if options.generate:
        raise UserError(f"ingest: generate {options.generate!r}: open the demos with "
                        "gcl.pipelines.generate.open_generate and pass them as the source")
    if input is None:
        raise UserError("ingest: input: give an INPUT file or folder, or --generate TASK")
    fmt = detect_format(input) if options.format == "auto" else options.format
    if options.filter_key is not None and fmt != "robomimic":
        raise UserError(f"{input}: filter_key: {options.filter_key!r}: filter keys are robomimic masks "
                        f"(mask/NAME); this input is {fmt}")
    if fmt == "robomimic":
        from gcl.datasets.sources.robomimic import open_robomimic

        return open_robomimic(Path(input), options)
    if fmt == "robosuite":
        from gcl.datasets.sources.robosuite_native import open_robosuite

        return open_robosuite(Path(input), options)
    if fmt == "rosbag":
        from gcl.datasets.sources.rosbag import open_rosbag

        return open_rosbag(Path(input), options)
    from gcl.datasets.sources.lerobot_source import open_lerobot

    return open_lerobot(input, options)


def ingest(input: Path | str | SourceData | None, output: Path, options: IngestSettings) -> dict[str, Any]:
    """Convert ``input`` (a file, folder or repo id, or an opened :class:`SourceData`) into a LeRobot
    v3.0 dataset at ``output`` (created; must not exist). ``output`` is written in place, as by
    :func:`~gcl.datasets.writer.write_dataset`: the ingest stage builds it in the stage cache's
    partial folder (:func:`gcl.pipelines.stages.ingest`), a direct caller wraps the call in
    :func:`gcl.files.staged_directory`.

    Returns a summary: episodes, frames, format, cameras, seconds, encode share.
    """
    start = time.perf_counter()
    output = Path(output)
    if output.exists():
        raise UserError(f"{output}: output exists already")
    opened = isinstance(input, SourceData)
    source = input if opened else open_source(input, options)
    name = options.generate or (source.format if opened else Path(str(input)).stem) or "demos"
    repo_id = options.repo_id or f"local/{re.sub(r'[^A-Za-z0-9_.-]', '_', str(name))}"
    meta = source.meta
    meta.setdefault("format", source.format)
    if not opened and input is not None:
        meta.setdefault("source_file", str(input))
    task_text = options.task or source.task
    if not task_text:
        task_text = NO_TASK
        log(f"ingest: {input if not opened else source.format}: the source has no task text; "
            f"episodes without one store {NO_TASK!r} (give --task TEXT)")
    spec = DatasetSpec(repo_id=repo_id, fps=source.fps, task_text=task_text, state_names=source.state_names,
                       action_names=source.action_names, cameras=source.cameras, robot_type=source.robot_type,
                       source_meta=meta)
    summary = write_dataset(output, source.episodes, spec)
    seconds = time.perf_counter() - start
    return {
        "episodes": summary["episodes"], "frames": summary["frames"], "format": source.format,
        "cameras": source.cameras, "fps": source.fps, "seconds": seconds,
        "encode_seconds": summary["encode_seconds"], "add_frame_seconds": summary["add_frame_seconds"],
        "encode_share": summary["encode_seconds"] / seconds if seconds > 0 else 0.0,
        **({"success_rate": meta["success_rate"]} if "success_rate" in meta else {}),
    }
