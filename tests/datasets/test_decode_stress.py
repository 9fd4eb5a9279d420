"""Decoding never hangs: many decodes, most of them leaving the decode loop before the end of the
file, in several real processes at once on a loaded machine, each under a timeout.

The conditions are those of the reported hang (``ingest REPO_ID --format lerobot``): torch and
torchvision imported, PyAV's Python log callback installed (as lerobot's writer and
``_quiet_libav`` do during an ingest), and whole-episode decoding that stops as soon as the last
wanted frame is out. With frame threading (``thread_type = "AUTO"``) this deadlocked in
``avcodec_free_context`` within a few decodes (PyAV issues 1849, 1861).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import moving_square

from gcl.datasets.reader import load_dataset
from gcl.datasets.schema import Episode
from gcl.datasets.writer import DatasetSpec, write_dataset

PROCESSES = 4  # on 2 cores: the decoders compete for the CPU
ROUNDS = 30  # decodes per process, 4 of every 5 stopping before the end of the file
TIMEOUT_S = 180  # a healthy process needs a few seconds; a hung one never ends

_WORKER = textwrap.dedent(
    """
    import sys
    import numpy as np
    import torch, torchvision  # noqa: F401  (part of the reported conditions)
    import av
    from gcl.datasets.reader import load_dataset

    av.logging.set_level(av.logging.ERROR)  # PyAV's Python log callback, as during an ingest
    root, rounds, seed = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    ds = load_dataset(root)
    n = len(ds.episodes)
    whole = ds.load_frames("front")
    rng = np.random.default_rng(seed)
    early = 0
    for r in range(rounds):
        if r % 5 == 4:
            wanted = list(range(n))  # to the end of the file
        else:
            wanted = sorted(rng.choice(n - 1, size=int(rng.integers(1, n - 1)), replace=False).tolist())
            early += 1  # the last episode is never wanted: the loop leaves before the end
        got = ds.load_frames("front", episodes=wanted)
        for e, frames in zip(wanted, got, strict=True):
            assert np.array_equal(frames, whole[e]), (r, e)
        print(r, flush=True)
    print(f"ok {rounds} decodes, {early} stopped early", flush=True)
    """
)


@pytest.fixture(scope="module")
def video_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Five episodes of 40 frames, 128x128, in one mp4 (lerobot's own writer)."""
    rng = np.random.default_rng(0)
    root = tmp_path_factory.mktemp("stress") / "ds"
    episodes = (Episode(rng.normal(size=(40, 3)), rng.normal(size=(40, 2)),
                        {"front": moving_square(40, 128, 128, phase=e)}, task="t") for e in range(5))
    write_dataset(root, episodes, DatasetSpec(repo_id="local/stress", fps=10, task_text="t", state_names=["a", "b", "c"],
                                              action_names=["u", "v"], cameras=["front"]))
    return root


def test_decoding_that_stops_early_never_hangs_in_concurrent_processes(video_dataset: Path, tmp_path: Path) -> None:
    assert len(load_dataset(video_dataset).episodes) == 5
    script = tmp_path / "worker.py"
    script.write_text(_WORKER)
    procs = [subprocess.Popen([sys.executable, str(script), str(video_dataset), str(ROUNDS), str(seed)],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
             for seed in range(PROCESSES)]
    deadline = time.monotonic() + TIMEOUT_S
    hung, outputs = [], []
    for proc in procs:
        try:
            out, _ = proc.communicate(timeout=max(1.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            out, _ = proc.communicate()
            hung.append(proc.pid)
        outputs.append(out)
    assert not hung, f"{len(hung)} of {PROCESSES} decoding processes hung; last lines: " + \
        " | ".join(o.strip().splitlines()[-1] if o.strip() else "" for o in outputs)
    for proc, out in zip(procs, outputs, strict=True):
        assert proc.returncode == 0, out
        assert f"ok {ROUNDS} decodes, {ROUNDS - ROUNDS // 5} stopped early" in out
