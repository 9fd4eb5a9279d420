"""Speed of the cost learner on CPU with one thread (paper §6.1 network sizes).

Prints Algorithm 2 cost-update steps per second for the ~3k-parameter (2D navigation) and
~16k-parameter (peg insertion) neural costs of Eq. 2, and the time of one ``Cost.expand`` along
T = 100; then the 2D-navigation cost learnt from ``--conditions`` conditions at once (one shared cost,
a demo and a sample batch per condition each step). Usage:
``python benchmarks/speed/ioc_speed.py [--steps 200] [--repeats 3] [--conditions 4]``.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from gcl.ioc import CostLearner, IOCSettings, build_cost
from gcl.policy import init_random_controller

T = 100
CONFIGS = {  # name: (dX, dU, hidden, features) — paper §6.1
    "2d-navigation (~3k params)": (4, 2, (42, 42), 20),
    "peg-insertion (~16k params)": (26, 7, (42, 42), 100),
}


def _best_of(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--samples", type=int, default=50, help="stored background samples (per condition)")
    parser.add_argument("--conditions", type=int, default=4, help="conditions of the shared-cost run")
    args = parser.parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    print(f"cpu threads: 1, load average: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for name, (dX, dU, hidden, features) in CONFIGS.items():
        settings = IOCSettings(hidden=hidden, features=features, demo_batch_size=5, sample_batch_size=5,
                               learning_rate=1e-3)
        cost = build_cost("nn", dX, dU, settings, seed=0)
        demo_X = rng.normal(size=(10, T, dX)).cumsum(axis=1) * 0.1
        demo_U = rng.normal(size=(10, T, dU))
        learner = CostLearner(cost, demo_X, demo_U, settings, seed=0, progress=False)
        q = init_random_controller(np.zeros(dX), dU, T, variance=1.0)
        t0 = time.perf_counter()
        learner.add_samples(rng.normal(size=(args.samples, T, dX)).cumsum(axis=1) * 0.1,
                            rng.normal(size=(args.samples, T, dU)), q)
        t_add = time.perf_counter() - t0
        learner.update(5)  # warm-up
        t_upd = _best_of(lambda: learner.update(args.steps), args.repeats)
        X5, U5 = learner.store.X[:5], learner.store.U[:5]
        t_exp = _best_of(lambda: cost.expand(X5, U5), max(args.repeats, 5))
        print(f"{name}: {cost.num_parameters()} parameters, T={T}, batches 5 demos + 5 samples (+ demos in "
              f"background), lcr+mono on: {args.steps / t_upd:.1f} update steps/s; expand of 5 samples along "
              f"T={T}: {1e3 * t_exp:.1f} ms; add_samples({args.samples}): {1e3 * t_add:.1f} ms")
    _shared_cost(args, rng)


def _shared_cost(args: argparse.Namespace, rng: np.random.Generator) -> None:
    name, (dX, dU, hidden, features) = next(iter(CONFIGS.items()))
    C = args.conditions
    settings = IOCSettings(hidden=hidden, features=features, demo_batch_size=5, sample_batch_size=5,
                           learning_rate=1e-3)
    demo_X = rng.normal(size=(10 * C, T, dX)).cumsum(axis=1) * 0.1
    learner = CostLearner(build_cost("nn", dX, dU, settings, seed=0), demo_X, rng.normal(size=(10 * C, T, dU)),
                          settings, demo_conditions=np.repeat(np.arange(C), 10), seed=0, progress=False)
    for c in range(C):
        q = init_random_controller(np.full(dX, float(c)), dU, T, variance=1.0)
        learner.add_samples(rng.normal(size=(args.samples, T, dX)).cumsum(axis=1) * 0.1,
                            rng.normal(size=(args.samples, T, dU)), q, condition=c)
    learner.update(5)  # warm-up
    t_upd = _best_of(lambda: learner.update(args.steps), args.repeats)
    print(f"{name}, one cost for {C} conditions (10 demos + {args.samples} samples each), batches 5 + 5 per "
          f"condition: {args.steps / t_upd:.1f} update steps/s")


if __name__ == "__main__":
    main()
