"""Success of the global policy vs the number of training conditions, on random conditions (issue: a
policy that generalises). For each task and each count C of training conditions (the task's fixed
ones, then its fixed draws), one set of expert demos over C conditions, then GCL with the global
policy (MDGPS) and, beside it, the same run without the global step; both are scored by ``eval
--conditions random`` on the same draws: the global policy (variant ``global``) against the
nearest-controller transfer (variant ``controller``). Also reported, from the same runs: the wall time per
iteration with and without the global step (same machine, same moment: a ratio). The state tasks
train with their own defaults (gcl/configs/tasks/<task>.toml); reach_visual with the demo's features
and train settings (gcl/configs/demo_vision.toml).

    .venv/bin/python benchmarks/studies/global_policy_conditions.py [--tasks nav2d,reacher3,reach_visual]
        [--counts 1,2,4,8] [--seeds 0] [--iterations I] [--random 20] [--eval-seed 1000]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import tomllib
from pathlib import Path

import gcl  # noqa: F401  (process defaults before numpy: one OpenBLAS thread, as the CLI runs)

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repo root, so that a script run by its path imports benchmarks.*
from benchmarks.common.bench_common import cached_stage, provenance  # noqa: E402

from gcl.files import read_json, write_json
from gcl.pipelines import stages
from gcl.pipelines.config import stage_settings
from gcl.pipelines.evaluate import canonical_variant

VISION = {"reach_visual"}
# a vision task runs with the demo's features and train settings (gcl/configs/demo_vision.toml), but its own
# training conditions
_DEMO = tomllib.loads((Path(__file__).resolve().parents[2] / "gcl/configs/demo_vision.toml").read_text())
DEMO_FEATURES = _DEMO["features"]
DEMO_TRAIN = {k: v for k, v in _DEMO["train"].items() if k not in ("task", "conditions")}


def _success(report: dict, variant: str) -> float | None:
    for r in report["records"]:
        if canonical_variant(r) == variant:
            return float(r["success_rate"])
    return None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", default="nav2d,reacher3,reach_visual")
    p.add_argument("--counts", default="1,2,4,8")
    p.add_argument("--seeds", default="0")
    p.add_argument("--iterations", type=int, default=None,
                   help="GCL iterations (default: the task's own, gcl/configs/tasks/<task>.toml, else 10)")
    p.add_argument("--demos-per-condition", type=int, default=2)
    p.add_argument("--random", type=int, default=20, help="random conditions scored")
    p.add_argument("--eval-seed", type=int, default=1000)
    p.add_argument("--output", type=Path, default=Path(__file__).parents[1] / "results")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    root = args.output.absolute()
    root.mkdir(parents=True, exist_ok=True)
    rows = []
    timing_file = root / "global_policy_conditions_timings.json"
    for task in args.tasks.split(","):
        for count in [int(c) for c in args.counts.split(",")]:
            for seed in [int(s) for s in args.seeds.split(",")]:
                ingest = {"generate": task, "episodes": args.demos_per_condition * count, "conditions": count,
                          "seed": seed}
                if task in VISION:
                    ingest["image_size"] = [64, 64]
                demos = cached_stage(stages.plan_ingest(stage_settings("ingest", ingest)), root)
                features = None
                if task in VISION:
                    features = cached_stage(stages.plan_features(
                        stage_settings("features", {**DEMO_FEATURES, "seed": seed}), demos), root)
                row = {"task": task, "conditions": count, "seed": seed}
                for gps in (True, False):
                    settings = {**(DEMO_TRAIN if task in VISION else {}), "task": task, "seed": seed,
                                "global_policy": gps, "conditions": list(range(count))}
                    if args.iterations is not None:
                        settings["iterations"] = args.iterations
                    t0 = time.perf_counter()
                    plan = stages.plan_train(stages.train_settings(settings, demos), demos, features)
                    run = cached_stage(plan, root)
                    spent = time.perf_counter() - t0
                    # a cached run costs nothing now: its time is the one measured when it was made
                    timings = read_json(timing_file) if timing_file.is_file() else {}
                    spent = timings.setdefault(str(run), spent)
                    write_json(timing_file, timings)
                    meta = read_json(run / "run.json")
                    report_dir = cached_stage(stages.plan_eval(stage_settings("eval", {
                        "conditions": "random", "count": args.random, "seed": args.eval_seed, "rollouts": 3}), run),
                        root)
                    report = read_json(report_dir / "report.json")
                    key = "gps" if gps else "lg"
                    row[f"{key}_seconds_per_iteration"] = spent / max(1, int(meta["iterations"]))
                    row[f"{key}_transfer"] = _success(report, "controller")
                    if gps:
                        row["global"] = _success(report, "global")
                rows.append(row)
                print(json.dumps(row), flush=True)
    out = {**provenance(), "settings": {k: str(v) for k, v in vars(args).items()}, "rows": rows}
    write_json(root / "global_policy_conditions.json", out)
    print(f"\nsuccess on {args.random} random conditions (eval seed {args.eval_seed}), mean over seeds {args.seeds}")
    print("| task | training conditions | global policy | nearest-controller transfer (same run) | "
          "transfer without the global step | s/iteration with / without the global step |")
    print("|---|---|---|---|---|---|")
    for task in args.tasks.split(","):
        for count in [int(c) for c in args.counts.split(",")]:
            sel = [r for r in rows if r["task"] == task and r["conditions"] == count]

            def mean(key: str) -> float:
                return float(np.mean([r[key] for r in sel]))

            print(f"| {task} | {count} | {100 * mean('global'):.0f} % | {100 * mean('gps_transfer'):.0f} % | "
                  f"{100 * mean('lg_transfer'):.0f} % | "
                  f"{mean('gps_seconds_per_iteration'):.2f} / {mean('lg_seconds_per_iteration'):.2f} "
                  f"(×{mean('gps_seconds_per_iteration') / mean('lg_seconds_per_iteration'):.2f}) |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
