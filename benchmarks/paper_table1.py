"""Reproduce paper Table 1 (short version): success of RelEnt IRL, the GCL policy and GCL reopt.

Our stand-ins for the PR2 tasks (paper §6.2): ``reach_visual`` for pouring (the target is only
visible in the camera image, so the cost must use spatial-autoencoder feature points; NN and
affine cost) and ``lift`` (robosuite Lift, state only; NN cost) for the manipulation task.
Columns: "RelEnt IRL" = the controller optimised under the RelEnt cost (fixed demo-fitted sampler),
"GCL q(u|x)" = the controller learned with GCL, "GCL reopt" = a controller optimised from q_0
under the learned GCL cost. Sample counts are for IOC, omitting those used to optimise a learned
cost (as in the paper's table).

Stages go through the stage cache under ``--output``/cache. Writes ``--output``/paper_table1.json.

    .venv/bin/python benchmarks/paper_table1.py [--tasks reach_visual,lift] [--iterations 12]
        [--conditions 0,1] [--episodes 4] [--epochs 30] [--rollouts 20] [--reopt-iterations 12] [--kl-step 0.3]
        [--init-variance 0.03] [--train-set ioc.lcr_weight=0 ...]

``--init-variance`` sets the exploration variance of q_0 (a fraction of the squared half action
range) for every task. By default each task gets a noisier q_0 than its own default (``NOISY_Q0``),
so the demo-fitted q_0 fails on its own about half the time or more, as the paper's "roughly
tracked the average trajectory" q_0 did, and the methods have something to fix. With the tasks'
own defaults every method succeeded in every rollout, which cannot tell them apart.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import gcl  # noqa: F401  (process defaults before mujoco)

import torch

from gcl import config
from gcl.files import read_json, write_json
from gcl.pipelines import stages

from bench_common import cached_stage, train_overrides  # noqa: E402  (benchmarks/ is the script's folder)

VISION_TASKS = ("reach_visual",)
# q_0's exploration variance per task: its demo-fitted q_0 alone succeeded in 55 % (reach_visual)
# and 28-35 % (lift) of the rollouts with these
NOISY_Q0 = {"reach_visual": 0.1, "lift": 0.03}




def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", default="reach_visual,lift")
    p.add_argument("--costs", default="nn,affine", help="cost parameterisations for the vision task")
    p.add_argument("--iterations", type=int, default=12,
                   help="GCL iterations (12 x 5 = 60 IOC samples; the paper used 75-130; with 4 the GCL policy fell below q_0)")
    p.add_argument("--kl-step", type=float, default=0.3, help="ε per time step (the demo's: stay near the demo-fitted q_0)")
    p.add_argument("--samples-per-iter", type=int, default=5)
    p.add_argument("--ioc-steps", type=int, default=100)
    p.add_argument("--conditions", default="0,1", help="training conditions")
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--image-size", type=int, default=64)
    p.add_argument("--epochs", type=int, default=30, help="spatial autoencoder epochs (the demo's)")
    p.add_argument("--points", type=int, default=16, help="feature points before pruning (the demo's)")
    p.add_argument("--rollouts", type=int, default=20, help="evaluation rollouts per condition")
    p.add_argument("--reopt-iterations", type=int, default=12, help="policy steps of GCL reopt (as many as training)")
    p.add_argument("--init-variance", type=float, default=None,
                   help="of q_0, for every task (default: per task, " + ", ".join(f"{t} {v}" for t, v in NOISY_Q0.items())
                   + "; others: the task's own)")
    p.add_argument("--train-set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="extra train settings (JSON values; TABLE.NAME for a nested one), e.g. ioc.lcr_weight=0")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--output", type=Path, default=Path(__file__).parent / "results")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    root = args.output.absolute()
    root.mkdir(parents=True, exist_ok=True)
    conditions = [int(c) for c in args.conditions.split(",")]
    started = time.perf_counter()
    rows = []
    for task in args.tasks.split(","):
        t0 = time.perf_counter()
        vision = task in VISION_TASKS
        ingest = {"generate": task, "episodes": args.episodes, "seed": args.seed,
                  "image_size": [args.image_size, args.image_size]}
        demos = cached_stage(stages.plan_ingest(ingest), root)
        variance = NOISY_Q0.get(task) if args.init_variance is None else args.init_variance
        train_base = config.merge({"task": task, "conditions": conditions, "iterations": args.iterations,
                                   "samples_per_iter": args.samples_per_iter, "ioc_steps": args.ioc_steps,
                                   "seed": args.seed, "demos": demos,
                                   # no variance given: the task's own (gcl/configs/tasks/<task>.toml)
                                   "init": {"source": "demo"} | ({} if variance is None else {"variance": variance}),
                                   "traj_opt": {"kl_step": args.kl_step}},
                                  train_overrides(args.train_set))
        if vision:
            train_base["features"] = cached_stage(stages.plan_features(
                {"dataset": demos, "autoencoder": {"points": args.points}, "training": {"epochs": args.epochs},
                 "seed": args.seed}), root)
        for cost in (args.costs.split(",") if vision else ["nn"]):
            scores = {}
            for method in ("relent", "gcl"):
                run = cached_stage(stages.plan_train(config.merge(train_base, {"ioc": {"method": method},
                                                                                  "cost": cost})), root)
                ev = cached_stage(stages.plan_eval({"run": run, "conditions": "train", "rollouts": args.rollouts,
                                                      "reoptimize": method == "gcl",
                                                      "reopt_iterations": args.reopt_iterations,
                                                      "seed": args.seed}), root)
                report = read_json(ev / "report.json")
                for rec in report["records"]:
                    scores[(method, rec["variant"])] = rec
            rows.append({
                "task": task, "cost": cost, "vision": vision, "seconds": time.perf_counter() - t0,
                "relent": scores[("relent", "policy")], "gcl_policy": scores[("gcl", "policy")],
                "gcl_reopt": scores[("gcl", "reopt")], "initial": scores[("gcl", "initial")],
            })
    print(f"\n{'task (cost)':26s} {'initial q0':>12s} {'RelEnt IRL':>12s} {'GCL q(u|x)':>12s} {'GCL reopt':>12s}")
    for r in rows:
        cells = [f"{100 * r[k]['success_rate']:.0f}%" for k in ("initial", "relent", "gcl_policy", "gcl_reopt")]
        print(f"{r['task'] + ' (' + r['cost'] + ')':26s} " + " ".join(f"{c:>12s}" for c in cells))
        samples = [str(r[k]["samples"]) for k in ("initial", "relent", "gcl_policy", "gcl_reopt")]
        print(f"{'  # samples':26s} " + " ".join(f"{s:>12s}" for s in samples))
        dists = [f"{r[k]['final_distance']:.3g}" for k in ("initial", "relent", "gcl_policy", "gcl_reopt")]
        print(f"{'  final distance':26s} " + " ".join(f"{d:>12s}" for d in dists))
    seconds = time.perf_counter() - started
    load = os.getloadavg()
    write_json(root / "paper_table1.json", {"settings": vars(args) | {"output": str(root)}, "rows": rows,
                                            "seconds": seconds, "load_average": load})
    print(f"\nwrote {root / 'paper_table1.json'} in {seconds:.0f} s (load average {load[0]:.1f} on "
          f"{os.cpu_count()} cores)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
