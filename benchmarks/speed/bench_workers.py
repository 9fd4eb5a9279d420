"""Rollout workers (issues 19 and 32), side by side in one run:

1. reach_visual train (vision, 2 conditions, M rollouts each), every run a fresh interpreter
   started the way a command starts: ``--workers 1`` (in this process), 2, ... (the process
   pool) and Ray (``--ray-address local`` with the largest worker count, its own in-process
   Ray). Per run: the wall time from the command to its exit, the time from the command to the
   first useful work (the first rollout starts), when Ray's actors joined, the mean time of the
   iterations after the first, their ratios, and whether the run is bit-identical to
   ``--workers 1``; ``--repeats`` runs every configuration again, in rotated order;
2. process start-up CPU before the first useful work: a stage process (imports, then the first
   cost update, whose Adam is ``torch.optim.Adam`` before and ``gcl.optim.Adam``
   after) and a worker (multiprocessing's spawn with torch imported at start, before; a
   ``gcl.processes.WorkerProcess``, after), each in fresh interpreters.

The machine's load average is printed with every run: on a shared machine the ratios, not the
seconds, are the figures. Writes benchmarks/results/bench_workers.json (gitignored).

    .venv/bin/python benchmarks/speed/bench_workers.py [--workers 1,2] [--iterations 3] [--samples 5]
        [--repeats 1] [--no-ray]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import gcl  # noqa: F401  (OSMesa, one BLAS thread)

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repo root, so that a script run by its path imports benchmarks.*
from benchmarks.common.bench_common import same_run  # noqa: E402

RESULTS = Path(__file__).resolve().parents[1] / "results"
DATA = RESULTS / "bench_workers_data"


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


TRAIN_CODE = """
import json, sys, time
start = float(sys.argv[1])  # the parent's clock when it started this interpreter: the command
import gcl.algorithms.rollouts as rollouts
marks = {}
sample = rollouts.sample_trajectory
def first_rollout(*args, **kwargs):  # this process's rollouts: it runs the first job of every executor
    marks.setdefault("first_rollout", time.time())
    return sample(*args, **kwargs)
rollouts.sample_trajectory = first_rollout
from gcl.algorithms.executor import RayPool
adopt = RayPool._adopt
def joined(self, wait=False):
    new = adopt(self, wait)
    if new:
        marks.setdefault("ray_joined", time.time())
    return new
