"""Reproduce paper Fig. 2: GCL vs RelEnt IRL vs PI-IRL, demo and random init, beside behaviour cloning.

Protocol (paper §6.1): expert demos on the training conditions; each IOC method then runs one IOC
problem per *test* condition (``split="test"``), five samples per iteration. For GCL the samples
come from the controller being optimised; for the baselines they are the "suboptimal" samples of a
fixed controller (random or demo-fitted) and the reported controller is optimised under their
cost with extra samples IOC never sees. A cell's metric is the final controller's (the history's
last record, ``controller: "final"``): the true cost (nav2d) or the final distance to the goal
(reacher3, peg7), averaged over the test conditions; lower is better.

Beside them: "GCL global", the global policy π_θ the GCL runs train (MDGPS), one deterministic
rollout per test condition (``eval``, variant ``global``); and "BC", behaviour cloning of the same
demos (``train --ioc.method bc``, as many Adam steps as the global policy gets), scored by ``eval
--conditions test``. BC has no initial controller: its runs are the same in both init rows.

Every cell is the mean over ``--seeds`` (each its own demos, q_0, cost initialisation and samples)
with a 95 % Student-t interval over the seeds (benchmarks/common/stats.py). The seeds × methods × inits
grid runs on ``--workers`` processes through the stage cache under ``--output``/cache, so a rerun
reuses what it can and the numbers do not depend on the worker count. Writes
``--output``/paper_fig2.json and one PNG of mean learning curves per task.

    .venv/bin/python benchmarks/paper/paper_fig2.py [--tasks nav2d,reacher3,peg7] [--iterations 17]
        [--conditions 0,1,2,3] [--methods gcl,relent,piirl,bc] [--inits demo,random] [--episodes N]
        [--seeds 0,1,2,3,4] [--workers 2] [--train-set ioc.w_u=0.03 ...]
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
from benchmarks.common.stats import Interval, separated, t_interval  # noqa: E402

METRIC = {"nav2d": "true_cost", "reacher3": "final_distance", "peg7": "final_distance"}
IOC_METHODS = ("gcl", "relent", "piirl")
LABEL = {"gcl": "GCL", "relent": "RelEnt", "piirl": "PI-IRL", "global": "GCL global", "bc": "BC"}
COLUMNS = ("gcl", "relent", "piirl", "global", "bc")
PEG_HOLE_DEPTH = 0.1  # m (paper Fig. 2: below it the peg is in the hole)
# expert demos per task, chosen on val (docs/tuning.md, "Fig. 2's demo count"): the paper's 20-32
# (§6.1), where GCL's costs from 8 leave nav2d's controllers short of the goal; peg7 keeps 8, with
# which its controllers end in the hole on val more often than with 25
DEFAULT_EPISODES = 25
EPISODES = {"peg7": 8}


def episodes(args: argparse.Namespace, task: str) -> int:
    """The expert demos of ``task``: ``--episodes`` when given, else the task's own count."""
    return EPISODES.get(task, DEFAULT_EPISODES) if args.episodes is None else int(args.episodes)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--tasks", default="nav2d,reacher3,peg7")
    p.add_argument("--methods", default="gcl,relent,piirl,bc")
    p.add_argument("--inits", default="demo,random")
    p.add_argument("--iterations", type=int, default=17, help="5 samples each: 17 reach the paper's 85 samples")
    p.add_argument("--samples-per-iter", type=int, default=5)
    p.add_argument("--ioc-steps", type=int, default=100)
    p.add_argument("--conditions", default="0,1,2,3", help="test conditions (paper: 4)")
    p.add_argument("--split", default="test", choices=("test", "val"),
                   help="the conditions each IOC run learns on: test (what is reported) or val (tuning, docs/tuning.md)")
    p.add_argument("--episodes", type=int, default=None,
                   help="expert demos (over the 4 training conditions) for every task (default: per task, EPISODES)")
    p.add_argument("--seeds", default="0,1,2,3,4", help="comma-separated; each cell is their mean and 95 %% CI")
    p.add_argument("--train-set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="extra train settings (JSON values; TABLE.NAME for a nested one), e.g. ioc.w_u=0.03")


# -- the jobs (each runs in a worker process) ----------------------------------------------------
def demos_job(job: dict) -> dict:
    """Ingest the expert demos of one (task, seed); their own metric (the level a perfect imitation
    reaches on the training conditions)."""
    from gcl.envs import get_task
    from gcl.pipelines import stages
    from gcl.pipelines.config import stage_settings
    from gcl.pipelines.demos import load_demos

    t0 = time.perf_counter()
    demos = cached_stage(stages.plan_ingest(stage_settings("ingest", {
        "generate": job["task"], "episodes": job["episodes"], "seed": job["seed"]})), Path(job["root"]))
    task = get_task(job["task"])
    demo_set = load_demos(demos, task)
    values = []
    for c in sorted(set(demo_set.conditions)):
        Z, U = demo_set.of_condition(c)
        cond = task.condition("train", c)
        values.append(task.true_cost(Z, U, cond).sum(axis=1).mean() if job["metric"] == "true_cost"
                      else task.final_distance(Z, cond).mean())
    return {"demos": str(demos), "reference": float(np.mean(values)), "seconds": time.perf_counter() - t0,
            "build_seconds": build_seconds(demos)}


def _per_condition(report: dict, variant: str, metric: str, conditions: list[int]) -> dict[int, float] | None:
    from gcl.pipelines.evaluate import canonical_variant

    for record in report["records"]:
        if canonical_variant(record) == variant:
            return {int(c["condition"]): float(c[metric]) for c in record["per_condition"]
                    if int(c["condition"]) in conditions}
    return None


def run_job(job: dict) -> dict:
    """One method on one (task, seed, init): train (and eval for BC and GCL's global policy); the
    final metric per test condition, and for the IOC methods the learning curve."""
    from gcl.pipelines import stages
    from gcl.pipelines.config import stage_settings
    from gcl.pipelines.evaluate import learning_curves

    t0 = time.perf_counter()
    root, metric, conditions, method = Path(job["root"]), job["metric"], job["conditions"], job["method"]
    demos = Path(job["demos"])
    common = {"task": job["task"], "seed": job["seed"], "iterations": job["iterations"], "workers": 1}
    if method == "bc":
        settings = config.merge(job["overrides"], common | {"ioc": {"method": "bc"}})
    else:
        settings = config.merge(job["overrides"], common | {
            "ioc": {"method": method}, "init": {"source": job["init"]}, "split": job["split"], "conditions": conditions,
            "samples_per_iter": job["samples_per_iter"], "ioc_steps": job["ioc_steps"]})
    run = cached_stage(stages.plan_train(stages.train_settings(settings, demos), demos), root)
    out: dict = {"train_seconds": build_seconds(run)}
    if method == "bc":
        ev = cached_stage(stages.plan_eval(stage_settings("eval", {
            "conditions": job["split"], "rollouts": 1,
            **({"count": max(conditions) + 1} if job["split"] == "val" else {}),
            "seed": job["seed"], "workers": 1}), run), root)
        # a behaviour-cloning run reports its one policy, the cloned π_θ, as the variant "global"
        out["per_condition"] = _per_condition(read_json(ev / "report.json"), "global", metric, conditions)
        out["eval_seconds"] = build_seconds(ev)
    else:
        history = read_json(run / "history.json")
        final = history[-1]
        if final.get("controller") != "final":
            raise SystemExit(f"{run / 'history.json'}: the last record is not the final controller's")
        out["per_condition"] = {int(c["condition"]): float(c[metric]) for c in final["conditions"]}
        out["curve"] = learning_curves(history, metric)
        if method == "gcl" and read_json(run / "run.json")["settings"]["global_policy"]:
            # the run's own (test) conditions; one rollout: the policy's mean is deterministic
            ev = cached_stage(stages.plan_eval(stage_settings("eval", {
                "conditions": "train", "rollouts": 1, "seed": job["seed"], "workers": 1}), run), root)
            out["global"] = _per_condition(read_json(ev / "report.json"), "global", metric, conditions)
            out["eval_seconds"] = build_seconds(ev)
    missing = sorted(set(conditions) - set(out["per_condition"] or {}))
    if missing:
        raise SystemExit(f"{run}: no {metric} for test condition(s) {missing}")
    out["seconds"] = time.perf_counter() - t0
    return out


# -- the grid --------------------------------------------------------------------------------------
def collect(args: argparse.Namespace, root: Path, workers: int) -> dict:
    """Run the grid; per task and init each column's per-seed values and interval."""
    conditions = [int(c) for c in args.conditions.split(",")]
    seeds = [int(s) for s in args.seeds.split(",")]
    tasks, methods, inits = args.tasks.split(","), args.methods.split(","), args.inits.split(",")
    unknown = sorted(set(methods) - set(IOC_METHODS) - {"bc"})
    if unknown:
        raise SystemExit(f"--methods: unknown {', '.join(unknown)}; known: {', '.join(IOC_METHODS)}, bc")
    overrides = train_overrides(args.train_set)
    base = {"root": str(root)}
    ingest = [base | {"task": t, "seed": s, "episodes": episodes(args, t), "metric": METRIC.get(t, "final_distance"),
                      "label": f"ingest {t} seed {s}"} for t in tasks for s in seeds]
    print(f"fig2: {len(ingest)} demo sets on {workers} worker(s)", file=sys.stderr)
    demos = {(j["task"], j["seed"]): r for j, r in zip(ingest, run_grid(demos_job, ingest, workers), strict=True)}
    jobs = []
    for t in tasks:
        for s in seeds:
            for m in methods:
                for init in (inits if m != "bc" else ["-"]):
                    jobs.append(base | {
                        "task": t, "seed": s, "method": m, "init": init, "demos": demos[(t, s)]["demos"],
                        "metric": METRIC.get(t, "final_distance"), "conditions": conditions,
                        "iterations": args.iterations, "samples_per_iter": args.samples_per_iter,
                        "ioc_steps": args.ioc_steps, "overrides": overrides, "split": args.split,
                        "label": f"{t} {m}" + (f" {init} init" if m != "bc" else "") + f" seed {s}"})
    print(f"fig2: {len(jobs)} runs on {workers} worker(s)", file=sys.stderr)
    done = run_grid(run_job, jobs, workers)
    rows = []
    for t in tasks:
        metric = METRIC.get(t, "final_distance")
        for init in inits:
            cells: dict[str, dict] = {}
            curves: dict[str, list] = {}
            for column in COLUMNS:
                method, key = ("gcl", "global") if column == "global" else (column, "per_condition")
                per_seed, finals = [], []
                for job, result in zip(jobs, done, strict=True):
                    if (job["task"], job["method"]) != (t, method) or job["init"] not in (init, "-"):
                        continue
                    values = result.get(key)
                    if values is None:
                        continue
                    per_seed.append(float(np.mean([values[c] for c in conditions])))
                    finals.extend(values[c] for c in conditions)
                    if column in IOC_METHODS:
                        curves.setdefault(LABEL[column], []).append(result["curve"])
                if per_seed:
                    cells[column] = {"per_seed": per_seed, "per_run": finals, "interval": t_interval(per_seed)}
            rows.append({"task": t, "init": init, "metric": metric, "cells": cells, "curves": curves,
                         "reference": float(np.mean([demos[(t, s)]["reference"] for s in seeds])),
                         "verdict": verdict(cells)})
    build = {"ingest": [r["build_seconds"] for r in demos.values()],
             **{m: [r["train_seconds"] + r.get("eval_seconds", 0.0) for j, r in zip(jobs, done, strict=True)
                    if j["method"] == m] for m in methods}}
    return {"split": args.split, "conditions": conditions, "seeds": seeds, "rows": rows, "build_seconds": build,
            "episodes": {t: episodes(args, t) for t in tasks},
            "jobs": [{k: v for k, v in j.items() if k not in ("root", "overrides")} | {"result": r}
                     for j, r in zip(jobs, done, strict=True)]}


def verdict(cells: dict[str, dict]) -> str:
    """Whether the paper's ordering holds in a row: GCL's final metric below both IOC baselines'
    (lower is better), and whether the 95 % intervals separate them."""
    if "gcl" not in cells:
        return "-"
    ours: Interval = cells["gcl"]["interval"]
    baselines = [m for m in ("relent", "piirl") if m in cells]
    if not baselines:
        return "-"
    behind, overlap = [], []
    for m in baselines:
        theirs: Interval = cells[m]["interval"]
        if theirs.mean <= ours.mean:
            behind.append(LABEL[m] + (" (CIs separate)" if separated(ours, theirs) else ""))
        elif not separated(ours, theirs):
            overlap.append(LABEL[m])
    if behind:
        return "does not hold: " + ", ".join(behind) + " ahead of GCL"
    if overlap:
        return "holds by the means; CIs overlap with " + ", ".join(overlap)
    return "holds (CIs separate)"


def plot(result: dict, root: Path) -> list[Path]:
    """One PNG per task: each IOC method's learning curve, the pointwise mean over the seeds."""
    from gcl.plots import plot_learning_curves

    paths = []
    for task in dict.fromkeys(r["task"] for r in result["rows"]):
        curves, reference, metric = {}, None, None
        for row in (r for r in result["rows"] if r["task"] == task):
            reference, metric = row["reference"], row["metric"]
            for label, runs in row["curves"].items():
                n = min(len(run) for run in runs)
                curves[f"{label}, {row['init']} init"] = [(runs[0][i][0], float(np.mean([run[i][1] for run in runs])))
                                                          for i in range(n)]
        png = root / f"paper_fig2_{task}.png"
        plot_learning_curves(curves, png, metric.replace("_", " "),
                             f"{task}: {result['split']} conditions, mean of seeds {','.join(map(str, result['seeds']))}",
                             reference=reference, reference_label="expert demos (train conditions)")
        paths.append(png)
    return paths


def print_table(result: dict) -> None:
    from benchmarks.common.stats import format_interval

    print(f"\nFig. 2: final metric on {result['split']} conditions {result['conditions']}, mean ± 95 % CI over seeds "
          f"{result['seeds']} (lower is better)")
    print(f"{'task':9s} {'init':7s} " + " ".join(f"{LABEL[c]:>16s}" for c in COLUMNS) + "  paper's ordering")
    for row in result["rows"]:
        cells = [format_interval(row["cells"][c]["interval"]) if c in row["cells"] else "-" for c in COLUMNS]
        print(f"{row['task']:9s} {row['init']:7s} " + " ".join(f"{c:>16s}" for c in cells) + f"  {row['verdict']}")
        if row["task"] == "peg7":
            print(f"{'':17s} runs (seed × condition) below the {PEG_HOLE_DEPTH} m hole depth: "
                  + ", ".join(f"{LABEL[c]} {sum(v < PEG_HOLE_DEPTH for v in row['cells'][c]['per_run'])}/"
                              f"{len(row['cells'][c]['per_run'])}" for c in COLUMNS if c in row["cells"]))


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
    plot(result, root)
    print_table(result)
    seconds = time.perf_counter() - started
    write_report(root, "paper_fig2.json", args, result, seconds, args.workers)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
