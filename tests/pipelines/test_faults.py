"""Faults of the machine, not of the input: a full disk is one line; workers never outlive a killed
parent. Real processes, a real (tiny) filesystem."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gcl.pipelines import stages

CLI = [sys.executable, "-m", "gcl.cli.main"]


@pytest.fixture()
def tiny_disk(tmp_path):
    """A 48 KiB tmpfs (root only: skipped where mounting is not allowed)."""
    mount = tmp_path / "tiny"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=48k", "tmpfs", str(mount)], capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.decode().strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def test_a_full_disk_is_one_line_and_leaves_nothing(tiny_disk) -> None:
    done = subprocess.run(CLI + ["ingest", "--generate", "nav2d", "--episodes", "3", "--output", str(tiny_disk / "ds")],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 1
    lines = [line for line in done.stderr.splitlines() if line.strip() and not line.startswith(("built", "\r"))]
    errors = [line for line in lines if "gcl-pipeline: error" in line]
    assert errors == ["gcl-pipeline: error: ingest: no space left on the device; nothing half-written was left in place"]
    assert "Traceback" not in done.stderr
    assert sorted(p.name for p in tiny_disk.iterdir()) in ([], [".ds.lock"])  # no partial folder


def _children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(entry.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_eval_workers_exit_when_their_parent_is_killed(tmp_path) -> None:
    demos = stages.ingest({"generate": "nav2d", "episodes": 2}, tmp_path / "demos").path
    run = stages.train({"demos": demos, "task": "nav2d", "iterations": 1, "ioc_steps": 2, "conditions": [0, 1]},
                       tmp_path / "run").path
    proc = subprocess.Popen(CLI + ["eval", str(run), "--rollouts", "20000", "--output", str(tmp_path / "eval")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers: list[int] = []
    deadline = time.time() + 120
    while time.time() < deadline and len(workers) < 2:  # the pool's workers, one per condition
        time.sleep(0.5)
        workers = [c for c in _children(proc.pid) if "gcl.processes" in Path(f"/proc/{c}/cmdline").read_bytes()
                   .decode(errors="replace")]
    assert len(workers) >= 2, "eval did not start its worker pool"
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    deadline = time.time() + 30
    while time.time() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.5)
    left = [w for w in workers if _alive(w)]
    for w in left:
        os.kill(w, signal.SIGKILL)
    assert not left, f"workers {left} outlived their killed parent"
    shutil.rmtree(tmp_path / "eval", ignore_errors=True)
