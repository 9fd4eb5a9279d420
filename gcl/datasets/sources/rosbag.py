"""ROS1 ``.bag`` and ROS2 (sqlite3, mcap) bags through rosbags' AnyReader.

One bag (file or ROS2 folder) is one episode; a folder of bags is many. Topics arrive at
their own rates with jitter, so everything is resampled onto one clock at ``fps`` (default:
the action topic's rate from its median message period (:func:`median_rate`), rounded to an
integer as LeRobot stores fps; unlike the mean rate it is not pulled down by gaps). State is interpolated linearly
(a measured signal); actions are held (zero-order hold: each tick takes the latest command sent at
or before it, so the dataset holds only values that were sent) or, with ``action_interp =
"linear"``, interpolated; images take the latest frame at or before each tick. The clock runs
from the latest first message of the used topics to the earliest last numeric message. Times
are the bag's receive times.

Per topic, the episode's ``topics`` provenance records the message count, the rate (from the
median period), the gaps (two messages more than ``max_gap`` seconds apart), how long before the end of
the recording the topic stops, and how many output frames fall in its gaps or after its last
message (frames that hold or bridge a gap, or repeat its last message). A topic with gaps or one that goes
stale (stops more than ``max_gap`` before the end) is one warning line on stderr per bag.

Task text: ``--task``, else a ROS2 bag's ``custom_data`` key ``task`` (``metadata.yaml``), else none.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gcl.datasets.options import IngestSettings
from gcl.datasets.schema import Episode
from gcl.datasets.sources.base import SourceData, resize_frames
from gcl.datasets.sources.ros_messages import (
    ACTION_TYPES, IMAGE_TYPES, STATE_TYPES, message_image, message_vector, vector_layout,
)
from gcl.errors import UserError
from gcl.files import log

TASK_KEY = "task"  # a ROS2 bag's metadata.yaml custom_data key holding the task text


@dataclass
class Topics:
    """The topics that make one episode: state, action and camera name → image topic."""

    state: str
    action: str
    images: dict[str, str]


def bag_paths(path: Path) -> list[Path]:
    """The bags under ``path``: itself if a bag, else each .bag/.db3/.mcap file or ROS2 folder in it."""
    if path.is_file() or (path / "metadata.yaml").is_file():
        return [path]
    if not path.is_dir():
        raise UserError(f"{path}: input: no such file or directory")
    found = sorted(
        c for c in path.iterdir()
        if (c.is_file() and c.suffix in (".bag", ".db3", ".mcap")) or (c.is_dir() and (c / "metadata.yaml").is_file())
    )
    if not found:
        raise UserError(f"{path}: input: no bags in folder")
    return found


def camera_name(topic: str) -> str:
    """A LeRobot-safe camera name for an image topic: ``/cam/image_raw`` → ``cam_image_raw``."""
    return re.sub(r"[^A-Za-z0-9_-]+", "_", topic.strip("/")) or "camera"


def _parse_image_topics(specs: list[str] | None) -> dict[str, str] | None:
    if not specs:
        return None
    out = {}
    for spec in specs:
        topic, _, name = spec.partition("=")
        out[name or camera_name(topic)] = topic
    return out


def _open_reader(bag: Path) -> Any:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    reader = AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
    try:
        reader.open()
    except Exception as exc:  # rosbags raises several reader-specific errors for foreign/broken files
        raise UserError(f"{bag}: input: not a readable bag ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})") from None
    return reader


def _listing(types: dict[str, str]) -> str:
    return ", ".join(f"{t} [{m}]" for t, m in sorted(types.items()))


def _require(types: dict[str, str], topic: str, flag: str, bag: Path) -> None:
    if topic not in types:
        raise UserError(f"{bag}: episode {bag.name}: {flag} {topic}: topic not in bag (has: {_listing(types)})")


def _pick(types: dict[str, str], given: str | None, allowed: tuple[str, ...], flag: str, bag: Path,
          exclude: tuple[str, ...] = ()) -> str:
    listing = _listing(types)
    if given is not None:
        _require(types, given, flag, bag)
        if types[given] not in allowed:
            raise UserError(f"{bag}: episode {bag.name}: {flag} {given}: type {types[given]} is not one of {', '.join(allowed)}")
        return given
    options = [t for t, m in sorted(types.items()) if m in allowed and t not in exclude]
    if len(options) != 1:
        raise UserError(f"{bag}: episode {bag.name}: {flag}: give one ({len(options)} candidates; bag has: {listing})")
    return options[0]


def resolve_topics(types: dict[str, str], options: IngestSettings, bag: Path) -> Topics:
    """Choose state/action/image topics from the flags or, if unique, by message type."""
    action = _pick(types, options.action_topic, ACTION_TYPES, "--action-topic", bag,
                   exclude=tuple(t for t, m in types.items() if m in STATE_TYPES and options.action_topic is None))
    state = _pick(types, options.state_topic, STATE_TYPES, "--state-topic", bag, exclude=(action,))
    images = _parse_image_topics(options.image_topics)
    if images is None:
        images = {camera_name(t): t for t, m in sorted(types.items()) if m in IMAGE_TYPES}
        if options.cameras:
            missing = [c for c in options.cameras if c not in images]
            if missing:
                raise UserError(f"{bag}: episode {bag.name}: --camera {missing[0]}: no image topic of that name "
                                f"(cameras: {', '.join(f'{c}={t}' for c, t in images.items()) or 'none'})")
            images = {c: images[c] for c in options.cameras}
    for topic in images.values():
        _pick(types, topic, IMAGE_TYPES, "--image-topic", bag)
    return Topics(state, action, images)


@dataclass
class BagEpisode:
    """One bag read and resampled: the episode plus the names, clock rate and task text it implies."""

    episode: Episode
    state_names: list[str]
    action_names: list[str]
    fps: float
    task: str | None


def _series(reader: Any, topic: str, role: str, bag: Path) -> tuple[np.ndarray, np.ndarray, list[str]]:
    conns = [c for c in reader.connections if c.topic == topic]
    times, rows, names, joints = [], [], None, None
    for conn, t_ns, raw in reader.messages(connections=conns):
        msg = reader.deserialize(raw, conn.msgtype)
        if names is None:
            names = vector_layout(msg, conn.msgtype, role)
            joints = [str(n) for n in getattr(msg, "name", [])] or None
        try:
            vec = message_vector(msg, conn.msgtype, role, joints)
        except ValueError as exc:
            raise UserError(f"{bag}: episode {bag.name}: {topic}: {exc}") from None
        if vec.shape != (len(names),):
            raise UserError(f"{bag}: episode {bag.name}: {topic}: message {len(rows)} has {vec.size} values, "
                            f"the first had {len(names)}")
        if not np.all(np.isfinite(vec)):
            raise UserError(f"{bag}: episode {bag.name}: {topic}: message {len(rows)} contains NaN or inf")
        times.append(t_ns)
        rows.append(vec)
    if len(rows) < 2:
        raise UserError(f"{bag}: episode {bag.name}: {topic}: {len(rows)} messages, need at least 2 to resample")
    return np.asarray(times, dtype=np.int64), np.stack(rows), names or []


def median_rate(times: np.ndarray) -> float:
    """Messages per second from the median period between consecutive messages (0 without two
    distinct times): the median finds the nominal period, then the mean of the periods within 50 %
    of it refines the estimate, so gaps and bursts (which pull the mean rate down or up) are left
    out and jitter averages away."""
    periods = np.diff(np.asarray(times, dtype=np.int64)).astype(np.float64)
    periods = periods[periods > 0]
    if not len(periods):
        return 0.0
    median = float(np.median(periods))
    nominal = periods[np.abs(periods - median) <= 0.5 * median]
    return 1e9 / float(nominal.mean())


def topic_timing(times: np.ndarray, origin_ns: int, end_ns: int, max_gap: float,
                 ticks: np.ndarray | None = None) -> dict[str, Any]:
    """How one topic arrived: ``messages``, ``rate_hz`` (:func:`median_rate`), ``median_period_s``,
    ``mean_rate_hz``, ``first_s``/``last_s`` (seconds after ``origin_ns``), ``gaps`` (each period
    longer than ``max_gap``: ``at_s`` of the message before it and its length ``seconds``),
    ``longest_period_s``, ``stops_before_end_s`` (from its last message to ``end_ns``) and, given
    the clock's ``ticks``, ``frames_in_gaps`` (ticks inside a gap) and ``frames_after_last`` (ticks
    after its last message, which hold that message)."""
    t = np.asarray(times, dtype=np.int64)
    periods = np.diff(t) * 1e-9
    span = (t[-1] - t[0]) * 1e-9
    gap = np.flatnonzero(periods > max_gap)
    sec = lambda ns: round(float(ns) * 1e-9, 6)  # noqa: E731
    out: dict[str, Any] = {
        "messages": int(len(t)), "rate_hz": round(median_rate(t), 4),
        "median_period_s": round(float(np.median(periods)), 6) if len(periods) else 0.0,
        "mean_rate_hz": round((len(t) - 1) / span, 4) if span > 0 else 0.0,
        "first_s": sec(t[0] - origin_ns), "last_s": sec(t[-1] - origin_ns),
        "gaps": [{"at_s": sec(t[i] - origin_ns), "seconds": round(float(periods[i]), 6)} for i in gap],
        "longest_period_s": round(float(periods.max()), 6) if len(periods) else 0.0,
        "stops_before_end_s": sec(end_ns - t[-1]),
    }
    if ticks is not None:
        previous = np.searchsorted(t, ticks, side="right") - 1
        out["frames_in_gaps"] = int(np.isin(previous, gap).sum())
        out["frames_after_last"] = int(np.sum(ticks > t[-1]))
    return out


def timing_problems(timing: dict[str, dict[str, Any]], numeric: tuple[str, ...], frames: int,
                    max_gap: float) -> str | None:
    """One text for every topic with gaps or that goes stale (``None`` if all are fine); ``numeric``
    are the state and action topics, which end the clock when they stop."""
    problems = []
    for topic, tm in timing.items():
        parts = []
        if tm["gaps"]:
            longest = max(tm["gaps"], key=lambda g: g["seconds"])
            n = len(tm["gaps"])
            parts.append(f"{n} gap{'s' if n > 1 else ''} over {max_gap:g} s (longest {longest['seconds']:.2f} s "
                         f"at {longest['at_s']:.2f} s; {tm.get('frames_in_gaps', 0)} of {frames} frames in gaps)")
        if tm["stops_before_end_s"] > max_gap:
            stale = f"stops {tm['stops_before_end_s']:.2f} s before the end of the recording"
            if topic in numeric:
                stale += " (the episode ends there)"
            elif tm.get("frames_after_last"):
                stale += f" (its last message fills the last {tm['frames_after_last']} of {frames} frames)"
            parts.append(stale)
        if parts:
            problems.append(f"{topic} " + ", ".join(parts))
    return "; ".join(problems) or None


def bag_task(reader: Any) -> str | None:
    """The task text a ROS2 bag's ``metadata.yaml`` keeps in ``custom_data`` (``task``), if any."""
    for sub in getattr(reader, "readers", ()):  # rosbag2's Reader keeps metadata.yaml on its storage
        custom = getattr(getattr(getattr(sub, "storage", None), "metadata", None), "custom", None)
        if isinstance(custom, dict) and str(custom.get(TASK_KEY) or "").strip():
            return str(custom[TASK_KEY]).strip()
    return None


