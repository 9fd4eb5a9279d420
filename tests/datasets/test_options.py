"""IngestSettings refuse impossible settings with one line; format detection needs no flags."""

from __future__ import annotations

import pytest

from gcl.datasets import IngestSettings, detect_format, ingest
from gcl.errors import UserError


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"format": "zip"}, "format: 'zip' is not one of auto, robosuite, robomimic, rosbag, lerobot"),
        ({"image_size": (33, 32)}, "image_size: 33x32: height and width must be even (h264)"),
        ({"image_size": (0, 32)}, "image_size: sides must be positive, got 0x32"),
        ({"episodes": 0}, "episodes: must be >= 1, got 0"),
        ({"episodes": 2.0}, "episodes: expected an integer, got 2.0"),
        ({"fps": -1.0}, "fps: must be > 0, got -1.0"),
        ({"fps": float("nan")}, "fps: must be a finite number, got nan"),
        ({"keep_failures": "no"}, "keep_failures: expected a boolean (true or false), got 'no'"),
    ],
)
def test_bad_options(kwargs, message):
    with pytest.raises(UserError) as err:
        IngestSettings(**kwargs)
    assert str(err.value) == message


def test_nothing_to_ingest_and_unknown_folder(tmp_path):
    with pytest.raises(UserError, match="ingest: input: give an INPUT file or folder, or --generate TASK"):
        ingest(None, tmp_path / "out", IngestSettings())
    (tmp_path / "empty").mkdir()
    with pytest.raises(UserError, match="empty: input: folder is neither a LeRobot dataset nor bags"):
        detect_format(tmp_path / "empty")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty"]
