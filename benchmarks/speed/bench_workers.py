"""Rollout workers (issue 19), side by side in one run:

1. reach_visual train (vision, 2 conditions, M rollouts each): wall time per iteration with
   ``--workers 1`` (in this process), 2, ... and with Ray (``--ray-address local``, its own
   in-process Ray), each run checked bit-identical to ``--workers 1``;
2. process start-up CPU before the first useful work: a stage process (imports, then the first
   cost update, whose Adam is ``torch.optim.Adam`` before and ``gcl.optim.Adam``
   after) and a worker (multiprocessing's spawn with torch imported at start, before; a
   ``gcl.processes.WorkerProcess``, after), each in fresh interpreters.

Writes benchmarks/results/bench_workers.json (gitignored).

    .venv/bin/python benchmarks/speed/bench_workers.py [--workers 1,2] [--iterations 3] [--samples 5] [--no-ray]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import gcl  # noqa: F401  (OSMesa, one BLAS thread)

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repo root, so that a script run by its path imports benchmarks.*
from benchmarks.common.bench_common import same_run  # noqa: E402

RESULTS = Path(__file__).resolve().parents[1] / "results"
DATA = RESULTS / "bench_workers_data"


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def prepare_data() -> tuple[Path, Path]:
    """reach_visual demos (2 conditions, 64x64) and a small trained encoder, made once."""
    from gcl.files import staged_directory
    from gcl.pipelines.config import stage_settings
    from gcl.pipelines.features import extract_features
    from gcl.pipelines.generate import generate_demos

    demos, features = DATA / "demos", DATA / "features"
    if not demos.exists():
        generate_demos("reach_visual", 2, demos, seed=0, image_size=(64, 64))
    if not features.exists():
        settings = stage_settings("features", {"autoencoder": {"points": 16}, "training": {"epochs": 10}, "seed": 0})
        with staged_directory(features) as target:  # complete or not at all
            extract_features(demos, target, settings)
    return demos, features


def timed_train(label: str, over: dict, iterations: int, samples: int, demos: Path, features: Path) -> dict:
    from gcl.pipelines.stages import train_settings
    from gcl.pipelines.trainer import train

    raw = {"task": "reach_visual", "conditions": [0, 1], "iterations": iterations, "samples_per_iter": samples,
           "ioc_steps": 100, "init": {"source": "demo"}, "traj_opt": {"kl_step": 0.3}, "seed": 0} | over
    work = DATA / f"run_{label}"
    if work.exists():
        import shutil

        shutil.rmtree(work)
    marks: list[float] = []
    t0, c0 = time.time(), _cpu()
    train(train_settings(raw, demos), demos, features, work, callbacks=[lambda alg, rec: marks.append(time.time())])
    wall = time.time() - t0
    steady = [b - a for a, b in zip(marks, marks[1:])]  # iterations after the first: workers already up
    return {"label": label, "wall_s": wall, "first_iteration_s": marks[0] - t0,
            "iteration_s": sum(steady) / len(steady) if steady else float("nan"), "parent_cpu_s": _cpu() - c0,
            "run": str(work)}


# -- start-up CPU ---------------------------------------------------------------------------------
STAGE_CODE = """
import resource, sys
def cpu():
    r = resource.getrusage(resource.RUSAGE_SELF); return r.ru_utime + r.ru_stime
import numpy as np
import gcl.pipelines.trainer
imports = cpu()
import torch
from gcl.ioc import CostLearner, IOCSettings, build_cost
import gcl.ioc.learner
if sys.argv[1] == "before":
    gcl.ioc.learner.Adam = torch.optim.Adam
