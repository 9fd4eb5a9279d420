"""Reproduce paper Fig. 2 (short version): GCL vs RelEnt IRL vs PI-IRL, demo and random init.

Protocol (paper §6.1): expert demos on the training conditions; each method then runs one IOC
problem per *test* condition (``split="test"``), five samples per iteration. For GCL the samples
come from the controller being optimised; for the baselines they are the "suboptimal" samples of a
fixed controller (random or demo-fitted) and the reported controller is optimised under their
cost with extra samples IOC never sees. The metric against samples is the true cost (nav2d) or
the final distance to the goal (reacher3, peg7), averaged over the test conditions.

Stages go through the on-disk stage cache under ``--output``/cache, so a rerun reuses what it can.
Writes ``--output``/paper_fig2.json and one PNG per task (benchmarks/results is gitignored).

    .venv/bin/python benchmarks/paper_fig2.py [--tasks nav2d,reacher3,peg7] [--iterations 5]
        [--conditions 0,1,2,3] [--methods gcl,relent,piirl] [--inits demo,random] [--episodes 8]
        [--seeds 0,1,2] [--train-set ioc.w_u=0.03 ...]

With several seeds (each its own demos, q_0 and cost initialisation) every curve is the mean over
seeds; the per-seed curves are in the JSON, and the closing table gives the spread.

At the end it prints, per task and init, each method's metric at the last sample count and whether
GCL is ahead of both baselines there (the paper's ordering), and for peg7 whether GCL inserted the
peg (final distance below the 0.1 m hole depth).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import gcl  # noqa: F401  (process defaults before mujoco)

import numpy as np
import torch

from gcl import config
from gcl.envs import get_task
from gcl.files import read_json, write_json
from gcl.pipelines import stages

from bench_common import cached_stage, train_overrides  # noqa: E402  (benchmarks/ is the script's folder)
from gcl.pipelines.demos import load_demos
from gcl.pipelines.evaluate import learning_curves
from gcl.plots import plot_learning_curves

METRIC = {"nav2d": "true_cost", "reacher3": "final_distance", "peg7": "final_distance"}
LABEL = {"gcl": "ours (GCL)", "relent": "RelEnt", "piirl": "PIIRL"}
PEG_HOLE_DEPTH = 0.1  # m (paper Fig. 2: below it the peg is in the hole)



def demos_metric(task_name: str, demos: Path, metric: str) -> float:
    """The metric of the expert demos themselves (the level a perfect imitation reaches)."""
    task = get_task(task_name)
    demo_set = load_demos(demos, task)
    values = []
    for c in sorted(set(demo_set.conditions)):
        Z, U = demo_set.of_condition(c)
        cond = task.condition("train", c)
        values.append(task.true_cost(Z, U, cond).sum(axis=1).mean() if metric == "true_cost"
                      else task.final_distance(Z, cond).mean())
    return float(np.mean(values))


def mean_curve(runs: list[list[tuple[float, float]]]) -> list[tuple[float, float]]:
    """Pointwise mean of several seeds' (samples, metric) curves, up to the shortest."""
    n = min(len(run) for run in runs)
    return [(runs[0][i][0], float(np.mean([run[i][1] for run in runs]))) for i in range(n)]


