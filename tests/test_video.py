"""Same episodes written twice → byte-identical mp4 files and identical decoded frames.

libx264's nondeterminism comes from uninitialised heap memory, so each write runs in its own
process with a different ``MALLOC_PERTURB_`` (glibc fills fresh allocations with that byte):
without ``reproducible_h264`` the two videos differ.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gcl.datasets.reader import load_dataset

WRITER = r"""
import sys
import numpy as np
from gcl.datasets.schema import Episode
from gcl.datasets.writer import DatasetSpec, write_dataset

root, streaming = sys.argv[1], sys.argv[2] == "1"
rng = np.random.default_rng(0)
yy, xx = np.mgrid[:84, :84]
episodes = []
for e, T in enumerate((24, 20, 22)):
    t = np.arange(T)[:, None, None]
    blob = 255 * np.exp(-((xx - 20 - t) ** 2 + (yy - 42 - 12 * np.sin(t / 5 + e)) ** 2) / 120.0)
    frames = np.stack([blob, 0.5 * blob, 60 + 40 * np.sin(xx / 7.0 + t / 3)], -1)
    frames = np.clip(frames + rng.normal(0, 6, frames.shape), 0, 255).astype(np.uint8)
    episodes.append(Episode(rng.normal(size=(T, 3)), rng.normal(size=(T, 2)), {"front": frames}, f"task {e}"))
write_dataset(root, episodes, DatasetSpec("local/repro", 20, "task", ["s0", "s1", "s2"], ["u0", "u1"], ["front"]),
              streaming=streaming)
"""


def _write(root: Path, perturb: int, streaming: bool) -> None:
    env = dict(os.environ, MALLOC_PERTURB_=str(perturb))
    subprocess.run([sys.executable, "-c", WRITER, str(root), "1" if streaming else "0"],
                   env=env, check=True, capture_output=True, timeout=300)


@pytest.mark.parametrize("streaming", [False, True])
def test_same_episodes_give_identical_videos(tmp_path, streaming):
    roots = [tmp_path / "a", tmp_path / "b"]
    for root, perturb in zip(roots, (7, 201), strict=True):
        _write(root, perturb, streaming)
    videos = [sorted(r.glob("videos/**/*.mp4")) for r in roots]
    assert [p.relative_to(roots[0]) for p in videos[0]] == [p.relative_to(roots[1]) for p in videos[1]]
    assert videos[0]
    for a, b in zip(*videos, strict=True):
        assert a.read_bytes() == b.read_bytes(), a.relative_to(roots[0])
    decoded = [load_dataset(r).load_frames("front") for r in roots]
    assert len(decoded[0]) == 3
    for x, y in zip(*decoded, strict=True):
        np.testing.assert_array_equal(x, y)


def test_write_video_is_reproducible_and_pads_odd_sizes(tmp_path) -> None:
    import av
    import numpy as np

    from gcl.video import write_video

    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 255, size=(33, 47, 3), dtype=np.uint8) for _ in range(12)]
    a, b = tmp_path / "a.mp4", tmp_path / "b.mp4"
    assert write_video(a, frames, fps=10) == a
    write_video(b, iter(frames), fps=10)
    assert a.read_bytes() == b.read_bytes()
    with av.open(str(a)) as container:
        decoded = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
    assert len(decoded) == 12 and decoded[0].shape == (34, 48, 3)
    assert not list(tmp_path.glob(".*tmp*"))
