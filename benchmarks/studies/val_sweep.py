"""Tune on the val split: one setting's candidates, GCL (and BC beside it) over several seeds.

Each seed is the whole protocol: expert demos generated with that seed, a train run per candidate
(and one BC run on the same demos), and ``eval --conditions val --count N``: fixed draws of the
task's condition distribution that no reported benchmark scores (those use test or random draws).
Prints one JSON line per (candidate, seed) and a table of each variant's success, mean and 95 %
t interval over the seeds; writes the rows to ``--output``/val_sweep.json with the command, commit
and date. docs/tuning.md cites the command behind each decision it records.

    .venv/bin/python benchmarks/studies/val_sweep.py --task reacher3 --seeds 0,1,2,3,4 \
        --candidates '{"traj_opt": {"kl_step": 1.0}}' '{"traj_opt": {"kl_step": 0.3}}' [--bc] \
        [--episodes 8] [--count 20] [--workers 2]
    .venv/bin/python benchmarks/studies/val_sweep.py --task reach_visual --features '{"autoencoder": {"points": 16,
        "temperature": 0.05}, "training": {"epochs": 30}}' --image-size 64 --episodes 25 --candidates '{}'

With ``--features`` each seed's demos are recorded with camera frames (``--image-size``) and its
feature points learned once (features stage settings as a JSON table, the seed added); every
candidate of that seed then trains on them (``train --features``), as a vision task's user does.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repo root, so that a script run by its path imports benchmarks.*
from benchmarks.common.bench_common import build_seconds, cached_stage, provenance, run_grid  # noqa: E402
from benchmarks.common.stats import format_interval, t_interval  # noqa: E402

from gcl import config
from gcl.files import read_json, write_json


def run_job(job: dict) -> dict:
    """One (candidate, seed): its demos, its train run and the val scores of every variant."""
    from gcl.pipelines import stages
    from gcl.pipelines.config import stage_settings
    from gcl.pipelines.evaluate import canonical_variant

    t0 = time.perf_counter()
    root = Path(job["root"])
    vision = job.get("features") is not None
    demos = cached_stage(stages.plan_ingest(stage_settings("ingest", {
        "generate": job["task"], "episodes": job["episodes"], "seed": job["seed"],
        **({"conditions": job["demo_conditions"]} if job.get("demo_conditions") else {}),
        **({"image_size": [job["image_size"]] * 2} if vision else {})})), root)
    features = None
    if vision:
        features = cached_stage(stages.plan_features(stage_settings(
            "features", config.merge(job["features"], {"seed": job["seed"]})), demos), root)
    settings = config.merge(job["candidate"], {"task": job["task"], "seed": job["seed"], "workers": 1})
    run = cached_stage(stages.plan_train(stages.train_settings(settings, demos), demos, features), root)
    # "val" unless a caller scores other draws (benchmarks/paper/bc_vs_global.py: random ones, its own seed)
    ev = cached_stage(stages.plan_eval(stage_settings("eval", {
        "conditions": job.get("conditions", "val"), "count": job["count"],
        "seed": job.get("eval_seed", job["seed"]), "rollouts": job["rollouts"], "workers": 1}), run), root)
    records = {canonical_variant(r): r for r in read_json(ev / "report.json")["records"]}
    return {"success": {v: float(r["success_rate"]) for v, r in records.items()},
            "final_distance": {v: float(r["final_distance"]) for v, r in records.items()},
            "true_cost": {v: float(r["true_cost"]) for v, r in records.items() if "true_cost" in r},
            "train_seconds": build_seconds(run), "iterations": read_json(run / "run.json")["iterations"],
            # the controllers' success on their own samples at their training conditions, per iteration
            # (none for BC, which has no controllers)
            "training_success": [float(h["success_rate"]) for h in read_json(run / "history.json")
                                 if "success_rate" in h],
            "seconds": time.perf_counter() - t0}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", required=True)
    p.add_argument("--candidates", nargs="+", default=["{}"], metavar="JSON",
                   help="train settings of each candidate, as a JSON table ({} = the defaults)")
    p.add_argument("--bc", action="store_true", help="also train BC (ioc.method bc) on the same demos")
    p.add_argument("--seeds", default="0,1,2,3,4")
    p.add_argument("--episodes", type=int, default=8, help="expert demos per seed")
    p.add_argument("--count", type=int, default=20, help="val conditions scored")
    p.add_argument("--rollouts", type=int, default=3, help="rollouts per val condition and variant")
    p.add_argument("--features", default=None, metavar="JSON",
                   help="learn feature points from the demos' frames with these features settings and train on them")
    p.add_argument("--image-size", type=int, default=64, help="square camera frames of the demos (with --features)")
    p.add_argument("--demo-conditions", type=int, default=None, metavar="C",
                   help="training conditions the demos are generated on, round robin (ingest --conditions; "
                   "default: the task's fixed ones)")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--output", type=Path, default=Path(__file__).parents[1] / "results" / "val_sweep")
    args = p.parse_args(argv)
    try:
        candidates = [json.loads(c) for c in args.candidates]
    except json.JSONDecodeError as e:
        p.error(f"--candidates: not a JSON table: {e}")
    if not all(isinstance(c, dict) for c in candidates):
        p.error("--candidates: each must be a JSON table, e.g. '{\"iterations\": 20}'")
    try:
        features = None if args.features is None else json.loads(args.features)
    except json.JSONDecodeError as e:
        p.error(f"--features: not a JSON table: {e}")
    if features is not None and not isinstance(features, dict):
        p.error("--features: must be a JSON table of features settings, e.g. '{\"training\": {\"epochs\": 30}}'")
    if args.bc:
        candidates.append({"ioc": {"method": "bc"}})
    seeds = [int(s) for s in args.seeds.split(",")]
    root = args.output.absolute()
    jobs = [{"task": args.task, "candidate": c, "seed": s, "episodes": args.episodes, "count": args.count,
             "rollouts": args.rollouts, "root": str(root), "features": features, "image_size": args.image_size,
             "demo_conditions": args.demo_conditions,
             "label": f"{json.dumps(c)} seed {s}"}
            for c in candidates for s in seeds]
    results = run_grid(run_job, jobs, args.workers)
    rows = []
    for job, result in zip(jobs, results, strict=True):
        row = {"candidate": job["candidate"], "seed": job["seed"], **result}
        rows.append(row)
        print(json.dumps(row), flush=True)
    write_json(root / "val_sweep.json", {**provenance(), "settings": {k: str(v) for k, v in vars(args).items()},
                                         "rows": rows})
    print(f"\n{args.task}: success on {args.count} val conditions, mean and 95 % CI over seeds {args.seeds}")
    variants = sorted({v for r in rows for v in r["success"]})
    print("| candidate | " + " | ".join(variants) + " | per seed (global, else controller) |")
    print("|---|" + "---|" * (len(variants) + 1))
    for c in candidates:
        sel = [r for r in rows if r["candidate"] == c]
        cells = []
        for v in variants:
            values = [r["success"][v] for r in sel if v in r["success"]]
            cells.append(format_interval(t_interval(values), scale=100, unit=" %", decimals=0) if values else "—")
        main_variant = "global" if all("global" in r["success"] for r in sel) else "controller"
        per_seed = ", ".join(f"{100 * r['success'][main_variant]:.0f}" for r in sel)
        print(f"| `{json.dumps(c)}` | " + " | ".join(cells) + f" | {per_seed} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
