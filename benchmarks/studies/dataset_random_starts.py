"""GCL's global policy against behaviour cloning on a robomimic-format Lift file, scored on the env's
own random starts, over seeds.

Per seed s: a Lift file of scripted successful demos made with seed s (scripts/make_robomimic_lift.py,
images off; the last ``--valid`` demos are its test conditions, the rest train), ingested, then GCL
with the dataset task's defaults (gcl/configs/tasks/robosuite_Lift.toml; the global policy on) and BC
on the same demos (``train --method bc``), both scored by ``eval --conditions random --count N
--seed E`` (E = ``--eval-seed`` + s) on the same draws: starts from robosuite's own initializer (the
cube's placement sampler and the robot's initialization noise, ``RobosuiteDatasetTask.draw_condition``),
never a demo's start. Random draws are reported, never tuned on: ``--conditions val`` scores the
task's val draws instead (a separate stream of the same initializer), on which ``--candidates``
(GCL train settings, JSON tables laid over the task's defaults) are compared for docs/tuning.md, on
seeds disjoint from the reported ones. Prints one row per seed with the success and the env reward
of the ``global`` variant of each run, then the mean and 95 % t interval over the seeds; writes
``--output``/dataset_random_starts.json.

    .venv/bin/python benchmarks/studies/dataset_random_starts.py [--seeds 0,1,2,3,4] [--demos 12] [--valid 2]
        [--count 12] [--eval-seed 4242] [--iterations I] [--workers 2] [--conditions random|val]
        [--candidates JSON ...] [--output benchmarks/results/dataset_random_starts]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import gcl  # noqa: F401  (process defaults before mujoco)

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repo root, so that a script run by its path imports benchmarks.*
from benchmarks.common.bench_common import build_seconds, cached_stage, provenance, run_grid, write_report  # noqa: E402
from benchmarks.common.stats import format_interval, t_interval  # noqa: E402

BC = {"ioc": {"method": "bc"}}  # BC's arm: train settings on top of the dataset task's defaults
VARIANT = "global"  # every arm is scored by its global policy (BC's single variant)


def arms_of(candidates: list[dict]) -> dict[str, dict]:
    """Arm name → train settings: ``global`` (one candidate) or ``global[i]`` (several), then ``bc``."""
    names = ["global"] if len(candidates) == 1 else [f"global[{i}]" for i in range(len(candidates))]
    return dict(zip(names, candidates, strict=True)) | {"bc": BC}


def make_dataset(args: argparse.Namespace, seed: int, root: Path) -> tuple[Path, dict]:
    """The seed's Lift file (reused when present) and its ingested dataset (the stage cache), with timings;
    made in the calling process, so two arms of one seed never build the same input at once."""
    from gcl.pipelines import stages
    from gcl.pipelines.config import stage_settings

    from gcl.pipelines.lift_file import make_lift_file

    source = root / f"lift_{args.demos}_{args.valid}_{seed}.hdf5"
    t0 = time.perf_counter()
    made = None
    if not source.is_file():
        made = make_lift_file(source, demos=args.demos, valid=args.valid, seed=seed, images=False)
    seconds = {"make_file": time.perf_counter() - t0}
    t0 = time.perf_counter()
    dataset = cached_stage(stages.plan_ingest(stage_settings("ingest", {}), source), root)
    seconds["ingest"] = time.perf_counter() - t0
    return dataset, {"seconds": seconds, "expert_success_rate": made and made["success_rate"]}


def run_job(job: dict) -> dict:
    """One (seed, arm): its train run on the seed's dataset and its scores on the random draws."""
    from gcl import config
    from gcl.files import read_json
    from gcl.pipelines import stages
    from gcl.pipelines.config import stage_settings
    from gcl.pipelines.evaluate import canonical_variant

    t0 = time.perf_counter()
    root, dataset = Path(job["root"]), Path(job["dataset"])
    settings = config.merge(job["candidate"], {"seed": job["seed"], "workers": 1})
    run = cached_stage(stages.plan_train(stages.train_settings(settings, dataset), dataset), root)
    ev = cached_stage(stages.plan_eval(stage_settings("eval", {
        "conditions": job["conditions"], "count": job["count"], "seed": job["eval_seed"], "rollouts": 1,
        "workers": 1}), run), root)
    records = {canonical_variant(r): r for r in read_json(ev / "report.json")["records"]}
    task = read_json(run / "task" / "task.json")
    return {"success": float(records[VARIANT]["success_rate"]), "reward": float(records[VARIANT]["reward"]),
            "variants": {v: float(r["success_rate"]) for v, r in records.items()},
            "train_seconds": build_seconds(run), "eval_seconds": build_seconds(ev),
            "iterations": read_json(run / "run.json").get("iterations"), "horizon": task["horizon"],
            "training_demos": len(task["conditions"]["train"]), "seconds": time.perf_counter() - t0}


