"""GCL's global policy against behaviour cloning on random conditions, over seeds (issue: honest
evaluation; the shape of its held-out check).

For each task and seed: expert demos generated with that seed, GCL with the task's defaults (the
global policy on) and BC on the same demos (``train --ioc.method bc``), both scored by ``eval
--conditions random --count N --seed E`` on the same draws (E = ``--eval-seed`` + seed, so each seed
meets new conditions). Random draws are reported, never tuned on: this script chooses no setting.
Prints one line per (task, seed) with the success and the task's metric (lower is better) of the
global policy, of BC (variant ``global`` of each run) and of q_0 (the GCL run's demo-fitted
controllers, variant ``initial``, on the nearest training condition), the mean and 95 % t interval
over the seeds, and in how many seeds the global policy's success is at least BC's and at least q_0's
plus ``--margin``; writes ``--output``/bc_vs_global.json. ``benchmarks/paper/results.py`` puts the
same table in docs/results.md (the ``random`` section for nav2d and reacher3, the ``manipulation``
section for lift and reach_visual with 25 demos).

    .venv/bin/python benchmarks/paper/bc_vs_global.py [--tasks nav2d,reacher3] [--seeds 0,1,2,3,4]
        [--count 20] [--rollouts 1] [--eval-seed 4242] [--episodes 8] [--workers 2]
    .venv/bin/python benchmarks/paper/bc_vs_global.py --tasks lift,reach_visual --episodes 25

A vision task (reach_visual) learns its feature points from its demos' frames first (``--features``,
the features stage's settings; ``--image-size``), and both GCL and BC act on them.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repo root, so that a script run by its path imports benchmarks.*
from benchmarks.common.bench_common import run_grid, write_report  # noqa: E402
from benchmarks.common.stats import format_interval, t_interval  # noqa: E402
from benchmarks.paper.paper_fig2 import METRIC as FIG2_METRIC  # noqa: E402
from benchmarks.studies.val_sweep import run_job  # noqa: E402

# the task's own metric beside the success rate (lower is better)
METRIC = FIG2_METRIC | {"lift": "final_distance", "reach_visual": "final_distance"}
VISION_TASKS = ("reach_visual",)
# the features settings of a vision task: the vision demo's 30 epochs (the field's 50 are sized for
# few demos; 25 demos give each epoch six times the steps), the field's points and pruning otherwise
FEATURES = {"training": {"epochs": 30}}
# arm → (train settings on top of the task's defaults, eval variant scored); q_0 is the GCL run's
# own demo-fitted controllers, so it costs no run of its own
ARMS = {"global": ({}, "global"), "bc": ({"ioc": {"method": "bc"}}, "global")}
SCORED = {"global": ("global", "global"), "bc": ("bc", "global"), "q_0": ("global", "initial")}
# with --relent: the §6.1 baseline's cost (IOC on q_0's samples alone) under the same MDGPS, its
# global policy scored as GCL's is
RELENT_ARM = ({"ioc": {"method": "relent"}}, "global")
LABEL = {"global": "GCL global", "bc": "BC", "q_0": "q_0", "relent": "RelEnt global"}
# per-seed checks of the global policy's success: ≥ BC's, ≥ q_0's + margin, ≥ RelEnt's (with --relent)
CHECKS = ("at_least", "above_q0", "above_relent")


def scored_arms(relent: bool) -> dict[str, tuple[str, str]]:
    """Column → (run, eval variant): SCORED, and RelEnt's global policy when it ran."""
    return SCORED | ({"relent": ("relent", RELENT_ARM[1])} if relent else {})


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--tasks", default="nav2d,reacher3")
    p.add_argument("--seeds", default="0,1,2,3,4", help="comma-separated; each its own demos, runs and draws")
    p.add_argument("--episodes", type=int, default=8, help="expert demos per seed")
    p.add_argument("--count", type=int, default=20, help="random conditions scored per seed")
    p.add_argument("--rollouts", type=int, default=1,
                   help="rollouts per condition (both policies act by their mean: one is exact)")
    p.add_argument("--eval-seed", type=int, default=4242, help="the draws of seed s use eval seed E + s")
    p.add_argument("--iterations", type=int, default=None, help="GCL iterations (default: the task's own)")
    p.add_argument("--margin", type=float, default=0.25,
                   help="the global policy's success is checked against q_0's plus this (0.25: 25 points)")
    p.add_argument("--features", default=json.dumps(FEATURES), metavar="JSON",
                   help="features settings of a vision task's feature points (default: the vision demo's)")
    p.add_argument("--image-size", type=int, default=64, help="square camera frames of a vision task's demos")
    p.add_argument("--relent", action="store_true",
                   help="also train RelEnt (ioc.method relent, the task's defaults otherwise) and score its global "
                   "policy; the rows then say on how many seeds GCL's is at least RelEnt's")


