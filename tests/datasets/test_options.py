"""IngestOptions refuse impossible settings with one line; format detection needs no flags."""

from __future__ import annotations

import pytest

from gcl.datasets import IngestOptions, detect_format, ingest
from gcl.errors import UserError


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"format": "zip"}, "ingest: format 'zip' is not one of auto, robosuite, robomimic, rosbag, lerobot"),
        ({"image_size": (33, 32)}, "ingest: image_size 33x32: height and width must be positive and even (h264)"),
        ({"episodes": 0}, "ingest: episodes 0: must be positive"),
        ({"fps": -1.0}, "ingest: fps -1.0: must be positive"),
    ],
)
def test_bad_options(kwargs, message):
    with pytest.raises(UserError) as err:
        IngestOptions(**kwargs)
    assert str(err.value) == message


def test_nothing_to_ingest_and_unknown_folder(tmp_path):
    with pytest.raises(UserError, match="ingest: input: give an INPUT file or folder, or --generate TASK"):
        ingest(None, tmp_path / "out", IngestOptions())
    (tmp_path / "empty").mkdir()
    with pytest.raises(UserError, match="empty: input: folder is neither a LeRobot dataset nor bags"):
        detect_format(tmp_path / "empty")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty"]
