"""Reproduce paper Table 1: success of q_0, RelEnt IRL, behaviour cloning and GCL (policy, reopt, global).

Our stand-ins for the PR2 tasks (paper §6.2): ``reach_visual`` for pouring (the target is only
visible in the camera image, so the cost must use spatial-autoencoder feature points; NN and
affine cost) and ``lift`` (state only; NN cost) for the manipulation task. Each IOC method runs the
Fig. 2 protocol on the *test* conditions (``split="test"``: the demos are recorded on the training
conditions, one IOC problem per test condition). Columns, all scored on those test conditions:
"q_0" the demo-fitted initial controller, "RelEnt" the controller optimised under the RelEnt cost
(fixed demo-fitted sampler), "BC" behaviour cloning of the demos (``train --ioc.method bc``, one
deterministic rollout per condition), "GCL policy" the controller learned with GCL, "GCL reopt" a
controller optimised from q_0 under GCL's final cost, "GCL global" GCL's global policy π_θ (one
deterministic rollout per condition). Sample counts are for IOC, omitting those used to optimise a
learned cost (as in the paper's table). BC has no cost: its runs are the same in every cost row.

Every cell is the success rate averaged over the conditions and rollouts of one seed, then the mean
over ``--seeds`` with a 95 % Student-t interval over the seeds (benchmarks/common/stats.py). The grid runs
on ``--workers`` processes through the stage cache under ``--output``/cache. Writes
``--output``/paper_table1.json.

    .venv/bin/python benchmarks/paper/paper_table1.py [--tasks reach_visual,lift] [--iterations 18]
        [--conditions 0,1] [--episodes 25] [--epochs 30] [--rollouts 20] [--reopt-iterations 18]
        [--kl-step 0.3] [--init-variance 0.03] [--seeds 0,1,2,3,4] [--workers 2] [--train-set ...]
        [--split test|val] [--methods relent,gcl,bc] [--no-reopt]

``--init-variance`` sets the exploration variance of q_0 (a fraction of the squared half action
range) for every task. By default each task gets a noisier q_0 than its own default (``NOISY_Q0``),
so that the demo-fitted q_0 alone fails often, as the paper's "roughly tracked the average
trajectory" q_0 did, and the methods have something to fix.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import gcl  # noqa: F401  (process defaults before mujoco)

import numpy as np

from gcl import config
from gcl.files import read_json

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repo root, so that a script run by its path imports benchmarks.*
from benchmarks.common.bench_common import build_seconds, cached_stage, run_grid, train_overrides, write_report  # noqa: E402
from benchmarks.common.stats import Interval, format_interval, separated, t_interval  # noqa: E402

VISION_TASKS = ("reach_visual",)
# q_0's exploration variance per task (a fraction of the squared half action range); docs/tuning.md
NOISY_Q0 = {"reach_visual": 0.1, "lift": 0.03}
# training conditions the demos are recorded on, round robin, per task (default: the task's fixed ones);
# reach_visual's 25 demos each reach a target of their own, as the paper's visual task was shown with the
# target moved between demonstrations, so that its cost can learn what the target's feature points
# mean (docs/tuning.md: chosen on val draws)
DEMO_CONDITIONS = {"reach_visual": 25}
COLUMNS = ("initial", "relent", "bc", "gcl_policy", "gcl_reopt", "gcl_global")
LABEL = {"initial": "q_0", "relent": "RelEnt", "bc": "BC", "gcl_policy": "GCL policy", "gcl_reopt": "GCL reopt",
         "gcl_global": "GCL global"}
# where each column comes from: (method of the run, eval variant)
SOURCE = {"initial": ("gcl", "initial"), "relent": ("relent", "controller"), "bc": ("bc", "global"),
          "gcl_policy": ("gcl", "controller"), "gcl_reopt": ("gcl", "reopt"), "gcl_global": ("gcl", "global")}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--tasks", default="reach_visual,lift")
    p.add_argument("--costs", default="nn,affine", help="cost parameterisations for the vision task")
    p.add_argument("--iterations", type=int, default=18,
                   help="GCL iterations (18 x 5 = 90 IOC samples per run, the paper's dish count; it used 75-150)")
    p.add_argument("--kl-step", type=float, default=0.3, help="ε per time step (the demo's: stay near the demo-fitted q_0)")
    p.add_argument("--samples-per-iter", type=int, default=5)
    p.add_argument("--ioc-steps", type=int, default=100)
    p.add_argument("--conditions", default="0,1", help="test conditions (or val ones, with --split val)")
    p.add_argument("--split", default="test", choices=("test", "val"),
                   help="the conditions each IOC run learns on: test (what is reported) or val (tuning, docs/tuning.md)")
    p.add_argument("--methods", default="relent,gcl,bc", help="a subset for a tuning run, e.g. gcl")
    p.add_argument("--episodes", type=int, default=25, help="expert demos per seed (the paper's 25-30)")
    p.add_argument("--demo-conditions", type=int, default=None,
                   help="training conditions the demos are recorded on, round robin, for every task (default: per "
                   "task, " + ", ".join(f"{t} {v}" for t, v in DEMO_CONDITIONS.items()) + "; others: the task's fixed ones)")
    p.add_argument("--image-size", type=int, default=64)
    p.add_argument("--epochs", type=int, default=30, help="spatial autoencoder epochs (the demo's)")
    p.add_argument("--points", type=int, default=16, help="feature points before pruning (the demo's)")
    p.add_argument("--temperature", type=float, default=None,
                   help="initial spatial-softmax temperature (default: AutoencoderSettings' own)")
    p.add_argument("--rollouts", type=int, default=20, help="evaluation rollouts per condition")
    p.add_argument("--reopt-iterations", type=int, default=18, help="policy steps of GCL reopt (as many as training)")
    p.add_argument("--no-reopt", action="store_true", help="skip GCL reopt (a tuning run that scores the GCL policy)")
    p.add_argument("--init-variance", type=float, default=None,
                   help="of q_0, for every task (default: per task, " + ", ".join(f"{t} {v}" for t, v in NOISY_Q0.items())
                   + "; others: the task's own)")
    p.add_argument("--train-set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="extra train settings (JSON values; TABLE.NAME for a nested one), e.g. ioc.lcr_weight=0")
    p.add_argument("--seeds", default="0,1,2,3,4", help="comma-separated; each cell is their mean and 95 %% CI")


# -- the jobs (each runs in a worker process) ----------------------------------------------------
def inputs_job(job: dict) -> dict:
    """The demos of one (task, seed) and, for a vision task, its feature points."""
    from gcl.pipelines import stages
    from gcl.pipelines.config import stage_settings

    t0 = time.perf_counter()
    root = Path(job["root"])
    demos = cached_stage(stages.plan_ingest(stage_settings("ingest", {
        "generate": job["task"], "episodes": job["episodes"], "seed": job["seed"],
        "image_size": [job["image_size"]] * 2,
        **({"conditions": job["demo_conditions"]} if job.get("demo_conditions") else {})})), root)
    out = {"demos": str(demos), "features": None, "build_seconds": build_seconds(demos)}
    if job["vision"]:
        features = cached_stage(stages.plan_features(stage_settings("features", {
            # A temperature left out is the field's default, as `gcl-pipeline features` takes it.
            "autoencoder": {"points": job["points"]} | ({} if job["temperature"] is None
                                                       else {"temperature": job["temperature"]}),
            "training": {"epochs": job["epochs"]}, "seed": job["seed"]}), demos), root)
        out |= {"features": str(features), "build_seconds": out["build_seconds"] + build_seconds(features)}
    return out | {"seconds": time.perf_counter() - t0}


def run_job(job: dict) -> dict:
    """One method on one (task, cost, seed): train, then eval on the test conditions; per eval
    variant, the per-condition records of ``job["conditions"]``."""
    from gcl.pipelines import stages
    from gcl.pipelines.config import stage_settings
    from gcl.pipelines.evaluate import canonical_variant

    t0 = time.perf_counter()
    root, method, conditions = Path(job["root"]), job["method"], job["conditions"]
    demos, features = Path(job["demos"]), Path(job["features"]) if job["features"] else None
    settings = {"task": job["task"], "iterations": job["iterations"], "seed": job["seed"], "workers": 1}
    if method == "bc":
        settings = config.merge(job["overrides"], settings | {"ioc": {"method": "bc"}})
        evaluation = {"conditions": job["split"], "rollouts": 1,
                      **({"count": max(conditions) + 1} if job["split"] == "val" else {})}
    else:
        settings = config.merge(settings | {
            "split": job["split"], "conditions": conditions, "cost": job["cost"], "ioc": {"method": method},
            "samples_per_iter": job["samples_per_iter"], "ioc_steps": job["ioc_steps"],
            # no variance given: the task's own (gcl/configs/tasks/<task>.toml)
            "init": {"source": "demo"} | ({} if job["variance"] is None else {"variance": job["variance"]}),
            "traj_opt": {"kl_step": job["kl_step"]}}, job["overrides"])
        # "train": the run's own conditions, which are the test (or val) conditions
        evaluation = {"conditions": "train", "rollouts": job["rollouts"], "reoptimize": method == "gcl" and job["reopt"],
                      "reopt_iterations": job["reopt_iterations"]}
    run = cached_stage(stages.plan_train(stages.train_settings(settings, demos), demos, features), root)
    ev = cached_stage(stages.plan_eval(stage_settings("eval", {"seed": job["seed"], "workers": 1} | evaluation), run),
                      root)
    report = read_json(ev / "report.json")
    variants = {}
    for record in report["records"]:
        per = [c for c in record["per_condition"] if int(c["condition"]) in conditions]
        if sorted(int(c["condition"]) for c in per) != sorted(conditions):
            raise SystemExit(f"{ev / 'report.json'}: {record['variant']} lacks test condition(s) of {conditions}")
        variants[canonical_variant(record)] = {"per_condition": per, "samples": record["samples"],
                                       "rollouts_per_condition": int(per[0].get("rollouts", job["rollouts"]))}
    # the success of each iteration's controllers on their own samples, mean over the conditions
    training = [] if method == "bc" else [float(np.mean([c["success_rate"] for c in r["conditions"]]))
                                          for r in read_json(run / "history.json") if r["controller"] != "final"]
    return {"variants": variants, "training_success": training, "train_seconds": build_seconds(run),
            "eval_seconds": build_seconds(ev), "seconds": time.perf_counter() - t0}


# -- the grid --------------------------------------------------------------------------------------
def demo_conditions(args: argparse.Namespace, task: str) -> int | None:
    """How many training conditions ``task``'s demos are recorded on (None: the task's fixed ones)."""
    return DEMO_CONDITIONS.get(task) if args.demo_conditions is None else args.demo_conditions


def collect(args: argparse.Namespace, root: Path, workers: int) -> dict:
    conditions = [int(c) for c in args.conditions.split(",")]
    seeds = [int(s) for s in args.seeds.split(",")]
    tasks = args.tasks.split(",")
    methods = args.methods.split(",")
    unknown = sorted(set(methods) - {"relent", "gcl", "bc"})
    if unknown:
        raise SystemExit(f"--methods: unknown method(s) {', '.join(unknown)} (relent, gcl, bc)")
    overrides = train_overrides(args.train_set)
    base = {"root": str(root), "episodes": args.episodes, "image_size": args.image_size}
    prep = [base | {"task": t, "seed": s, "vision": t in VISION_TASKS, "points": args.points, "epochs": args.epochs,
                    "demo_conditions": demo_conditions(args, t),
                    "temperature": args.temperature,
                    "label": f"inputs {t} seed {s}"} for t in tasks for s in seeds]
    print(f"table1: {len(prep)} demo sets (and features) on {workers} worker(s)", file=sys.stderr)
    inputs = {(j["task"], j["seed"]): r for j, r in zip(prep, run_grid(inputs_job, prep, workers), strict=True)}
    jobs = []
    for t in tasks:
        costs = args.costs.split(",") if t in VISION_TASKS else ["nn"]
        for s in seeds:
            for cost in costs:
                for m in [m for m in ("relent", "gcl") if m in methods] + (["bc"] if cost == costs[0] and "bc" in methods else []):
                    jobs.append(base | {
                        "task": t, "seed": s, "cost": cost, "method": m, "demos": inputs[(t, s)]["demos"],
                        "features": inputs[(t, s)]["features"], "conditions": conditions,
                        "iterations": args.iterations, "samples_per_iter": args.samples_per_iter,
                        "ioc_steps": args.ioc_steps, "kl_step": args.kl_step, "rollouts": args.rollouts,
                        "reopt_iterations": args.reopt_iterations, "split": args.split,
                        "reopt": not args.no_reopt,
                        "variance": NOISY_Q0.get(t) if args.init_variance is None else args.init_variance,
                        "overrides": overrides, "label": f"{t} ({cost}) {m} seed {s}"})
    print(f"table1: {len(jobs)} runs on {workers} worker(s)", file=sys.stderr)
    done = run_grid(run_job, jobs, workers)
    rows = []
    for t in tasks:
        for cost in (args.costs.split(",") if t in VISION_TASKS else ["nn"]):
            cells = {}
            for column in COLUMNS:
                method, variant = SOURCE[column]
                per_seed, samples, rollouts = [], set(), set()
                for job, result in zip(jobs, done, strict=True):
                    if (job["task"], job["method"]) != (t, method) or (method != "bc" and job["cost"] != cost):
                        continue
                    record = result["variants"].get(variant)
                    if record is None:
                        continue
                    per_seed.append(float(np.mean([c["success_rate"] for c in record["per_condition"]])))
                    samples.add(record["samples"])
                    rollouts.add(record["rollouts_per_condition"])
                if per_seed:
                    cells[column] = {"per_seed": per_seed, "interval": t_interval(per_seed),
                                     "samples": sorted(samples), "rollouts_per_condition": sorted(rollouts)}
            # per seed (in seed order), the GCL run's training success by iteration: where BC is ahead, the
            # document says whether GCL's controllers got there and lost it, or never did
            training = [result["training_success"] for job, result in zip(jobs, done, strict=True)
                        if (job["task"], job["method"], job["cost"]) == (t, "gcl", cost)]
            rows.append({"task": t, "cost": cost, "vision": t in VISION_TASKS, "cells": cells,
                         "verdict": verdict(cells), "gcl_training_success": training})
    build = {"inputs": [r["build_seconds"] for r in inputs.values()],
             **{m: [r["train_seconds"] + r["eval_seconds"] for j, r in zip(jobs, done, strict=True) if j["method"] == m]
                for m in ("relent", "gcl", "bc")}}
    return {"split": args.split, "conditions": conditions, "seeds": seeds, "rows": rows, "build_seconds": build,
            "jobs": [{k: v for k, v in j.items() if k not in ("root", "overrides")} | {"result": r}
                     for j, r in zip(jobs, done, strict=True)]}


# the paper's Table 1 ordering (pouring: GCL policy 84.7 %, GCL reopt 34 %, RelEnt 10 %), and the
# learned policy ahead of the controller it started from; pairs (ahead, behind), higher is better
ORDERING = (("gcl_policy", "gcl_reopt"), ("gcl_reopt", "relent"), ("gcl_policy", "initial"))


def verdict(cells: dict[str, dict]) -> str:
    """Whether each pair of :data:`ORDERING` holds in a row, and whether the 95 % intervals
    separate the pair."""
    pairs = [(a, b) for a, b in ORDERING if a in cells and b in cells]
    if not pairs:
        return "-"
    broken, overlap = [], []
    for a, b in pairs:
        ahead: Interval = cells[a]["interval"]
        behind: Interval = cells[b]["interval"]
        if ahead.mean <= behind.mean:
            broken.append(f"{LABEL[a]} not ahead of {LABEL[b]}" + (" (CIs separate)" if separated(ahead, behind) else ""))
        elif not separated(ahead, behind):
            overlap.append(f"{LABEL[a]} / {LABEL[b]}")
    if broken:
        return "does not hold: " + "; ".join(broken)
    if overlap:
        return "holds by the means; CIs overlap for " + ", ".join(overlap)
    return "holds (CIs separate)"


def print_table(result: dict) -> None:
    print(f"\nTable 1: success on {result.get('split', 'test')} conditions {result['conditions']}, mean ± 95 % CI over seeds "
          f"{result['seeds']} (%)")
    print(f"{'task (cost)':20s} " + " ".join(f"{LABEL[c]:>13s}" for c in COLUMNS) + "  paper's ordering")
    for row in result["rows"]:
        cells = [format_interval(row["cells"][c]["interval"], scale=100, decimals=0) if c in row["cells"] else "-"
                 for c in COLUMNS]
        print(f"{row['task'] + ' (' + row['cost'] + ')':20s} " + " ".join(f"{c:>13s}" for c in cells)
              + f"  {row['verdict']}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(p)
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="grid processes (1: this process)")
    p.add_argument("--output", type=Path, default=Path(__file__).parents[1] / "results")
    args = p.parse_args(argv)
    root = args.output.absolute()
    root.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    result = collect(args, root, args.workers)
    print_table(result)
    seconds = time.perf_counter() - started
    write_report(root, "paper_table1.json", args, result, seconds, args.workers)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
