"""A robomimic-schema image Lift file through the user's whole path: success on its valid-mask starts
from the state alone and with feature points learned from its own frames.

Per seed s: a Lift file of scripted successful demos with ``agentview_image`` frames in robomimic's
schema (gcl.pipelines.lift_file, seed s; its last ``--valid`` demos are the valid mask), ingested;
then two train runs with the dataset task's defaults, one from the state alone (``train --demos DS``)
and one with ``--features F`` (``features DS`` with its defaults: the cost and the global policy see the
feature points, rendered live in the same camera during rollouts); each scored by ``eval --conditions
test`` (the valid-mask starts), ``--rollouts`` per start. Prints one row per seed with every variant's
success, then the mean and 95 % t interval over the seeds; writes ``--output``/dataset_image_lift.json.

    .venv/bin/python benchmarks/studies/dataset_image_lift.py [--seeds 0] [--demos 12] [--valid 2]
        [--image-size 84] [--rollouts 5] [--workers 2] [--output benchmarks/results/dataset_image_lift]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import gcl  # noqa: F401  (process defaults before mujoco)

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repo root, so that a script run by its path imports benchmarks.*
from benchmarks.common.bench_common import build_seconds, cached_stage, provenance, run_grid, write_report  # noqa: E402
from benchmarks.common.stats import format_interval, t_interval  # noqa: E402

ARMS = ("state", "features")


def make_dataset(args: argparse.Namespace, seed: int, root: Path) -> Path:
    """The seed's image Lift file (reused when present) and its ingested dataset (the stage cache)."""
    from gcl.pipelines import stages
    from gcl.pipelines.config import stage_settings
    from gcl.pipelines.lift_file import make_lift_file

    source = root / f"lift_images_{args.demos}_{args.valid}_{args.image_size}_{seed}.hdf5"
    if not source.is_file():
        make_lift_file(source, demos=args.demos, valid=args.valid, seed=seed, image_size=args.image_size,
                       images=True, schema="robomimic")
    return cached_stage(stages.plan_ingest(stage_settings("ingest", {}), source), root)


def run_job(job: dict) -> dict:
    """One (seed, arm): its features (arm ``features``), train run and valid-start scores."""
    from gcl import config
    from gcl.files import read_json
    from gcl.pipelines import stages
    from gcl.pipelines.config import stage_settings
    from gcl.pipelines.evaluate import canonical_variant

    root, dataset = Path(job["root"]), Path(job["dataset"])
    features = None
    if job["arm"] == "features":
        features = cached_stage(stages.plan_features(stage_settings("features", {"seed": job["seed"]}), dataset),
                                root)
    settings = config.merge({}, {"seed": job["seed"], "workers": 1})
    run = cached_stage(stages.plan_train(stages.train_settings(settings, dataset), dataset, features=features), root)
    ev = cached_stage(stages.plan_eval(stage_settings("eval", {
        "conditions": "test", "rollouts": job["rollouts"], "seed": job["seed"], "workers": 1}), run), root)
    records = {canonical_variant(r): r for r in read_json(ev / "report.json")["records"]}
    return {"success": {v: float(r["success_rate"]) for v, r in records.items()},
            "train_seconds": build_seconds(run), "features_seconds": build_seconds(features) if features else 0.0}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", default="0", help="comma-separated; each its own file, features and runs")
    p.add_argument("--demos", type=int, default=12, help="demos in each seed's file")
    p.add_argument("--valid", type=int, default=2, help="of them, the valid mask (the scored starts)")
    p.add_argument("--image-size", type=int, default=84, help="the file's frames, square")
    p.add_argument("--rollouts", type=int, default=5, help="rollouts per valid start and variant")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="grid processes (1: this process)")
    p.add_argument("--output", type=Path, default=Path(__file__).parents[1] / "results" / "dataset_image_lift")
    args = p.parse_args(argv)
    root = args.output.absolute()
    root.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    seeds = [int(s) for s in args.seeds.split(",")]
    datasets = {s: make_dataset(args, s, root) for s in seeds}
    jobs = [{"arm": arm, "seed": s, "dataset": str(datasets[s]), "rollouts": args.rollouts, "root": str(root),
             "label": f"{arm} seed {s}"} for s in seeds for arm in ARMS]
    done = {(j["seed"], j["arm"]): r for j, r in zip(jobs, run_grid(run_job, jobs, args.workers), strict=True)}
    variants = sorted({v for r in done.values() for v in r["success"]})
    print(f"\nImage Lift file, {args.demos - args.valid} training demos, {args.image_size}x{args.image_size} frames: "
          f"success on its {args.valid} valid-mask starts, {args.rollouts} rollouts each")
    print("| seed | input | " + " | ".join(variants) + " |")
    print("|---|---|" + "---|" * len(variants))
    for (s, arm), r in done.items():
        print(f"| {s} | {arm} | " + " | ".join(f"{100 * r['success'].get(v, float('nan')):.0f} %" for v in variants)
              + " |")
    cells = {arm: {v: t_interval([done[(s, arm)]["success"][v] for s in seeds]) for v in variants
                   if all(v in done[(s, arm)]["success"] for s in seeds)} for arm in ARMS}
    for arm in ARMS:
        print(f"| mean ± 95 % CI | {arm} | " + " | ".join(
            format_interval(cells[arm][v], scale=100, unit=" %", decimals=0) if v in cells[arm] else "-"
            for v in variants) + " |")
    result = {**provenance(), "seeds": seeds, "runs": [{"seed": s, "arm": a, **r} for (s, a), r in done.items()],
              "cells": cells}
    write_report(root, "dataset_image_lift.json", args, result, time.perf_counter() - started, args.workers)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