def collect(args: argparse.Namespace, root: Path, workers: int) -> dict:
    tasks = args.tasks.split(",")
    unknown = sorted(set(tasks) - set(METRIC))
    if unknown:
        raise SystemExit(f"--tasks: no metric for {', '.join(unknown)} (one of {', '.join(METRIC)})")
    seeds = [int(s) for s in args.seeds.split(",")]
    extra = {} if args.iterations is None else {"iterations": args.iterations}
    try:
        features = json.loads(args.features)
    except json.JSONDecodeError as e:
        raise SystemExit(f"--features: not a JSON table: {e}") from None
    arms = ARMS | ({"relent": RELENT_ARM} if args.relent else {})
    scored = scored_arms(args.relent)
    jobs = [{"task": t, "candidate": arms[arm][0] | (extra if arm in ("global", "relent") else {}), "arm": arm, "seed": s,
             "episodes": args.episodes, "count": args.count, "rollouts": args.rollouts, "conditions": "random",
             "eval_seed": args.eval_seed + s, "root": str(root), "label": f"{t} {LABEL[arm]} seed {s}",
             "features": features if t in VISION_TASKS else None, "image_size": args.image_size}
            for t in tasks for s in seeds for arm in arms]
    print(f"bc_vs_global: {len(jobs)} runs on {workers} worker(s)", file=sys.stderr)
    done = {(j["task"], j["arm"], j["seed"]): r for j, r in zip(jobs, run_grid(run_job, jobs, workers), strict=True)}
    rows = []
    for t in tasks:
        metric = METRIC[t]
        per_seed = []
        for s in seeds:
            cols = {arm: {"success": done[(t, run, s)]["success"][variant],
                          "metric": done[(t, run, s)][metric][variant]} for arm, (run, variant) in scored.items()}
            checks = {"at_least": cols["global"]["success"] >= cols["bc"]["success"],
                      "above_q0": cols["global"]["success"] >= cols["q_0"]["success"] + args.margin - 1e-9}
            if args.relent:
                checks["above_relent"] = cols["global"]["success"] >= cols["relent"]["success"]
            per_seed.append({"seed": s, **cols, **checks,
                             "gcl_training_success": done[(t, "global", s)].get("training_success", [])})
        cells = {arm: {k: t_interval([p[arm][k] for p in per_seed]) for k in ("success", "metric")} for arm in scored}
        rows.append({"task": t, "metric": metric, "per_seed": per_seed, "cells": cells,
                     **{k: sum(p[k] for p in per_seed) for k in CHECKS if k in per_seed[0]}})
    build = {arm: [done[k]["train_seconds"] for k in done if k[1] == arm] for arm in arms}
    return {"count": args.count, "eval_seed": args.eval_seed, "seeds": seeds, "episodes": args.episodes,
            "margin": args.margin, "tasks": tasks, "features": features if set(tasks) & set(VISION_TASKS) else None,
            "relent": bool(args.relent), "rows": rows, "build_seconds": build}


def table(result: dict) -> list[str]:
    """Markdown: one row per (task, seed), then the mean ± 95 % CI over the seeds."""
    margin = round(100 * result.get("margin", 0.25))
    scored = scored_arms(bool(result.get("relent")))
    checks_of = [k for k in CHECKS if k != "above_relent" or result.get("relent")]
    heads = {"at_least": "global ≥ BC", "above_q0": f"global ≥ q_0 + {margin}", "above_relent": "global ≥ RelEnt"}
    lines = ["| task (metric) | seed | " + " | ".join(f"{LABEL[a]}: success / metric" for a in scored) + " | "
             + " | ".join(heads[k] for k in checks_of) + " |", "|---|---|" + "---|" * (len(scored) + len(checks_of))]
    for row in result["rows"]:
        name = f"{row['task']} ({row['metric'].replace('_', ' ')})"
        for p in row["per_seed"]:
            cells = [f"{100 * p[arm]['success']:.0f} % / {p[arm]['metric']:.3g}" if arm in p else "—" for arm in scored]
            checks = ["yes" if p[k] else "no" if k in p else "—" for k in checks_of]
            lines.append(f"| {name} | {p['seed']} | " + " | ".join(cells + checks) + " |")
        cells = [format_interval(row["cells"][arm]["success"], scale=100, unit=" %", decimals=0) + " / "
                 + format_interval(row["cells"][arm]["metric"]) if arm in row["cells"] else "—" for arm in scored]
        n = len(row["per_seed"])
        checks = [f"{row[k]} of {n} seeds" if k in row else "—" for k in checks_of]
        lines.append(f"| {name} | mean ± 95 % CI | " + " | ".join(cells + checks) + " |")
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
