"""Time one trajectory update of gcl.policy: GMM prior update + dynamics fit + LQR with dual search on η.

For state dims 4, 20, 40 (dU = dX/2) and T = 50, 100, with 5 samples per iteration from a random stable
linear system under a quadratic cost. The prior's buffer is filled first (4 iterations), then each
timed iteration samples, updates the prior (warm-started EM), fits the dynamics and updates the
controller. Prints the median and the split. Usage: python benchmarks/speed/policy_speed.py [--repeats 5]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from gcl.policy import (CostExpansion, DynamicsPrior, DynamicsPriorSettings, TrajectoryOptimizer,  # noqa: E402
                        TrajOptSettings, fit_dynamics, init_random_controller, initial_state_distribution)


def make_problem(dX: int, dU: int, T: int, rng: np.random.Generator):
    A = np.eye(dX) + 0.05 * rng.standard_normal((dX, dX)) / np.sqrt(dX)
    A /= max(1.0, np.abs(np.linalg.eigvals(A)).max() / 0.99)
    B = 0.1 * rng.standard_normal((dX, dU))
    zeros = np.zeros
    e = CostExpansion(zeros((T, dX)), zeros((T, dU)), zeros(T), zeros((T, dX)), zeros((T, dU)),
                      np.broadcast_to(np.eye(dX), (T, dX, dX)).copy(),
                      np.broadcast_to(0.1 * np.eye(dU), (T, dU, dU)).copy(), zeros((T, dU, dX)))
    return A, B, e


def sample(A, B, ctrl, x0, n, rng):
    T, dX, dU = ctrl.horizon, ctrl.dX, ctrl.dU
    X, U = np.empty((n, T, dX)), np.empty((n, T, dU))
    x = x0 + 0.01 * rng.standard_normal((n, dX))
    for t in range(T):
        X[:, t] = x
        U[:, t] = x @ ctrl.K[t].T + ctrl.k[t] + rng.standard_normal((n, dU)) @ ctrl.chol[t].T
        x = x @ A.T + U[:, t] @ B.T + 0.01 * rng.standard_normal((n, dX))
    return X, U


def bench(dX: int, T: int, repeats: int, warmup: int, seed: int = 0) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    dU = dX // 2
    A, B, e = make_problem(dX, dU, T, rng)
    x0 = rng.standard_normal(dX)
    ctrl = init_random_controller(x0, dU, T, variance=1.0)
    prior = DynamicsPrior(DynamicsPriorSettings(), seed=seed)
    opt = TrajectoryOptimizer(TrajOptSettings(kl_step=0.5, min_step_mult=0.01, max_step_mult=10.0))
    times: dict[str, list[float]] = {"prior": [], "fit": [], "lqr": [], "total": [], "dual": []}
    for i in range(warmup + repeats):
        X, U = sample(A, B, ctrl, x0, 5, rng)
        t0 = time.perf_counter()
        prior.update(X, U)
        t1 = time.perf_counter()
        dyn = fit_dynamics(X, U, prior)
        t2 = time.perf_counter()
        r = opt.update(ctrl, dyn, *initial_state_distribution(X), e)
        t3 = time.perf_counter()
        ctrl = r.controller
        if i >= warmup:
            for key, val in (("prior", t1 - t0), ("fit", t2 - t1), ("lqr", t3 - t2), ("total", t3 - t0),
                             ("dual", r.dual_iterations)):
                times[key].append(val)
    return {key: float(np.median(v)) for key, v in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--warmup", type=int, default=4)
    args = parser.parse_args()
    configs = [(dX, T) for dX in (4, 20, 40) for T in (50, 100)]
    rows = []
    for dX, T in tqdm(configs, desc="policy_speed", file=os.sys.stderr):
        rows.append((dX, T, bench(dX, T, args.repeats, args.warmup)))
    print(f"load average: {' '.join(f'{x:.2f}' for x in os.getloadavg())}  (5 samples, dU = dX/2, "
          f"median of {args.repeats})")
    print(f"{'dX':>4} {'dU':>4} {'T':>5} {'update s':>9} {'prior s':>8} {'fit s':>7} {'lqr+dual s':>10} {'dual its':>8}")
    for dX, T, r in rows:
        print(f"{dX:>4} {dX // 2:>4} {T:>5} {r['total']:>9.3f} {r['prior']:>8.3f} {r['fit']:>7.3f} "
              f"{r['lqr']:>10.3f} {r['dual']:>8.0f}")


if __name__ == "__main__":
    main()
