"""Settings of the ``ingest`` stage (one field per ``gcl-pipeline ingest`` flag)."""

from __future__ import annotations

from dataclasses import dataclass

from gcl.errors import UserError

FORMATS = ("auto", "robosuite", "robomimic", "rosbag", "lerobot")
DEFAULT_IMAGE_SIZE = (84, 84)


@dataclass
class IngestOptions:
    """What to read and how to write it; ``None`` means the source's own value or the default."""

    format: str = "auto"
    repo_id: str | None = None
    task: str | None = None
    fps: float | None = None
    cameras: list[str] | None = None
    image_size: tuple[int, int] | None = None
    state_topic: str | None = None
    action_topic: str | None = None
    image_topics: list[str] | None = None
    generate: str | None = None
    episodes: int | None = None
    seed: int = 0
    keep_failures: bool = False
    workers: int | None = None
    fast_render: bool = True

    def __post_init__(self) -> None:
        if self.format not in FORMATS:
            raise UserError(f"ingest: format {self.format!r} is not one of {', '.join(FORMATS)}")
        if self.image_size is not None:
            h, w = (int(v) for v in self.image_size)
            if h <= 0 or w <= 0 or h % 2 or w % 2:
                raise UserError(f"ingest: image_size {h}x{w}: height and width must be positive and even (h264)")
            self.image_size = (h, w)
        if self.episodes is not None and self.episodes <= 0:
            raise UserError(f"ingest: episodes {self.episodes}: must be positive")
        if self.workers is not None and self.workers <= 0:
            raise UserError(f"ingest: workers {self.workers}: must be positive")
        if self.fps is not None and self.fps <= 0:
            raise UserError(f"ingest: fps {self.fps}: must be positive")