def ordering(tasks: dict) -> list[dict]:
    """Per task and init: each method's metric at the last sample count, whether GCL beats both
    baselines there (paper Fig. 2), and for peg7 whether its final distance is below the hole depth
    and in how many single runs (seed × test condition) each method's was."""
    rows = []
    for task, result in tasks.items():
        inits = sorted({label.split(", ")[1].split(" ")[0] for label in result["curves"]})
        for init in inits:
            last = {label.split(",")[0]: points[-1] for label, points in result["curves"].items()
                    if label.endswith(f"{init} init") and points}
            if LABEL["gcl"] not in last:
                continue
            gcl_value = last[LABEL["gcl"]][1]
            others = [v for m, (_, v) in last.items() if m != LABEL["gcl"]]
            per_seed = {label.split(",")[0]: [run[-1][1] for run in runs]
                        for label, runs in result.get("per_seed", {}).items() if label.endswith(f"{init} init")}
            rows.append({"task": task, "init": init, "samples": last[LABEL["gcl"]][0],
                         "values": {m: v for m, (_, v) in last.items()}, "per_seed": per_seed,
                         "gcl_ahead": bool(others) and all(gcl_value < v for v in others),
                         "inserted": bool(gcl_value < PEG_HOLE_DEPTH) if task == "peg7" else None,
                         "runs_inserted": {label.split(",")[0]: [int(np.sum(np.array(v) < PEG_HOLE_DEPTH)), len(v)]
                                           for label, v in result.get("finals", {}).items()
                                           if label.endswith(f"{init} init")} if task == "peg7" else None})
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", default="nav2d,reacher3,peg7")
    p.add_argument("--methods", default="gcl,relent,piirl")
    p.add_argument("--inits", default="demo,random")
    p.add_argument("--iterations", type=int, default=17, help="5 samples each: 17 reach the paper's 85 samples")
    p.add_argument("--samples-per-iter", type=int, default=5)
    p.add_argument("--ioc-steps", type=int, default=100)
    p.add_argument("--conditions", default="0,1,2,3", help="test conditions (paper: 4)")
    p.add_argument("--episodes", type=int, default=8, help="expert demos (over the 4 training conditions)")
    p.add_argument("--seeds", default="0", help="comma-separated; curves are averaged over them")
    p.add_argument("--train-set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="extra train settings (JSON values; TABLE.NAME for a nested one), e.g. ioc.w_u=0.03")
    p.add_argument("--output", type=Path, default=Path(__file__).parent / "results")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    root = args.output.absolute()
    root.mkdir(parents=True, exist_ok=True)
    conditions = [int(c) for c in args.conditions.split(",")]
    started = time.perf_counter()
    results: dict = {"settings": vars(args) | {"output": str(root)}, "tasks": {}}
    seeds = [int(x) for x in args.seeds.split(",")]
    for task in args.tasks.split(","):
        t0 = time.perf_counter()
        metric = METRIC.get(task, "final_distance")
        per_seed: dict[str, list[list[tuple[float, float]]]] = {}
        finals: dict[str, list[float]] = {}  # the metric at the last sample count, per seed and condition
        references = []
        for seed in seeds:
            demos = cached_stage(stages.plan_ingest({"generate": task, "episodes": args.episodes,
                                                         "seed": seed}), root)
            references.append(demos_metric(task, demos, metric))
            for method in args.methods.split(","):
                for init in args.inits.split(","):
                    settings = config.merge(train_overrides(args.train_set), {
                        "task": task, "ioc": {"method": method}, "init": {"source": init}, "split": "test",
                        "conditions": conditions, "iterations": args.iterations,
                        "samples_per_iter": args.samples_per_iter, "ioc_steps": args.ioc_steps,
                        "seed": seed, "demos": demos})
                    run = cached_stage(stages.plan_train(settings), root)
                    history = read_json(run / "history.json")
                    label = f"{LABEL[method]}, {init} init"
                    per_seed.setdefault(label, []).append(learning_curves(history, metric))
                    finals.setdefault(label, []).extend(c[metric] for c in history[-1]["conditions"])
        curves = {label: mean_curve(runs) for label, runs in per_seed.items()}
        reference = float(np.mean(references))
        png = root / f"paper_fig2_{task}.png"
        seeds_text = f", mean of seeds {args.seeds}" if len(seeds) > 1 else ""
        plot_learning_curves(curves, png, metric.replace("_", " "),
                             f"{task}: test conditions {conditions}{seeds_text}",
                             reference=reference, reference_label="expert demos (train conditions)")
        results["tasks"][task] = {"metric": metric, "curves": curves, "per_seed": per_seed, "finals": finals,
                                  "demos": reference,
                                  "png": str(png), "seconds": time.perf_counter() - t0}
        print(f"\n{task}: {metric} vs samples on test conditions {conditions}{seeds_text} "
              f"(expert demos: {reference:.4g}; {time.perf_counter() - t0:.0f} s)")
        for label, points in curves.items():
            print(f"  {label:28s} " + "  ".join(f"{s:>3.0f}:{v:8.4g}" for s, v in points))
    results["ordering"] = ordering(results["tasks"])
    print("\nat the last sample count (lower is better" + (f"; mean, and per seed {args.seeds}" if len(seeds) > 1 else "")
          + "):")
    for row in results["ordering"]:
        values = "  ".join(f"{m}={v:.4g}" + (f" ({'/'.join(f'{x:.3g}' for x in row['per_seed'][m])})"
                                              if len(seeds) > 1 else "")
                           for m, v in row["values"].items())
        verdict = "GCL ahead" if row["gcl_ahead"] else "GCL NOT ahead"
        inserted = "" if row["inserted"] is None else ("; peg inserted" if row["inserted"] else "; peg not inserted")
        print(f"  {row['task']:9s} {row['init']:6s} init, {row['samples']:.0f} samples: {values}  -> {verdict}{inserted}")
        if row["runs_inserted"]:
            print(f"  {'':9s} runs (seed x condition) below the {PEG_HOLE_DEPTH} m hole depth: "
                  + ", ".join(f"{m} {k}/{n}" for m, (k, n) in row["runs_inserted"].items()))
    results["seconds"] = time.perf_counter() - started
    results["load_average"] = os.getloadavg()
    write_json(root / "paper_fig2.json", results)
    print(f"\nwrote {root / 'paper_fig2.json'} in {results['seconds']:.0f} s "
          f"(load average {results['load_average'][0]:.1f} on {os.cpu_count()} cores)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
