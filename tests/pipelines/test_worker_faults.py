"""A worker process killed with SIGKILL mid-stage: its job runs again on a fresh worker, so train
and eval end as an undisturbed run does (weights byte for byte); a job that kills every worker it
is given ends the stage in one line. Kills come from outside or from ``GCL_FAULT_POINT=worker:job``
(gcl.errors.fault_point), real SIGKILLs of real processes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from gcl.algorithms.executor import RETRIES, LocalPool
from gcl.errors import FAULT_AFTER_ENV, FAULT_ENV, FAULT_ONCE_ENV
from gcl.files import read_arrays
from gcl.pipelines.generate import generate_demos
from gcl.processes import WorkerDied

CLI = [sys.executable, "-m", "gcl.cli.main"]
TRAIN = """seed = 5
[train]
task = "nav2d"
conditions = [0, 1]
iterations = 2
samples_per_iter = 3
ioc_steps = 10
[train.init]
source = "random"
[train.gps]
conditions = 0
hidden = [64, 64]
steps = 100
"""


def test_a_worker_killed_between_jobs_is_replaced() -> None:
    with LocalPool(2) as pool:
        pids = pool.map(os.getpid, [()] * 4)
        os.kill(pids[0], signal.SIGKILL)
        again = pool.map(os.getpid, [()] * 4)
        assert len(again) == 4 and pids[0] not in again and set(pids) & set(again)


def test_a_job_that_kills_every_worker_ends_in_one_line() -> None:
    with LocalPool(2) as pool:
        with pytest.raises(WorkerDied, match=rf"job 1 lost {RETRIES + 1} workers, so it is not tried again") as err:
            pool.map(_abort_second, [(0,), (1,), (2,)])
        assert "\n" not in str(err.value)
        assert pool.map(os.getpid, [()] * 2)  # the pool goes on with fresh workers


def _abort_second(i: int) -> int:
    if i == 1:
        os.abort()  # as a crash in C code ends a worker
    return i


@pytest.fixture(scope="module")
def demos(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("faults") / "nav2d"
    generate_demos("nav2d", 4, root, seed=0)
    return root


def _train(demos: Path, out: Path, workers: int, env: dict[str, str] | None = None,
           *extra: str) -> subprocess.CompletedProcess:
    out.parent.mkdir(parents=True, exist_ok=True)
    cfg = out.parent / "train.toml"
    cfg.write_text(TRAIN)
    return subprocess.run([*CLI, "train", "--config", str(cfg), "--demos", str(demos), "--output", str(out),
                           "--workers", str(workers), *extra], capture_output=True, text=True, timeout=600,
                          env={**{k: v for k, v in os.environ.items() if not k.startswith("GCL_FAULT")},
                               **(env or {})})


def _weights(run: Path) -> dict[str, bytes]:
    """Every weight file's bytes and the history (without timings)."""
    out = {str(p.relative_to(run)): p.read_bytes() for p in sorted(run.rglob("*.safetensors"))}
    history = json.loads((run / "history.json").read_text())
    out["history"] = json.dumps([{k: v for k, v in h.items() if "seconds" not in k} for h in history]).encode()
    assert out and all(read_arrays(run / p) is not None for p in out if p.endswith(".safetensors"))
    return out


@pytest.fixture(scope="module")
def reference(demos: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The undisturbed run (one worker: the worker count is not part of a run's result)."""
    out = tmp_path_factory.mktemp("reference") / "run"
    done = _train(demos, out, 1)
    assert done.returncode == 0, done.stderr
    return out


def test_a_rollout_worker_killed_mid_iteration_changes_nothing(demos: Path, reference: Path, tmp_path: Path) -> None:
    # the worker dies at its third job (iteration 1's sampling): killed, replaced, its batch drawn again
    fault = {FAULT_ENV: "worker:job", FAULT_AFTER_ENV: "2", FAULT_ONCE_ENV: str(tmp_path / "killed-once")}
    out = tmp_path / "b" / "run"
    hit = _train(demos, out, 2, fault)
    assert hit.returncode == 0, hit.stderr
    assert (tmp_path / "killed-once").exists()  # the kill happened
    assert "its job runs again on a fresh worker" in hit.stderr
    a, b = _weights(reference), _weights(out)
    assert sorted(a) == sorted(b)
    for name in a:
        assert a[name] == b[name], name
    again = _train(demos, out, 1, None, "--resume")  # a later --resume of the finished run: the same weights
    assert again.returncode == 0, again.stderr
    assert _weights(out) == b


def test_every_worker_dying_ends_train_in_one_line_and_resume_finishes_it(demos: Path, reference: Path,
                                                                         tmp_path: Path) -> None:
    out = tmp_path / "c" / "run"
    fault = {FAULT_ENV: "worker:job", FAULT_AFTER_ENV: "0"}  # every worker dies at its first job
    dead = _train(demos, out, 2, fault)
    assert dead.returncode == 1
    errors = [line for line in dead.stderr.splitlines() if "error" in line]
    assert len(errors) == 1 and "not tried again" in errors[0] and "Traceback" not in dead.stderr, dead.stderr
    done = _train(demos, out, 2, None, "--resume")
    assert done.returncode == 0, done.stderr
    assert _weights(out) == _weights(reference)


def _eval(run: Path, out: Path, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, "eval", str(run), "--output", str(out), "--workers", "2"], capture_output=True,
                          text=True, timeout=600,
                          env={**{k: v for k, v in os.environ.items() if not k.startswith("GCL_FAULT")},
                               **(env or {})})


def _report(folder: Path) -> dict:
    report = json.loads((folder / "report.json").read_text())
    return {k: v for k, v in report.items() if "seconds" not in k and k != "timings"}


def test_a_scoring_worker_killed_changes_no_score(reference: Path, tmp_path: Path) -> None:
    plain = _eval(reference, tmp_path / "e1")
    assert plain.returncode == 0, plain.stderr
    fault = {FAULT_ENV: "worker:job", FAULT_ONCE_ENV: str(tmp_path / "killed-once")}  # at its first condition
    hit = _eval(reference, tmp_path / "e2", fault)
    assert hit.returncode == 0, hit.stderr
    assert (tmp_path / "killed-once").exists() and "its job runs again on a fresh worker" in hit.stderr
    assert _report(tmp_path / "e1") == _report(tmp_path / "e2")


def test_a_ray_actor_killed_is_replaced() -> None:
    ray = pytest.importorskip("ray")
    from gcl.algorithms.executor import RayPool

    pool = RayPool("local", 2)
    try:
        pids = pool.map(os.getpid, [()] * 4)
        os.kill(pids[0], signal.SIGKILL)  # the actor's process, as the OOM killer ends it
        again = pool.map(os.getpid, [()] * 4)
        assert len(again) == 4 and pids[0] not in again
        with pytest.raises(RuntimeError, match=r"^Ray worker \d ended while it held a job: .*job 0 lost 3 workers, "
                                               r"so it is not tried again$") as err:
            pool.map(os.abort, [()])  # jobs go to actors by reference: a function they can import
        assert "\n" not in str(err.value)
    finally:
        pool.close()
        assert not ray.is_initialized()
