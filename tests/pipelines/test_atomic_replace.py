"""``--force`` replacement under kill -9 at each of its steps (``GCL_FAULT_POINT``, gcl.files.fault_point):
the target holds the old artifact or the new one, never neither, and no lock file is left beside it."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from gcl.errors import FAULT_ENV
from gcl.files import lock_path

# builds the stage "demo" with settings {"value": N} into TARGET; EXCHANGE=0 takes the two-rename path
SCRIPT = """
import sys
from pathlib import Path
import gcl.files
from gcl.pipelines.cache import StageSpec, run_stage
gcl.files.EXCHANGE = sys.argv[3] == "1"
value = int(sys.argv[2])
def build(work):
    work.mkdir()
    (work / "value.txt").write_text(str(value))
    return {"value": value}
run_stage(StageSpec("demo", {"value": value}), Path(sys.argv[1]), build, force=True)
"""


def _build(target: Path, value: int, exchange: bool, fault: str | None = None) -> int:
    env = {k: v for k, v in os.environ.items() if k != FAULT_ENV}
    if fault:
        env[FAULT_ENV] = fault
    return subprocess.run([sys.executable, "-c", SCRIPT, str(target), str(value), "1" if exchange else "0"],
                          env=env, capture_output=True, text=True, timeout=120).returncode


def _value(target: Path) -> int:
    manifest = json.loads((target / "manifest.json").read_text())
    value = int((target / "value.txt").read_text())
    assert manifest["summary"]["value"] == value  # whole: the manifest and the file of one artifact
    return value


@pytest.mark.parametrize(("exchange", "fault"), [(True, "replace:swapped"), (True, "replace:installed"),
                                                  (False, "replace:aside"), (False, "replace:installed")])
def test_force_replacement_killed_leaves_old_or_new(tmp_path: Path, exchange: bool, fault: str) -> None:
    target = tmp_path / "art"
    assert _build(target, 1, exchange) == 0
    assert _build(target, 2, exchange, fault) == -signal.SIGKILL
    if fault == "replace:aside":  # killed between the two renames: the old one waits aside, put back first
        assert not target.exists() and [p.name for p in tmp_path.iterdir() if p.name.startswith(".art.old-")]
    else:
        assert _value(target) == 2
    assert _build(target, 3, exchange) == 0  # the next run recovers, replaces and sweeps
    assert _value(target) == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["art"]
    assert not lock_path(target).exists()


def test_recovered_aside_is_the_old_artifact(tmp_path: Path) -> None:
    target = tmp_path / "art"
    assert _build(target, 1, False) == 0
    assert _build(target, 2, False, "replace:aside") == -signal.SIGKILL
    script = ("import sys; from pathlib import Path; from gcl.files import recover_aside, target_lock\n"
              "with target_lock(Path(sys.argv[1])): recover_aside(Path(sys.argv[1]), \"manifest.json\")")
    subprocess.run([sys.executable, "-c", script, str(target)], check=True, timeout=60)
    assert _value(target) == 1


def test_cli_force_killed_after_swap(tmp_path: Path) -> None:
    out = tmp_path / "demos"
    cli = [sys.executable, "-m", "gcl.cli.main", "ingest", "--generate", "nav2d", "--output", str(out)]
    assert subprocess.run([*cli, "--episodes", "2"], capture_output=True, timeout=300).returncode == 0
    env = {**os.environ, FAULT_ENV: "replace:swapped"}
    killed = subprocess.run([*cli, "--episodes", "3", "--force"], capture_output=True, timeout=300, env=env)
    assert killed.returncode == -signal.SIGKILL
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["total_episodes"] == 3  # the new dataset is in place
    assert not any(p.name.endswith(".lock") for p in tmp_path.rglob("*"))
