"""ROS1 ``.bag`` and ROS2 (sqlite3, mcap) bags through rosbags' AnyReader.

One bag (file or ROS2 folder) is one episode; a folder of bags is many. Topics arrive at
their own rates with jitter, so everything is resampled onto one clock at ``fps`` (default:
the action topic's mean rate, rounded to an integer as LeRobot stores fps): state and action
by linear interpolation, images by the latest frame at or before each tick. The clock runs
from the latest first message of the used topics to the earliest last numeric message.
Times are the bag's receive times.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gcl.datasets.lerobot_io import Episode
from gcl.datasets.options import IngestSettings
from gcl.datasets.sources.base import SourceData, resize_frames
from gcl.datasets.sources.ros_messages import (
    ACTION_TYPES, IMAGE_TYPES, STATE_TYPES, message_image, message_vector, vector_layout,
)
from gcl.errors import UserError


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
    """One bag read and resampled: the episode plus the names and rates it implies."""

    episode: Episode
    state_names: list[str]
    action_names: list[str]
    fps: float
    rates: dict[str, float]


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


def _rate(times: np.ndarray) -> float:
    return (len(times) - 1) / ((times[-1] - times[0]) * 1e-9) if times[-1] > times[0] else 0.0


def read_bag(bag: Path, options: IngestSettings, topics: Topics | None = None) -> tuple[BagEpisode, Topics]:
    """Read one bag into one resampled episode (see module docstring for the clock)."""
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
        rate = _rate(ta)
        fps = float(max(1, round(options.fps or rate)))
        t0 = max([ts[0], ta[0]] + [m[0][0] for m in img_msgs.values()])
        t1 = min(ts[-1], ta[-1])
        if t1 < t0:
            raise UserError(f"{bag}: episode {bag.name}: topics: the state, action and image topics do not overlap in time")
        n = int(np.floor((t1 - t0) * 1e-9 * fps + 1e-6)) + 1
        ticks = t0 + np.round(np.arange(n) * 1e9 / fps).astype(np.int64)
        rel = lambda t: (t - t0) * 1e-9  # noqa: E731  (seconds from the clock's start)
        states = np.stack([np.interp(rel(ticks), rel(ts), xs[:, j]) for j in range(xs.shape[1])], axis=1)
        actions = np.stack([np.interp(rel(ticks), rel(ta), us[:, j]) for j in range(us.shape[1])], axis=1)
        images = {}
        for cam, msgs in img_msgs.items():
            times = np.asarray([m[0] for m in msgs], dtype=np.int64)
            idx = np.searchsorted(times, ticks, side="right") - 1
            decoded: dict[int, np.ndarray] = {}
            for i in np.unique(idx):
                _, conn, raw = msgs[i]
                where = f"{bag}: episode {bag.name}: {topics.images[cam]}"
                decoded[int(i)] = message_image(reader.deserialize(raw, conn.msgtype), conn.msgtype, where)
            shapes = {f.shape for f in decoded.values()}
            if len(shapes) > 1:
                raise UserError(f"{bag}: episode {bag.name}: {topics.images[cam]}: frame sizes differ {sorted(shapes)}")
            images[cam] = resize_frames(np.stack([decoded[int(i)] for i in idx]), options.image_size)
        rates = {topics.state: _rate(ts), topics.action: rate}
        rates.update({topics.images[c]: _rate(np.asarray([m[0] for m in msgs])) for c, msgs in img_msgs.items()})
        meta = {"episode": bag.name, "source_file": str(bag), "start_ns": int(t0), "rates_hz": rates,
                "messages": {topics.state: len(ts), topics.action: len(ta),
                             **{topics.images[c]: len(m) for c, m in img_msgs.items()}}}
        ep = Episode(states, actions, images, "", meta)
        return BagEpisode(ep, state_names, action_names, fps, rates), topics
    finally:
        reader.close()


def open_rosbag(path: Path, options: IngestSettings) -> SourceData:
    """Open a bag or a folder of bags; the first bag fixes topics, names and the clock rate."""
    bags = bag_paths(path)
    first, topics = read_bag(bags[0], options)
    if options.fps is None:
        options = IngestSettings(**{**vars(options), "fps": first.fps})
    meta: dict[str, Any] = {
        "format": "rosbag", "source_file": str(path), "bags": [str(b) for b in bags],
        "topics": {"state": topics.state, "action": topics.action, "images": topics.images},
        "fps": first.fps, "resampling": "state/action: linear interpolation; images: latest at or before tick",
    }
    return SourceData(
        format="rosbag", fps=first.fps, state_names=first.state_names, action_names=first.action_names,
        cameras=list(topics.images), task=options.task or path.stem,
        episodes=_episodes(first, bags, topics, options), meta=meta,
    )


def _episodes(first: BagEpisode, bags: list[Path], topics: Topics, options: IngestSettings) -> Iterator[Episode]:
    yield first.episode
    for bag in bags[1:]:
        ep, _ = read_bag(bag, options, topics)
        if ep.state_names != first.state_names or ep.action_names != first.action_names:
            raise UserError(f"{bag}: episode {bag.name}: {topics.state}: names differ from the first bag's")
        yield ep.episode
