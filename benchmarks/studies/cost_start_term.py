"""How much of a learned cost's verdict on demos against samples is the start alone (issue: Table 1).

A trajectory's learned cost Σ_t c_θ(x_t, u_t) splits into T·c_θ(x_1), a function of the start only
(the target's feature points, the cube's place: the context, which no controller changes), and the
rest, Σ_t [c_θ(x_t) − c_θ(x_1)] + w_u‖u_t‖², which is what the policy step can change. For each GCL run
directory given (a ``train`` output, e.g. of ``benchmarks/paper/paper_table1.py``'s cache) and each
condition it trained on, this scores the run's demos and M fresh rollouts of its final controller
there, and prints the mean of both parts. A cost that tells demos from samples by the start gives the
samples a far larger start term and a smaller (or negative) rest; one that learned the task gives the
samples the larger rest.

    .venv/bin/python benchmarks/studies/cost_start_term.py RUN [RUN ...] [--rollouts 5] [--output F.json]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repo root, for benchmarks.*
from benchmarks.common.bench_common import provenance  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from gcl.files import read_json, write_json  # noqa: E402


def parts(cost, Z: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per trajectory: the whole learned cost and its start term T·c_θ(x_1)."""
    with torch.no_grad():
        step, state = cost.step_and_state_costs(torch.as_tensor(Z), torch.as_tensor(U))
    return step.sum(-1).numpy(), state.shape[-1] * state[:, 0].numpy()


def study(run_dir: Path, rollouts: int, seed: int) -> list[dict]:
    from gcl.algorithms.rollouts import SampleRequest, rollout_seeds, sample_batch
    from gcl.pipelines.demos import load_demos
    from gcl.pipelines.run_dir import load_run

    run = load_run(run_dir)
    if not run.costs:
        raise SystemExit(f"{run_dir}: not a cost-learning run (method {run.method})")
    inputs = read_json(run_dir / "manifest.json")["inputs"]
    features = Path(inputs["features"]["path"]) if "features" in inputs else None
    demos = load_demos(Path(inputs["demos"]["path"]), run.task, run.features, features)
    rows = []
    for c in run.trained:
        cond = run.task.conditions(run.split, count=c + 1 if run.split in ("train", "val") else None)[c]
        samples = sample_batch(run.task, [SampleRequest(cond, run.final[c], rollout_seeds(rollouts, seed, c))],
                               run.features)[0]
        Cd, Sd = parts(run.costs[c], demos.Z, demos.U)
        Cs, Ss = parts(run.costs[c], samples.Z, samples.U)
        rows.append({"run": str(run_dir), "task": run.task.name, "method": run.method, "seed": run.settings.seed,
                     "condition": c, "start_relative": bool(run.settings.ioc.start_relative),
                     "demo_cost": float(Cd.mean()), "demo_start_term": float(Sd.mean()),
                     "demo_rest": float((Cd - Sd).mean()), "sample_cost": float(Cs.mean()),
                     "sample_start_term": float(Ss.mean()), "sample_rest": float((Cs - Ss).mean())})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path, help="train output folders (GCL, RelEnt or PI-IRL)")
    ap.add_argument("--rollouts", type=int, default=5, help="rollouts of each final controller")
    ap.add_argument("--seed", type=int, default=99, help="their noise seed (never one a run trained with)")
    ap.add_argument("--output", type=Path, help="JSON file for the rows, with the command, commit and date")
    args = ap.parse_args()
    rows = []
    print(f"{'task':>12} {'seed':>4} {'cond':>4} | {'demo: cost':>10} {'start':>9} {'rest':>9} | "
          f"{'samples: cost':>13} {'start':>9} {'rest':>9}")
    for run in args.runs:
        for r in study(run, args.rollouts, args.seed):
            rows.append(r)
            print(f"{r['task']:>12} {r['seed']:>4} {r['condition']:>4} | {r['demo_cost']:10.1f} "
                  f"{r['demo_start_term']:9.1f} {r['demo_rest']:9.1f} | {r['sample_cost']:13.1f} "
                  f"{r['sample_start_term']:9.1f} {r['sample_rest']:9.1f}", flush=True)
    if args.output:
        write_json(args.output, {**provenance(), "rows": rows})


if __name__ == "__main__":
    main()
