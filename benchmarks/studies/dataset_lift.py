"""Learning from a user's robomimic-format file, end to end: make → ingest → train (no task) → eval.

A robomimic-format Lift file of scripted demos (scripts/make_robomimic_lift.py, robosuite + h5py)
goes through the stages exactly as a user runs them; the script prints each stage's wall time and,
per test condition (the demos of the file's ``valid`` mask), the success of the initial controller
and of the GCL policy, and writes ``--output``/dataset_lift.json.

    .venv/bin/python benchmarks/studies/dataset_lift.py [--demos 12] [--valid 2] [--seed 0] [--iterations 10]
        [--rollouts 10] [--train-set traj_opt.kl_step=0.3 ...] [--output benchmarks/results/dataset_lift]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import gcl  # noqa: F401  (process defaults before mujoco)
from gcl import config
from gcl.files import read_json, write_json
from gcl.pipelines import stages
from gcl.pipelines.config import stage_settings
from gcl.pipelines.evaluate import canonical_variant

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repo root, so that a script run by its path imports benchmarks.*
from benchmarks.common.bench_common import cached_stage, train_overrides  # noqa: E402



def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--demos", type=int, default=12)
    p.add_argument("--valid", type=int, default=2)
    p.add_argument("--seed", type=int, default=0, help="the file's demos (cube placements) and the run's seed")
    p.add_argument("--iterations", type=int, default=None, help="GCL iterations (default: train's)")
    p.add_argument("--rollouts", type=int, default=10, help="eval rollouts per test condition and variant")
    p.add_argument("--train-set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="extra train settings (JSON values; TABLE.NAME for a nested one)")
    p.add_argument("--output", type=Path, default=Path(__file__).parents[1] / "results" / "dataset_lift")
    args = p.parse_args(argv)
    root = args.output.absolute()
    root.mkdir(parents=True, exist_ok=True)
    seconds: dict[str, float] = {}

    from gcl.pipelines.lift_file import make_lift_file

    source = root / f"lift_{args.demos}_{args.valid}_{args.seed}.hdf5"
    t0 = time.perf_counter()
    if not source.is_file():
        make_lift_file(source, demos=args.demos, valid=args.valid, seed=args.seed, images=False)
    seconds["make file"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    dataset = cached_stage(stages.plan_ingest(stage_settings("ingest", {}), source), root)
    seconds["ingest"] = time.perf_counter() - t0
    # no task: the demos' own robosuite environment, under the robosuite_<env> task file's defaults
    train = config.merge(train_overrides(args.train_set), {"seed": args.seed}
                         | ({"iterations": args.iterations} if args.iterations else {}))
    t0 = time.perf_counter()
    run = cached_stage(stages.plan_train(stages.train_settings(train, dataset), dataset), root)
    seconds["train"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    ev = cached_stage(stages.plan_eval(stage_settings("eval", {"conditions": "test", "rollouts": args.rollouts,
                                                               "seed": args.seed}), run), root)
    seconds["eval"] = time.perf_counter() - t0

    report = read_json(ev / "report.json")
    task = read_json(run / "task" / "task.json")
    by_variant = {canonical_variant(r): r for r in report["records"]}
    print(f"task: {task['env_name']}, horizon T={task['horizon']} (shortest training demo unless train.horizon), "
          f"state {task['state']['entries']}; {len(task['conditions']['train'])} training, "
          f"{len(task['conditions']['test'])} test conditions")
    print("test condition (demo)      initial   GCL controller")
    rows = []
    for i, cond in enumerate(task["conditions"]["test"]):
        init = by_variant["initial"]["per_condition"][i]["success_rate"]
        pol = by_variant["controller"]["per_condition"][i]["success_rate"]
        rows.append({"demo": cond["demo"], "initial": init, "controller": pol})
        print(f"  {i} ({cond['demo']:10s})           {100 * init:5.0f} %   {100 * pol:5.0f} %")
    print(f"  all                       {100 * by_variant['initial']['success_rate']:5.0f} %   "
          f"{100 * by_variant['controller']['success_rate']:5.0f} %")
    for stage, s in seconds.items():
        print(f"{stage:10s} {s:7.1f} s")
    out = {"command": " ".join(sys.argv), "date": time.strftime("%Y-%m-%d %H:%M"), "seconds": seconds,
           "per_condition": rows, "initial": by_variant["initial"]["success_rate"],
           "controller": by_variant["controller"]["success_rate"], "horizon": task["horizon"],
           "state": task["state"]["entries"], "load_average": os.getloadavg()[0]}
    write_json(root / "dataset_lift.json", out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
