"""GCL's global policy against behaviour cloning on random conditions, over seeds (issue: honest
evaluation; the shape of its held-out check).

For each task and seed: expert demos generated with that seed, GCL with the task's defaults (the
global policy on) and BC on the same demos (``train --ioc.method bc``), both scored by ``eval
--conditions random --count N --seed E`` on the same draws (E = ``--eval-seed`` + seed, so each seed
meets new conditions). Random draws are reported, never tuned on: this script chooses no setting.
Prints one line per (task, seed) with the success and the task's metric (lower is better) of the
global policy and of BC (variant ``global`` of each run), the mean and 95 % t interval over
the seeds, and in how many seeds the global policy's success is at least BC's; writes
``--output``/bc_vs_global.json. ``benchmarks/paper/results.py`` puts the same table in docs/results.md.

    .venv/bin/python benchmarks/paper/bc_vs_global.py [--tasks nav2d,reacher3] [--seeds 0,1,2,3,4]
        [--count 20] [--rollouts 1] [--eval-seed 4242] [--episodes 8] [--workers 2]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repo root, so that a script run by its path imports benchmarks.*
from benchmarks.common.bench_common import run_grid, write_report  # noqa: E402
from benchmarks.common.stats import format_interval, t_interval  # noqa: E402
from benchmarks.paper.paper_fig2 import METRIC  # noqa: E402  (the task's own metric beside the success rate; lower is better)
from benchmarks.studies.val_sweep import run_job  # noqa: E402

# arm → (train settings on top of the task's defaults, eval variant scored)
ARMS = {"global": ({}, "global"), "bc": ({"ioc": {"method": "bc"}}, "global")}
LABEL = {"global": "GCL global", "bc": "BC"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--tasks", default="nav2d,reacher3")
    p.add_argument("--seeds", default="0,1,2,3,4", help="comma-separated; each its own demos, runs and draws")
    p.add_argument("--episodes", type=int, default=8, help="expert demos per seed")
    p.add_argument("--count", type=int, default=20, help="random conditions scored per seed")
    p.add_argument("--rollouts", type=int, default=1,
                   help="rollouts per condition (both policies act by their mean: one is exact)")
    p.add_argument("--eval-seed", type=int, default=4242, help="the draws of seed s use eval seed E + s")
    p.add_argument("--iterations", type=int, default=None, help="GCL iterations (default: the task's own)")


def collect(args: argparse.Namespace, root: Path, workers: int) -> dict:
    tasks = args.tasks.split(",")
    unknown = sorted(set(tasks) - set(METRIC))
    if unknown:
        raise SystemExit(f"--tasks: no metric for {', '.join(unknown)} (one of {', '.join(METRIC)})")
    seeds = [int(s) for s in args.seeds.split(",")]
    extra = {} if args.iterations is None else {"iterations": args.iterations}
    jobs = [{"task": t, "candidate": ARMS[arm][0] | (extra if arm == "global" else {}), "arm": arm, "seed": s,
             "episodes": args.episodes, "count": args.count, "rollouts": args.rollouts, "conditions": "random",
             "eval_seed": args.eval_seed + s, "root": str(root), "label": f"{t} {LABEL[arm]} seed {s}"}
            for t in tasks for s in seeds for arm in ARMS]
    print(f"bc_vs_global: {len(jobs)} runs on {workers} worker(s)", file=sys.stderr)
    done = {(j["task"], j["arm"], j["seed"]): r for j, r in zip(jobs, run_grid(run_job, jobs, workers), strict=True)}
    rows = []
    for t in tasks:
        metric = METRIC[t]
        per_seed = []
        for s in seeds:
            arms = {arm: {"success": done[(t, arm, s)]["success"][variant],
                          "metric": done[(t, arm, s)][metric][variant]} for arm, (_, variant) in ARMS.items()}
            per_seed.append({"seed": s, **arms, "at_least": arms["global"]["success"] >= arms["bc"]["success"]})
        cells = {arm: {k: t_interval([p[arm][k] for p in per_seed]) for k in ("success", "metric")} for arm in ARMS}
        rows.append({"task": t, "metric": metric, "per_seed": per_seed, "cells": cells,
                     "at_least": sum(p["at_least"] for p in per_seed)})
    build = {arm: [done[k]["train_seconds"] for k in done if k[1] == arm] for arm in ARMS}
    return {"count": args.count, "eval_seed": args.eval_seed, "seeds": seeds, "rows": rows, "build_seconds": build}


def table(result: dict) -> list[str]:
    """Markdown: one row per (task, seed), then the mean ± 95 % CI over the seeds."""
    lines = ["| task (metric) | seed | GCL global: success / metric | BC: success / metric | global's success ≥ BC's |",
             "|---|---|---|---|---|"]
    for row in result["rows"]:
        name = f"{row['task']} ({row['metric'].replace('_', ' ')})"
        for p in row["per_seed"]:
            cells = [f"{100 * p[arm]['success']:.0f} % / {p[arm]['metric']:.3g}" for arm in ARMS]
            lines.append(f"| {name} | {p['seed']} | " + " | ".join(cells) + f" | {'yes' if p['at_least'] else 'no'} |")
        cells = [format_interval(row["cells"][arm]["success"], scale=100, unit=" %", decimals=0) + " / "
                 + format_interval(row["cells"][arm]["metric"]) for arm in ARMS]
        lines.append(f"| {name} | mean ± 95 % CI | " + " | ".join(cells)
                     + f" | {row['at_least']} of {len(row['per_seed'])} seeds |")
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(p)
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="grid processes (1: this process)")
    p.add_argument("--output", type=Path, default=Path(__file__).parents[1] / "results" / "bc_vs_global")
    args = p.parse_args(argv)
    root = args.output.absolute()
    root.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    result = collect(args, root, args.workers)
    print(f"\nsuccess and metric (lower is better) on {args.count} random conditions per seed "
          f"(eval seed {args.eval_seed} + seed)")
    print("\n".join(table(result)))
    write_report(root, "bc_vs_global.json", args, result, time.perf_counter() - started, args.workers)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
