"""Settings of the ``ingest`` stage (``[ingest]``; one flag per field of ``gcl-pipeline ingest``)."""

from __future__ import annotations

from dataclasses import dataclass

from gcl.config import SettingError, check, parse_image_size, setting

FORMATS = ("auto", "robosuite", "robomimic", "rosbag", "lerobot")
ACTION_INTERP = ("zoh", "linear")
DEFAULT_IMAGE_SIZE = (84, 84)


@dataclass
class IngestSettings:
    """What to read and how to write it; ``None`` means the source's own value or the default."""

    format: str = setting("auto", choices=FORMATS, help="input format (auto: recognised from the file itself)")
    repo_id: str | None = setting(None, metavar="ID", help="repo id written into the dataset (none: local/<name>)")
    task: str | None = setting(None, metavar="TEXT",
                               help="task text stored with every frame (none: the source's own task text)")
    fps: float | None = setting(None, above=0, high=10_000, metavar="F",
                                help="frame rate (bags: the resampling clock; none: the action topic's rate, "
                                "from its median message period)")
    cameras: list[str] | None = setting(None, flag="camera", repeat=True, metavar="NAME",
                                        help="camera to keep or render (repeatable)")
    image_size: tuple[int, int] | None = setting(None, parse=parse_image_size, metavar="HxW",
                                                 help=f"rendered or stored image size (none: "
                                                 f"{DEFAULT_IMAGE_SIZE[0]}x{DEFAULT_IMAGE_SIZE[1]} when rendering)")
    filter_key: str | None = setting(None, metavar="NAME",
                                     help="robomimic: keep only the demos of the file's mask NAME (mask/NAME: "
                                     "train, valid, 20_percent, ...)")
    state_topic: str | None = setting(None, metavar="T", help="bag topic with sensor_msgs/JointState")
    action_topic: str | None = setting(None, metavar="T",
                                       help="bag topic with Float64MultiArray, JointState or Twist actions")
    image_topics: list[str] | None = setting(None, flag="image_topic", repeat=True, metavar="T[=NAME]",
                                             help="bag image topic, optionally renamed to camera NAME (repeatable)")
    action_interp: str = setting("zoh", choices=ACTION_INTERP,
                                 help="bag actions on the clock: zoh holds the latest command sent (only values "
                                 "that were sent), linear interpolates between commands")
    max_gap: float = setting(0.5, above=0, high=3600, metavar="S",
                             help="bags: seconds between two messages of a topic (or from its last message to "
                             "the end) beyond which ingest warns and records a gap")
    generate: str | None = setting(None, metavar="TASK",
                                   help="generate demos with TASK's expert in simulation instead of reading INPUT")
    episodes: int | None = setting(None, low=1, high=100_000, metavar="N", help="number of generated episodes")
    conditions: int | None = setting(None, low=1, high=10_000, metavar="C",
                                     help="with --generate: training conditions to demonstrate on, round robin "
                                     "(none: the task's fixed ones; more: then fixed draws of its distribution)")
    seed: int = setting(0, help="random seed of generated demos")
    keep_failures: bool = setting(False, help="keep generated episodes that fail the task's success test")
    workers: int | None = setting(None, low=1, high=1024, help="rendering processes (none: one per core)")
    fast_render: bool = setting(True, help="render without MSAA, shadows and reflections (much faster on CPU)")

    def __post_init__(self) -> None:
        check(self)
        if self.filter_key is not None and self.generate:
            raise SettingError("filter_key", "selects demos of a robomimic file; generated demos have no masks")
        if self.image_size is not None and (self.image_size[0] % 2 or self.image_size[1] % 2):
            h, w = self.image_size
            raise SettingError("image_size", f"{h}x{w}: height and width must be even (h264)")
