"""Rollout workers (issue 19): the same run, bit for bit, in this process, in worker processes and on
Ray actors; resume across worker counts; failures in a worker come back as one line."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from gcl import config
from gcl.envs import get_task
from gcl.errors import UserError
from gcl.files import read_arrays
from gcl.algorithms import gcl_loop
from gcl.pipelines import run_dir, stages
from gcl.pipelines.checkpoint import load_latest_checkpoint
from gcl.pipelines.config import EvalSettings, stage_settings
from gcl.pipelines.evaluate import evaluate
from gcl.algorithms.executor import LocalPool, open_executor
from gcl.processes import WorkerProcess
from gcl.pipelines.generate import generate_demos
from gcl.pipelines.trainer import train

# nav2d, two conditions sharing one cost, two iterations
TINY = {"task": "nav2d", "conditions": [0, 1], "init": {"source": "random"}, "iterations": 2,
        "samples_per_iter": 3, "ioc_steps": 10, "seed": 5, "gps": {"conditions": 0, "hidden": [64, 64], "steps": 100}}


def tiny(**over) -> object:
    return stage_settings("train", config.merge(TINY, over))


@pytest.fixture(scope="module")
def nav_demos(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("demos") / "nav2d"
    generate_demos("nav2d", 4, root, seed=0)
    return root


@pytest.fixture(scope="module")
def in_process(nav_demos: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """TINY with --workers 1: every rollout in this process."""
    work = tmp_path_factory.mktemp("runs") / "workers1"
    train(tiny(workers=1), nav_demos, None, work)
    return work


def _run_arrays(run: Path) -> dict[str, np.ndarray]:
    arrays = {f"controllers/{k}": v for k, v in read_arrays(run / run_dir.CONTROLLERS).items()}
    for path in sorted(run.glob("**/*.safetensors")):
        arrays |= {f"{path.relative_to(run)}/{k}": v for k, v in read_arrays(path).items()}
    return arrays


def assert_same_run(a: Path, b: Path) -> None:
    """Identical history.json, controllers and every other weight file."""
    assert json.loads((a / run_dir.HISTORY_JSON).read_text()) == json.loads((b / run_dir.HISTORY_JSON).read_text())
    xa, xb = _run_arrays(a), _run_arrays(b)
    assert sorted(xa) == sorted(xb)
    for key in xa:
        assert np.array_equal(xa[key], xb[key]), key


def test_two_worker_processes_give_the_run_of_one(nav_demos: Path, in_process: Path, tmp_path: Path) -> None:
    train(tiny(workers=2), nav_demos, None, tmp_path / "workers2")
    assert_same_run(in_process, tmp_path / "workers2")
    history = json.loads((in_process / "history.json").read_text())
    assert history[0]["samples"] == 3 and len(history[0]["conditions"]) == 2
    # another seed draws other rollouts: the runs above are equal for a reason
    train(tiny(workers=2, seed=6, iterations=1), nav_demos, None, tmp_path / "seed6")
    other = json.loads((tmp_path / "seed6" / "history.json").read_text())
    assert other[0]["true_cost"] != history[0]["true_cost"]


def test_the_baselines_fixed_samples_are_drawn_by_the_workers_too(nav_demos: Path, tmp_path: Path) -> None:
    """relent samples q_k and the fixed q_0 (two sample batches per condition)."""
    settings = dict(ioc={"method": "relent"}, conditions=[0], iterations=1)
    train(tiny(workers=1, **settings), nav_demos, None, tmp_path / "one")
    train(tiny(workers=2, **settings), nav_demos, None, tmp_path / "two")
    assert_same_run(tmp_path / "one", tmp_path / "two")


class _Killed(RuntimeError):
    """Stands in for a kill right after the sampling of an iteration."""


def test_a_run_killed_with_two_workers_resumes_with_one_to_the_same_result(
        nav_demos: Path, in_process: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    work = tmp_path / "killed"
    real = gcl_loop.sample_batch
    calls = {"n": 0}

    def sample_then_die(*args, **kwargs):
        samples = real(*args, **kwargs)
        calls["n"] += 1
        if calls["n"] == 2:  # inside iteration 2, after its rollouts
            raise _Killed("killed")
        return samples

    with monkeypatch.context() as m:
        m.setattr(gcl_loop, "sample_batch", sample_then_die)
        with pytest.raises(_Killed):
            train(tiny(workers=2), nav_demos, None, work)
    assert load_latest_checkpoint(work)[0] == 1
    train(tiny(workers=1), nav_demos, None, work, resume=True)  # the worker count is not part of the run
    assert_same_run(in_process, work)


def test_a_local_ray_cluster_of_two_cpus_runs_the_same_train_and_eval(nav_demos: Path, in_process: Path,
                                                                      tmp_path: Path) -> None:
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, logging_level="error", log_to_driver=False)
    try:
        train(tiny(ray_address="local"), nav_demos, None, tmp_path / "ray")
        assert ray.is_initialized()  # a cluster the caller started is left to the caller
        eval_ray = evaluate(EvalSettings(rollouts=2, ray_address="local"), tmp_path / "ray", tmp_path / "eval_ray")
    finally:
        ray.shutdown()
    assert_same_run(in_process, tmp_path / "ray")
    eval_local = evaluate(EvalSettings(rollouts=2, workers=1), in_process, tmp_path / "eval_local")
    assert eval_ray["true_cost"] == eval_local["true_cost"]
    report = json.loads((tmp_path / "eval_ray" / "report.json").read_text())
    assert all(len(r["per_condition"]) == 2 for r in report["records"])


def test_ray_shares_the_jobs_with_this_process_and_its_actors_join_once_up() -> None:
    """Ray starts in the background: the first jobs run here at once, an actor takes jobs once it is
    up, the results stay in job order, and close ends the Ray it started."""
    ray = pytest.importorskip("ray")
    from gcl.algorithms.executor import RayPool

    me = os.getpid()
    pool = RayPool("local", 2, share=True)
    try:
        assert pool.map(os.getpid, [()] * 3) == [me] * 3  # ray.init takes seconds: nothing waits for it
        for _ in range(120):  # maps until the actor has come up and taken one of the jobs
            pids = pool.map(os.getpid, [()] * 4)
            if set(pids) != {me}:
                break
            time.sleep(0.25)
        assert len(pids) == 4 and len(set(pids) - {me}) == 1
        assert pool.map(divmod, [(7, 2), (9, 4), (5, 5)]) == [(3, 1), (2, 1), (1, 0)]
    finally:
        pool.close()
    assert not ray.is_initialized()


def test_the_worker_settings_are_checked_and_left_out_of_the_stage_key(nav_demos: Path) -> None:
    with pytest.raises(UserError, match=r"train.ray_address: 'my cluster': expected local, auto") as err:
        tiny(ray_address="my cluster")
    assert "\n" not in str(err.value)
    with pytest.raises(UserError, match="train.workers: must be >= 1"):
        tiny(workers=0)
    keys = {stages.plan_train(stages.train_settings({**TINY, **over}, nav_demos), nav_demos).spec.key()
            for over in ({}, {"workers": 2}, {"ray_address": "auto", "workers": 8})}
    assert len(keys) == 1


def test_a_failure_in_a_worker_is_the_same_one_line_error_here() -> None:
    with LocalPool(2) as pool:
        with pytest.raises(UserError, match=r"^task: 'nav3d' is not one of nav2d") as err:
            pool.map(get_task, [("nav2d",), ("nav3d",), ("nav2d",)])
        assert "\n" not in str(err.value)
        pids = pool.map(os.getpid, [()] * 4)  # the pool goes on after a failed job
        assert len(set(pids)) == 2 and os.getpid() not in pids


def test_a_killed_worker_is_replaced() -> None:
    with LocalPool(1) as pool:
        (pid,) = pool.map(os.getpid, [()])
        os.kill(pid, signal.SIGKILL)
        (again,) = pool.map(os.getpid, [()])  # a fresh worker runs the job (tests/pipelines/test_worker_faults.py)
        assert again != pid


def test_a_sharing_pool_runs_jobs_here_and_on_its_workers() -> None:
    with LocalPool(2, share=True) as pool:
        pids = pool.map(os.getpid, [()] * 6)  # the worker is handed the first job, this process the next
        assert len(set(pids)) == 2 and os.getpid() in pids
        with pytest.raises(UserError, match=r"^task: 'nav3d'"):
            pool.map(get_task, [("nav3d",)] * 4)  # failing here or there, the same error


def test_a_large_message_reaches_a_busy_worker_without_waiting_for_its_job(tmp_path: Path) -> None:
    """The worker reads its socket while a job runs: a send bigger than the socket's buffer (a setup
    with an encoder's weights, sent while the worker is still on an earlier job) returns at once, so
    the parent is never stalled behind a job."""
    go = tmp_path / "go"
    worker = WorkerProcess()
    try:
        # the first job ends only once ``go`` exists, and ``go`` is made only after the big send returns
        worker.send(subprocess.run, ["sh", "-c", f"while [ ! -e '{go}' ]; do sleep 0.02; done"])
        watchdog = threading.Timer(120.0, go.touch)  # a parent stalled by the send: unblock, then fail
        watchdog.start()
        worker.send(len, bytes(8 << 20))
        stalled = not watchdog.is_alive() or go.exists()
        watchdog.cancel()
        go.touch()
        assert worker.receive().returncode == 0 and worker.receive() == 8 << 20
        assert not stalled
    finally:
        worker.close()


def test_one_worker_runs_in_this_process() -> None:
    with open_executor(1) as executor:
        assert executor.map(os.getpid, [(), ()]) == [os.getpid()] * 2


@pytest.mark.slow
def test_a_dataset_task_is_rebuilt_in_the_workers(tmp_path: Path) -> None:
    """A task built from a robomimic file: a worker rebuilds the env from the spec and the model
    files' text alone (the folder they came from is gone), and its rollout is this process's."""
    from gcl.pipelines.dataset_task import build_dataset_task, dataset_source
    from gcl.algorithms.rollouts import SampleRequest, rollout_seeds, sample_batch
    from gcl.policy import init_random_controller

    from gcl.pipelines.lift_file import make_lift_file

    make_lift_file(tmp_path / "lift.hdf5", demos=3, valid=1, seed=0, image_size=32)
    ds = stages.ingest(stage_settings("ingest", {}), tmp_path / "ds", source=tmp_path / "lift.hdf5").path
    task = build_dataset_task(ds, dataset_source(ds), (), 8, tmp_path / "task" / "models").task
    cond = task.conditions("train")[1]
    x0 = task.make_env(cond).reset()
    controller = init_random_controller(x0, task.dU, task.horizon, 0.1)
    request = [SampleRequest(cond, controller, rollout_seeds(1, 7, 0, cond.index))]
    here = sample_batch(task, request)[0]
    with LocalPool(1) as pool:
        setup = pool.setup_for(task)
        setup.recipe  # the models' text is read now
        shutil.rmtree(tmp_path / "task")
        there = sample_batch(task, request, executor=pool)[0]
    assert np.array_equal(here.X, there.X) and np.array_equal(here.U, there.U)
    assert np.array_equal(here.rewards, there.rewards) and here.rewards.shape == (1, task.horizon - 1)


@pytest.mark.slow
def test_a_vision_run_on_reach_visual_is_the_same_with_two_workers(tmp_path: Path) -> None:
    """Each worker holds its own simulator and its own copy of the encoder."""
    from gcl.perception import FeatureSettings
    from gcl.pipelines.features import extract_features

    demos, features = tmp_path / "demos", tmp_path / "features"
    generate_demos("reach_visual", 2, demos, seed=0, image_size=(32, 32))
    extract_features(demos, features, FeatureSettings(autoencoder={"points": 4}, training={"epochs": 1}, seed=0))
    raw = {"task": "reach_visual", "conditions": [0, 1], "iterations": 1, "samples_per_iter": 2, "ioc_steps": 5}
    train(stage_settings("train", raw | {"workers": 1}), demos, features, tmp_path / "one")
    train(stage_settings("train", raw | {"workers": 2}), demos, features, tmp_path / "two")
    assert json.loads((tmp_path / "one" / "run.json").read_text())["vision"]
    assert_same_run(tmp_path / "one", tmp_path / "two")