def collect(args: argparse.Namespace, root: Path, workers: int) -> dict:
    seeds = [int(s) for s in args.seeds.split(",")]
    inputs = {s: make_dataset(args, s, root) for s in seeds}
    extra = {} if args.iterations is None else {"iterations": args.iterations}
    arms = arms_of(args.candidates)
    jobs = [{"candidate": settings | (extra if arm != "bc" else {}), "arm": arm, "seed": s,
             "dataset": str(inputs[s][0]), "count": args.count, "eval_seed": args.eval_seed + s, "root": str(root),
             "conditions": args.conditions, "label": f"{arm} seed {s}"} for s in seeds for arm, settings in arms.items()]
    print(f"dataset_random_starts: {len(jobs)} runs on {workers} worker(s)", file=sys.stderr)
    done = {(j["seed"], j["arm"]): r for j, r in zip(jobs, run_grid(run_job, jobs, workers), strict=True)}
    per_seed = []
    for s in seeds:
        scored = {arm: done[(s, arm)] for arm in arms}
        per_seed.append({"seed": s, "inputs": inputs[s][1], **scored,
                         "at_least": {arm: scored[arm]["success"] >= scored["bc"]["success"] for arm in arms}})
    cells = {arm: {k: t_interval([p[arm][k] for p in per_seed]) for k in ("success", "reward")} for arm in arms}
    return {"count": args.count, "eval_seed": args.eval_seed, "conditions": args.conditions, "seeds": seeds,
            "variant": VARIANT, "arms": arms, "per_seed": per_seed, "cells": cells,
            "at_least": {arm: sum(p["at_least"][arm] for p in per_seed) for arm in arms}}


def table(result: dict) -> list[str]:
    """Markdown: one row per seed, then the mean ± 95 % CI over the seeds; the last column counts, per
    GCL arm, the seeds where its success is at least BC's."""
    arms = list(result["arms"])
    gcl_arms = [a for a in arms if a != "bc"]
    lines = ["| seed | T | " + " | ".join(f"{a}: success / env reward" for a in arms) + " | ≥ BC |",
             "|---|---|" + "---|" * len(arms) + "---|"]
    for p in result["per_seed"]:
        cells = [f"{100 * p[arm]['success']:.0f} % / {p[arm]['reward']:.3g}" for arm in arms]
        at_least = ", ".join("yes" if p["at_least"][a] else "no" for a in gcl_arms)
        lines.append(f"| {p['seed']} | {p['bc']['horizon']} | " + " | ".join(cells) + f" | {at_least} |")
    cells = [format_interval(result["cells"][arm]["success"], scale=100, unit=" %", decimals=0) + " / "
             + format_interval(result["cells"][arm]["reward"]) for arm in arms]
    counts = ", ".join(f"{result['at_least'][a]} of {len(result['per_seed'])}" for a in gcl_arms)
    lines.append("| mean ± 95 % CI |  | " + " | ".join(cells) + f" | {counts} seeds |")
    for a in gcl_arms:
        lines.append(f"\n{a}: `{json.dumps(result['arms'][a])}`")
    return lines


def candidate(text: str) -> dict:
    """``--candidates``: one JSON table of train settings."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as e:
        raise argparse.ArgumentTypeError(f"not a JSON table: {e}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError("expected a JSON table, e.g. '{\"iterations\": 6}'")
    return value


def add_arguments(p: argparse.ArgumentParser) -> None:
    """This study's options (benchmarks/paper/results.py parses its defaults)."""
    p.add_argument("--seeds", default="0,1,2,3,4", help="comma-separated; each its own demos, runs and draws")
    p.add_argument("--demos", type=int, default=12, help="demos in each seed's file")
    p.add_argument("--valid", type=int, default=2, help="of them, the file's valid (test) demos; the rest train")
    p.add_argument("--count", type=int, default=12, help="random conditions scored per seed")
    p.add_argument("--eval-seed", type=int, default=4242, help="the draws of seed s use eval seed E + s")
    p.add_argument("--iterations", type=int, default=None, help="GCL iterations (default: train's)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="grid processes (1: this process)")
    p.add_argument("--conditions", choices=("random", "val"), default="random",
                   help="random: the reported draws (eval seed); val: the task's val draws, for tuning only")
    p.add_argument("--candidates", nargs="+", type=candidate, default=[{}], metavar="JSON",
                   help="GCL train settings per arm ({}: the task's defaults); BC runs beside them")
    p.add_argument("--output", type=Path, default=Path(__file__).parents[1] / "results" / "dataset_random_starts")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(p)
    args = p.parse_args(argv)
    root = args.output.absolute()
    root.mkdir(parents=True, exist_ok=True)
    started, load = time.perf_counter(), os.getloadavg()
    result = collect(args, root, args.workers)
    draws = f"random starts per seed (eval seed {args.eval_seed} + seed)" if args.conditions == "random" \
        else "val draws (tuning only)"
    print(f"\nLift file, {args.demos - args.valid} training demos per seed: success and env reward (sum over "
          f"the horizon T) of variant {VARIANT!r} on {args.count} {draws}")
    print("\n".join(table(result)))
    result = {**provenance(), **result, "load_average_at_start": load}
    write_report(root, "dataset_random_starts.json", args, result, time.perf_counter() - started, args.workers)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