torch.manual_seed(0)
rng = np.random.default_rng(0)
X, U = rng.normal(size=(3, 10, 4)), rng.normal(size=(3, 10, 2))
learner = CostLearner(build_cost("nn", 4, 2, IOCSettings()), X, U, IOCSettings())
from gcl.policy import init_random_controller
q = init_random_controller(X[0, 0], 2, 10, 1.0)
learner.add_samples(X, U, q)
learner.update(1)
print(imports, cpu(), "torch._dynamo" in sys.modules)
"""


def stage_startup(variant: str) -> dict:
    out = subprocess.run([sys.executable, "-c", STAGE_CODE, variant], capture_output=True, text=True, check=True)
    imports, total, dynamo = out.stdout.split()
    return {"imports_cpu_s": float(imports), "first_update_cpu_s": float(total), "dynamo_loaded": dynamo == "True"}


def _old_worker_init() -> None:
    """The worker start-up this issue replaces: torch imported (and set to one thread) at start."""
    import torch

    torch.set_num_threads(1)


def worker_startup(variant: str) -> dict:
    """CPU a worker has spent when its first job starts, and the wall time to its first result."""
    t = time.time()
    if variant == "before":
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                                 initializer=_old_worker_init) as pool:
            usage = pool.submit(resource.getrusage, resource.RUSAGE_SELF).result()
    else:
        from gcl.processes import WorkerProcess

        worker = WorkerProcess()
        worker.send(resource.getrusage, resource.RUSAGE_SELF)
        usage = worker.receive()
        worker.close()
    return {"cpu_s": usage.ru_utime + usage.ru_stime, "wall_s": time.time() - t}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--workers", default="1,2", help="comma-separated worker counts (1 is the baseline)")
    parser.add_argument("--iterations", type=int, default=3)
    parser.add_argument("--samples", type=int, default=5, help="rollouts M per condition and iteration")
    parser.add_argument("--no-ray", action="store_true", help="skip the Ray run")
    args = parser.parse_args()
    counts = sorted({1, *(int(w) for w in args.workers.split(","))})
    load = os.getloadavg()
    print(f"machine: {os.cpu_count()} cores, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}", file=sys.stderr)

    startup = {v: {"stage": stage_startup(v), "worker": worker_startup(v)} for v in ("before", "after")}
    demos, features = prepare_data()
    runs = [timed_train(f"workers{n}", {"workers": n}, args.iterations, args.samples, demos, features)
            for n in counts]
    if not args.no_ray:
        try:
            import ray  # noqa: F401

            runs.append(timed_train("ray_local", {"ray_address": "local", "workers": max(counts)}, args.iterations,
                                    args.samples, demos, features))
        except ImportError:
            print("ray is not installed: no Ray run (pip install 'gcl-pipeline[ray]')", file=sys.stderr)
    base = runs[0]
    for r in runs:
        r["identical_to_workers1"] = same_run(base["run"], r["run"])
        r["wall_ratio"] = r["wall_s"] / base["wall_s"]
        r["iteration_ratio"] = r["iteration_s"] / base["iteration_s"]

    print(f"\nreach_visual train, 2 conditions x {args.samples} rollouts, {args.iterations} iterations")
    print(f"{'run':12s} {'wall s':>8s} {'ratio':>6s} {'1st it s':>9s} {'iter s':>7s} {'ratio':>6s} {'parent cpu':>10s}"
          f" identical")
    for r in runs:
        print(f"{r['label']:12s} {r['wall_s']:8.1f} {r['wall_ratio']:6.2f} {r['first_iteration_s']:9.1f} "
              f"{r['iteration_s']:7.1f} {r['iteration_ratio']:6.2f} {r['parent_cpu_s']:10.1f} {r['identical_to_workers1']}")
    ray_run = next((r for r in runs if r["label"] == "ray_local"), None)
    pool_run = next((r for r in runs if r["label"] == f"workers{max(counts)}"), None)
    if ray_run and pool_run:
        print(f"Ray overhead vs the local pool ({max(counts)} workers): wall x{ray_run['wall_s'] / pool_run['wall_s']:.2f}, "
              f"per iteration x{ray_run['iteration_s'] / pool_run['iteration_s']:.2f}")
    print("\nstart-up CPU before the first useful work (fresh interpreters)")
    for v in ("before", "after"):
        s, w = startup[v]["stage"], startup[v]["worker"]
        print(f"{v:7s} stage: imports {s['imports_cpu_s']:.2f} s, to the first cost update {s['first_update_cpu_s']:.2f} s "
              f"(torch._dynamo loaded: {s['dynamo_loaded']}); worker: {w['cpu_s']:.2f} s CPU, first result after "
              f"{w['wall_s']:.2f} s")
    b, a = startup["before"], startup["after"]
    print(f"ratio after/before: stage x{a['stage']['first_update_cpu_s'] / b['stage']['first_update_cpu_s']:.2f}, "
          f"worker x{a['worker']['cpu_s'] / b['worker']['cpu_s']:.2f}")
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "bench_workers.json").write_text(json.dumps({"load_average": load, "cores": os.cpu_count(),
                                                            "runs": runs, "startup": startup}, indent=2))


if __name__ == "__main__":
    main()
