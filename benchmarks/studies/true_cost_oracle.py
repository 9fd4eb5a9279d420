"""How far the policy optimiser gets under Fig. 2's protocol when the cost is the task's true one.

A diagnosis, not a method: the GCL loop of ``paper_fig2.py``'s runs (the same demos, the demo- or
random-fitted q_0, the same iterations × samples, MDGPS with its global policy, one run per
condition), with every cost learner replaced by the task's ground-truth cost c(x_t, u_t) (which no
learner ever sees) and no IOC step. Where the learned costs of GCL and RelEnt end far from the goal
and this oracle does not, the learned cost is what fails; where the oracle fails too, the optimiser
from that q_0 within that budget does, whatever the cost.

The true cost's expansion about each sample is by central finite differences of ``task.true_cost``
(exact to rounding for a quadratic cost such as reacher3's), averaged over the samples as the learned
costs' expansions are. Prints per seed and condition the final metric after each iteration and
writes ``--output``/true_cost_oracle.json (command, commit, date).

    .venv/bin/python benchmarks/studies/true_cost_oracle.py --task reacher3 --split val --conditions 0,1,2,3 \
        --seeds 10,11,12,13,14 [--iterations 17] [--samples-per-iter 5] [--init demo] --output DIR

With ``--output`` the same folder as a ``paper_fig2.py`` run, the demos come from its cache.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import gcl  # noqa: F401  (process defaults before numpy)

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repo root, so that a script run by its path imports benchmarks.*
from benchmarks.common.bench_common import provenance, run_grid, train_overrides  # noqa: E402
from benchmarks.common.stats import format_interval, t_interval  # noqa: E402
from benchmarks.paper.paper_fig2 import METRIC, demos_job  # noqa: E402

from gcl import config  # noqa: E402
from gcl.files import write_json  # noqa: E402

# central-difference step on (x_t, u_t); the true costs are smooth on this scale
STEP = 1e-4


class TrueCost:
    """The task's ground-truth per-step cost of one condition, with the learned cost's ``expand``."""

    def __init__(self, task: Any, condition: Any) -> None:
        self.task, self.condition = task, condition

    def expand(self, X: np.ndarray, U: np.ndarray) -> Any:
        """Quadratic model about each sample by central differences, averaged about the sample mean."""
        from gcl.ioc.expansion import average_expansion

        X, U = np.asarray(X, dtype=np.float64), np.asarray(U, dtype=np.float64)
        if X.ndim == 2:
            X, U = X[None], U[None]
        N, T, dX = X.shape
        dU = U.shape[2]
        n = dX + dU
        V = np.concatenate([X, U], axis=2)
        eye = STEP * np.eye(n)
        # perturbations: 0, ±h e_i, and (±h e_i ± h e_j) for i < j
        pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
        offsets = [np.zeros(n), *eye, *(-eye)]
        for i, j in pairs:
            offsets += [eye[i] + eye[j], eye[i] - eye[j], -eye[i] + eye[j], -eye[i] - eye[j]]
        D = np.asarray(offsets)                                      # (P, n)
        P = len(D)
        W = V[:, None] + D[None, :, None, :]                         # (N, P, T, n)
        flat = W.reshape(N * P, T, n)
        c = self.task.true_cost(flat[..., :dX], flat[..., dX:], self.condition).reshape(N, P, T)
        c0, plus, minus = c[:, 0], c[:, 1:1 + n], c[:, 1 + n:1 + 2 * n]
        g = np.moveaxis((plus - minus) / (2 * STEP), 1, 2)           # (N, T, n)
        H = np.empty((N, T, n, n))
        diag = (plus - 2 * c0[:, None] + minus) / STEP**2            # (N, n, T)
        for i in range(n):
            H[:, :, i, i] = diag[:, i]
        for k, (i, j) in enumerate(pairs):
            q = c[:, 1 + 2 * n + 4 * k: 1 + 2 * n + 4 * k + 4]
            hij = (q[:, 0] - q[:, 1] - q[:, 2] + q[:, 3]) / (4 * STEP**2)
            H[:, :, i, j] = H[:, :, j, i] = hij
        return average_expansion(X, U, c0, g[..., :dX], g[..., dX:], H[..., :dX, :dX], H[..., dX:, dX:],
                                 H[..., dX:, :dX])


class _Oracle:
    """What :class:`GuidedCostLearning` asks of a cost learner: its cost, and no IOC."""

    def __init__(self, cost: TrueCost) -> None:
        self.cost = cost


def run_job(job: dict) -> dict:
    """One seed: the loop under the true cost; the final metric of every condition per iteration."""
    from gcl.algorithms.executor import open_executor, using
    from gcl.algorithms.gcl_loop import GuidedCostLearning, Problem, train_conditions
    from gcl.envs import get_task
    from gcl.perception.training import single_thread
    from gcl.pipelines import stages
    from gcl.pipelines.demos import load_demos

    t0 = time.perf_counter()
    demos = Path(demos_job(job)["demos"])
    settings = stages.train_settings(config.merge(job["overrides"], {
        "task": job["task"], "seed": job["seed"], "iterations": job["iterations"], "workers": 1,
        "init": {"source": job["init"]}, "split": job["split"], "conditions": job["conditions"],
        "samples_per_iter": job["samples_per_iter"]}), demos)
    task = get_task(job["task"])
    demo_set = load_demos(demos, task)
    problem = Problem(task, settings, demo_set, train_conditions(task, settings, demo_set), None)

    class Oracle(GuidedCostLearning):
        def learner_of(self, i: int) -> tuple[Any, int]:
            return _Oracle(TrueCost(self.task, self.controllers[i].condition)), 0

        def add_samples(self, drawn: list, fixed: list) -> None:
            return None

        def update_costs(self) -> list[dict[str, Any]]:
            return [{"loss": 0.0, "ioc": 0.0} for _ in self.learners]

    metric = job["metric"]
    with single_thread(), open_executor(1) as ex, using(ex):
        alg = Oracle.start(problem)
        while alg.iteration < settings.iterations:
            alg.iterate()
        alg.score_final()
    curves = {int(c["condition"]): [] for c in alg.history[0].conditions}
    for record in alg.history:
        for c in record.conditions:
            curves[int(c["condition"])].append(float(c[metric]))
    return {"seed": job["seed"], "curves": curves, "seconds": time.perf_counter() - t0}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", required=True, choices=sorted(METRIC))
    p.add_argument("--split", default="val", choices=("val", "test"))
    p.add_argument("--conditions", default="0,1,2,3")
    p.add_argument("--seeds", default="10,11,12,13,14")
    p.add_argument("--episodes", type=int, default=8, help="expert demos per seed (q_0's fit)")
    p.add_argument("--iterations", type=int, default=17)
    p.add_argument("--samples-per-iter", type=int, default=5)
    p.add_argument("--init", default="demo", choices=("demo", "random"))
    p.add_argument("--train-set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="extra train settings (JSON values; TABLE.NAME for a nested one)")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--output", type=Path, required=True)
    args = p.parse_args(argv)

    conditions = [int(c) for c in args.conditions.split(",")]
    jobs = [{"task": args.task, "seed": int(s), "metric": METRIC[args.task], "root": str(args.output.absolute()),
             "episodes": args.episodes, "conditions": conditions, "iterations": args.iterations,
             "samples_per_iter": args.samples_per_iter, "init": args.init, "split": args.split,
             "overrides": train_overrides(args.train_set), "label": f"{args.task} oracle seed {s}"}
            for s in args.seeds.split(",")]
    t0 = time.perf_counter()
    done = run_grid(run_job, jobs, args.workers)
    finals = []
    for r in done:
        ends = [r["curves"][c][-1] for c in conditions]
        finals.append(float(np.mean(ends)))
        print(f"seed {r['seed']}: " + "; ".join(f"c{c} " + " ".join(f"{v:.3g}" for v in r["curves"][c])
                                               for c in conditions))
    print(f"{args.task} oracle (true cost), final {METRIC[args.task]} per seed: "
          + " / ".join(f"{v:.3g}" for v in finals) + f"; mean {format_interval(t_interval(finals))}")
    args.output.mkdir(parents=True, exist_ok=True)
    write_json(args.output / "true_cost_oracle.json", provenance() | {
        "settings": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
        "per_seed": done, "final_per_seed": finals, "seconds": time.perf_counter() - t0})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