RayPool._adopt = joined
from pathlib import Path
from gcl.pipelines.stages import train_settings
from gcl.pipelines.trainer import train
raw, demos, features, work = json.loads(sys.argv[2]), Path(sys.argv[3]), Path(sys.argv[4]), Path(sys.argv[5])
iterations = []
train(train_settings(raw, demos), demos, features, work, callbacks=[lambda alg, rec: iterations.append(time.time())])
import resource
usage = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({"start": start, "iterations": iterations, "driver_cpu": usage.ru_utime + usage.ru_stime, **marks}))
"""


def timed_train(label: str, over: dict, iterations: int, samples: int, demos: Path, features: Path) -> dict:
    """One train run in a fresh interpreter: the times from its command (this process starting it)."""
    raw = {"task": "reach_visual", "conditions": [0, 1], "iterations": iterations, "samples_per_iter": samples,
           "ioc_steps": 100, "init": {"source": "demo"}, "traj_opt": {"kl_step": 0.3}, "seed": 0} | over
    work = DATA / f"run_{label}"
    if work.exists():
        import shutil

        shutil.rmtree(work)
    load = os.getloadavg()[0]
    t0 = time.time()
    done = subprocess.run([sys.executable, "-c", TRAIN_CODE, repr(t0), json.dumps(raw), str(demos), str(features),
                           str(work)], capture_output=True, text=True)
    wall = time.time() - t0
    if done.returncode != 0:
        raise SystemExit(f"{label}: train failed (exit {done.returncode}): {done.stderr.strip().splitlines()[-1:]}")
    marks = json.loads(done.stdout.strip().splitlines()[-1])
    its = marks["iterations"]
    steady = [b - a for a, b in zip(its, its[1:])]  # iterations after the first: workers already up
    return {"label": label, "wall_s": wall, "load_before": load, "first_work_s": marks["first_rollout"] - t0,
            "ray_joined_s": marks["ray_joined"] - t0 if "ray_joined" in marks else None,
            "first_iteration_s": its[0] - t0, "iteration_s": sum(steady) / len(steady) if steady else float("nan"),
            "driver_cpu_s": marks["driver_cpu"], "run": str(work)}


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


def _load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--workers", default="1,2", help="comma-separated worker counts (1 is the baseline)")
    parser.add_argument("--iterations", type=int, default=3)
    parser.add_argument("--samples", type=int, default=5, help="rollouts M per condition and iteration")
    parser.add_argument("--repeats", type=int, default=1, help="runs of every configuration, in rotated order")
    parser.add_argument("--no-ray", action="store_true", help="skip the Ray run")
    args = parser.parse_args()
    counts = sorted({1, *(int(w) for w in args.workers.split(","))})
    load = os.getloadavg()
    print(f"machine: {os.cpu_count()} cores, {_load()}", file=sys.stderr)

    startup = {v: {"stage": stage_startup(v), "worker": worker_startup(v)} for v in ("before", "after")}
    demos, features = prepare_data()
    configs = [(f"workers{n}", {"workers": n}) for n in counts]
    if not args.no_ray:
        try:
            import ray  # noqa: F401  (only whether it is installed: the runs import it themselves)

            configs.append(("ray_local", {"ray_address": "local", "workers": max(counts)}))
        except ImportError:
            print("ray is not installed: no Ray run (pip install 'gcl-pipeline[ray]')", file=sys.stderr)
    runs: list[dict] = []
    for rep in range(args.repeats):
        order = configs[rep % len(configs):] + configs[:rep % len(configs)]  # each goes first once in a while
        for label, over in order:
            run = timed_train(f"{label}_r{rep}", over, args.iterations, args.samples, demos, features)
            run["config"] = label
            print(f"  {run['label']}: {run['wall_s']:.1f} s ({_load()})", file=sys.stderr)
            runs.append(run)
    base = next(r for r in runs if r["config"] == "workers1")
    for r in runs:
        r["identical_to_workers1"] = same_run(base["run"], r["run"])

    def median(label: str, key: str) -> float:
        values = [r[key] for r in runs if r["config"] == label and r[key] is not None]
        return statistics.median(values) if values else float("nan")

    summary = {label: {k: median(label, k) for k in ("wall_s", "first_work_s", "first_iteration_s", "iteration_s",
                                                     "driver_cpu_s", "ray_joined_s")}
               | {"identical": all(r["identical_to_workers1"] for r in runs if r["config"] == label)}
               for label, _ in configs}
    one = summary["workers1"]
    print(f"\nreach_visual train, 2 conditions x {args.samples} rollouts, {args.iterations} iterations, fresh "
          f"interpreter per run, median of {args.repeats}; {os.cpu_count()} cores, {_load()} at the end")
    print(f"{'run':10s} {'wall s':>7s} {'/1 wkr':>6s} {'1st work s':>10s} {'1st it s':>8s} {'iter s':>7s} "
          f"{'/1 wkr':>6s} {'driver cpu':>10s} {'ray up s':>8s} identical")
    for label, r in summary.items():
        joined = "" if r["ray_joined_s"] != r["ray_joined_s"] else f"{r['ray_joined_s']:.1f}"
        print(f"{label:10s} {r['wall_s']:7.1f} {r['wall_s'] / one['wall_s']:6.2f} {r['first_work_s']:10.2f} "
              f"{r['first_iteration_s']:8.1f} {r['iteration_s']:7.1f} {r['iteration_s'] / one['iteration_s']:6.2f} "
              f"{r['driver_cpu_s']:10.1f} {joined:>8s} {r['identical']}")
    pool = summary.get(f"workers{max(counts)}")
    if "ray_local" in summary and pool is not None and max(counts) > 1:
        ray_run = summary["ray_local"]
        print(f"Ray / process pool ({max(counts)} workers): wall x{ray_run['wall_s'] / pool['wall_s']:.2f} "
              f"(target <= 1.1), per iteration x{ray_run['iteration_s'] / pool['iteration_s']:.2f}; command to "
              f"first useful work: Ray {ray_run['first_work_s']:.2f} s, pool {pool['first_work_s']:.2f} s, "
              f"1 worker {one['first_work_s']:.2f} s (target <= 2 s)")
    if "workers2" in summary:
        two = summary["workers2"]
        print(f"2 workers / 1 on reach_visual: wall x{two['wall_s'] / one['wall_s']:.2f}, per iteration "
              f"x{two['iteration_s'] / one['iteration_s']:.2f} (target <= 0.6)")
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
    (RESULTS / "bench_workers.json").write_text(json.dumps({"load_average": load, "load_average_end": os.getloadavg(),
                                                            "cores": os.cpu_count(), "runs": runs,
                                                            "summary": summary, "startup": startup}, indent=2))


if __name__ == "__main__":
    main()