def read_bag(bag: Path, options: IngestSettings, topics: Topics | None = None) -> tuple[BagEpisode, Topics]:
    """Read one bag into one resampled episode (see module docstring for the clock); a topic
    with gaps or one that goes stale is one warning line."""
    reader = _open_reader(bag)
    try:
        types = {c.topic: c.msgtype for c in reader.connections}
        topics = topics or resolve_topics(types, options, bag)
        for flag, topic in (("--state-topic", topics.state), ("--action-topic", topics.action),
                            *(("--image-topic", t) for t in topics.images.values())):
            _require(types, topic, flag, bag)
        ts, xs, state_names = _series(reader, topics.state, "state", bag)
        ta, us, action_names = _series(reader, topics.action, "action", bag)
        img_msgs: dict[str, list[tuple[int, Any, bytes]]] = {}
        for cam, topic in topics.images.items():
            conns = [c for c in reader.connections if c.topic == topic]
            img_msgs[cam] = [(t, c, raw) for c, t, raw in reader.messages(connections=conns)]
            if not img_msgs[cam]:
                raise UserError(f"{bag}: episode {bag.name}: {topic}: no messages")
        img_times = {cam: np.asarray([m[0] for m in msgs], dtype=np.int64) for cam, msgs in img_msgs.items()}
        fps = float(max(1, round(options.fps or median_rate(ta))))
        t0 = max([ts[0], ta[0]] + [t[0] for t in img_times.values()])
        t1 = min(ts[-1], ta[-1])
        if t1 < t0:
            raise UserError(f"{bag}: episode {bag.name}: topics: the state, action and image topics do not overlap in time")
        n = int(np.floor((t1 - t0) * 1e-9 * fps + 1e-6)) + 1
        ticks = t0 + np.round(np.arange(n) * 1e9 / fps).astype(np.int64)
        rel = lambda t: (t - t0) * 1e-9  # noqa: E731  (seconds from the clock's start)
        states = np.stack([np.interp(rel(ticks), rel(ts), xs[:, j]) for j in range(xs.shape[1])], axis=1)
        if options.action_interp == "zoh":
            actions = us[np.searchsorted(ta, ticks, side="right") - 1]
        else:
            actions = np.stack([np.interp(rel(ticks), rel(ta), us[:, j]) for j in range(us.shape[1])], axis=1)
        images = {}
        for cam, msgs in img_msgs.items():
            idx = np.searchsorted(img_times[cam], ticks, side="right") - 1
            decoded: dict[int, np.ndarray] = {}
            for i in np.unique(idx):
                _, conn, raw = msgs[i]
                where = f"{bag}: episode {bag.name}: {topics.images[cam]}"
                decoded[int(i)] = message_image(reader.deserialize(raw, conn.msgtype), conn.msgtype, where)
            shapes = {f.shape for f in decoded.values()}
            if len(shapes) > 1:
                raise UserError(f"{bag}: episode {bag.name}: {topics.images[cam]}: frame sizes differ {sorted(shapes)}")
            images[cam] = resize_frames(np.stack([decoded[int(i)] for i in idx]), options.image_size)
        series = {topics.state: ts, topics.action: ta, **{topics.images[c]: t for c, t in img_times.items()}}
        origin = int(min(t[0] for t in series.values()))
        end = int(max(t[-1] for t in series.values()))
        timing = {topic: topic_timing(t, origin, end, options.max_gap, ticks) for topic, t in series.items()}
        problems = timing_problems(timing, (topics.state, topics.action), n, options.max_gap)
        if problems:
            log(f"warning: {bag}: episode {bag.name}: {problems}")
        task = bag_task(reader)
        meta = {"episode": bag.name, "source_file": str(bag), "start_ns": int(t0), "recording_start_ns": origin,
                "topics": timing, **({"timing_warning": problems} if problems else {}),
                **({"bag_task": task} if task else {})}
        ep = Episode(states, actions, images, options.task or task or "", meta)
        return BagEpisode(ep, state_names, action_names, fps, task), topics
    finally:
        reader.close()


