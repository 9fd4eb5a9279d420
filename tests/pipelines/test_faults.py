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

import numpy as np
import pytest

from gcl.pipelines import stages
from gcl.pipelines.config import stage_settings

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
    assert sorted(p.name for p in tiny_disk.iterdir()) == []  # no partial folder, no lock file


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
    demos = stages.ingest(stage_settings("ingest", {"generate": "nav2d", "episodes": 2}), tmp_path / "demos").path
    run = stages.train(stages.train_settings({"task": "nav2d", "iterations": 1, "ioc_steps": 2, "conditions": [0, 1],
                                              "gps": {"conditions": 0}}, demos), demos, tmp_path / "run").path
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


def test_a_c_step_with_no_pd_solution_toward_the_global_policy_steps_toward_q_k() -> None:
    """MDGPS: where no η gives a PD backward pass toward π̄_θ, the condition's step is bounded toward
    its own q_k instead, once (the dynamics prior sees the samples once), and the result says so;
    where no step toward q_k has one either, q_k is kept."""
    from gcl.envs import get_task
    from gcl.algorithms.policy_step import new_local_controller, random_initial_controller, update_controller
    from gcl.algorithms.rollouts import SampleRequest, rollout_seeds, sample_batch
    from gcl.algorithms.settings import TrainSettings
    from gcl.policy import CostExpansion, NoPositiveDefiniteStep

    task = get_task("nav2d")
    cond = task.conditions("train")[0]
    settings = TrainSettings(task="nav2d")
    q0 = random_initial_controller(task, cond, settings.init, None)
    samples = sample_batch(task, [SampleRequest(cond, q0, rollout_seeds(5, 0, 0, 0))], None)[0]

    class Quadratic:  # c = ½‖z‖² + ½·0.1‖u‖², expanded about the samples' mean
        def expand(self, Z: np.ndarray, U: np.ndarray) -> CostExpansion:
            T, dX, dU = Z.shape[1], Z.shape[2], U.shape[2]
            x, u = Z.mean(axis=0), U.mean(axis=0)
            return CostExpansion(x, u, 0.5 * (x * x).sum(1) + 0.05 * (u * u).sum(1), x.copy(), 0.1 * u,
                                 np.broadcast_to(np.eye(dX), (T, dX, dX)).copy(),
                                 np.broadcast_to(0.1 * np.eye(dU), (T, dU, dU)).copy(), np.zeros((T, dU, dX)))

    pol = new_local_controller(cond, q0, settings.traj_opt, settings.dynamics_prior, seed=0)
    real_update, references = pol.optimizer.update, []

    def update(*args, reference=None):
        references.append(reference)
        if reference is not None:
            raise NoPositiveDefiniteStep("trajectory update: Q_uu: no positive-definite solution")
        return real_update(*args, reference=reference)

    pol.optimizer.update = update
    step = update_controller(pol, Quadratic(), samples, reference=q0)
    assert step["kl_bound"] == "previous" and len(references) == 2 and references[1] is None
    assert pol.prior.n_updates == 1 and pol.controller is not q0
    plain = new_local_controller(cond, q0, settings.traj_opt, settings.dynamics_prior, seed=0)
    assert update_controller(plain, Quadratic(), samples, reference=q0)["kl_bound"] == "global"
    # no PD step toward either: the controller is kept for this iteration, and the run goes on
    pol.optimizer.update = lambda *a, reference=None: (_ for _ in ()).throw(NoPositiveDefiniteStep("no PD step"))
    before, eta = pol.controller, pol.optimizer.eta
    for ref in (q0, None):
        step = update_controller(pol, Quadratic(), samples, reference=ref)
        assert step["kl_bound"] == "none" and step["kl"] == 0.0 and np.isfinite(step["predicted_cost"])
        assert pol.controller is before and pol.optimizer.eta == eta