def open_rosbag(path: Path, options: IngestSettings) -> SourceData:
    """Open a bag or a folder of bags; the first bag fixes topics, names and the clock rate."""
    bags = bag_paths(path)
    first, topics = read_bag(bags[0], options)
    fps_from = "fps setting" if options.fps is not None else f"median message period of {topics.action} in {bags[0].name}"
    if options.fps is None:
        options = IngestSettings(**{**vars(options), "fps": first.fps})
    meta: dict[str, Any] = {
        "format": "rosbag", "source_file": str(path), "bags": [str(b) for b in bags],
        "topics": {"state": topics.state, "action": topics.action, "images": topics.images},
        "fps": first.fps, "fps_from": fps_from,
        "max_gap_s": options.max_gap, "action_interp": options.action_interp,
        "resampling": ("state: linear interpolation; action: "
                       + ("zero-order hold (latest command at or before tick)" if options.action_interp == "zoh"
                          else "linear interpolation")
                       + "; images: latest at or before tick"),
    }
    return SourceData(
        format="rosbag", fps=first.fps, state_names=first.state_names, action_names=first.action_names,
        cameras=list(topics.images), task=options.task or first.task or "",
        episodes=_episodes(first, bags, topics, options), meta=meta,
    )


def _episodes(first: BagEpisode, bags: list[Path], topics: Topics, options: IngestSettings) -> Iterator[Episode]:
    yield first.episode
    for bag in bags[1:]:
        ep, _ = read_bag(bag, options, topics)
        if ep.state_names != first.state_names or ep.action_names != first.action_names:
            raise UserError(f"{bag}: episode {bag.name}: {topics.state}: names differ from the first bag's")
        yield ep.episode
