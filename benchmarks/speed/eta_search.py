"""The η dual search on concave-cost problems (Q_uu not PD at small η): the KL reached vs ε, side by side
for the previous rule (η raised by doubled increments, the first PD η taken as the lower end of the
bracket; reimplemented here) and the current one (:class:`gcl.policy.TrajectoryOptimizer`, which
bisects between the last failing η and the first PD one).

Problems (T = 25), each from three starting η (the warm start of the last update):
  decoupled  x' = x, c = ½x² − ½·2u² + ½u, q̄ = N(0, 1): η* = 2, ε = 2T
  dblint     the 2-D double integrator of the policy tests, luu = −20 I: η* = 20, ε = 2T
  random     a random stable 6-D system, dU = 3, luu with eigenvalues in [−4, 1] and a random lux
             (as a learned cost's expansion can be), ε = T
Usage: python benchmarks/speed/eta_search.py [--seed 0] [--repeats 5]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import gcl.policy.optimizer as optimizer  # noqa: E402
from gcl.policy import (CostExpansion, LinearDynamics, LinearGaussianController, LQRCost,  # noqa: E402
                        TrajectoryOptimizer, TrajOptSettings, forward, init_random_controller, kl_divergence)
from gcl.policy.lqr import NotPositiveDefinite, backward, kl_cost_terms  # noqa: E402

T = 25


# ---- the problems ---------------------------------------------------------------------------------

def decoupled():
    q_bar = LinearGaussianController(np.zeros((T, 1, 1)), np.zeros((T, 1)), np.ones((T, 1, 1)))
    dyn = LinearDynamics(np.tile(np.array([[1.0, 0.0]]), (T - 1, 1, 1)), np.zeros((T - 1, 1)),
                         np.full((T - 1, 1, 1), 1e-6))
    z = np.zeros
    cost = CostExpansion(z((T, 1)), z((T, 1)), z(T), z((T, 1)), np.full((T, 1), 0.5), np.ones((T, 1, 1)),
                         np.full((T, 1, 1), -2.0), z((T, 1, 1)))
    return q_bar, dyn, np.zeros(1), np.eye(1), cost, 2.0


def double_integrator():
    dX, dU, dt = 4, 2, 0.1
    A = np.eye(dX)
    A[0, 2] = A[1, 3] = dt
    B = np.zeros((dX, dU))
    B[2, 0] = B[3, 1] = dt
    dyn = LinearDynamics(np.tile(np.hstack([A, B]), (T - 1, 1, 1)), np.zeros((T - 1, dX)),
                         np.tile(1e-6 * np.eye(dX), (T - 1, 1, 1)))
    lxx = np.tile(np.diag([100.0, 100.0, 10.0, 10.0]), (T, 1, 1))
    lxx[-1] *= 10.0
    z = np.zeros
    cost = CostExpansion(z((T, dX)), z((T, dU)), z(T), z((T, dX)), z((T, dU)), lxx,
                         np.tile(-20.0 * np.eye(dU), (T, 1, 1)), z((T, dU, dX)))
    x0 = np.array([1.0, -1.0, 0.0, 0.0])
    q_bar = init_random_controller(x0, dU, T, variance=1.0)
    return q_bar, dyn, x0, 0.09 * np.eye(dX), cost, 2.0


def random_system(seed: int):
    rng = np.random.default_rng(seed)
    dX, dU = 6, 3
    A = np.eye(dX) + 0.1 * rng.standard_normal((dX, dX)) / np.sqrt(dX)
    A /= max(1.0, np.abs(np.linalg.eigvals(A)).max() / 0.98)
    B = 0.2 * rng.standard_normal((dX, dU))
    dyn = LinearDynamics(np.tile(np.hstack([A, B]), (T - 1, 1, 1)), np.zeros((T - 1, dX)),
                         np.tile(1e-4 * np.eye(dX), (T - 1, 1, 1)))
    Q = rng.standard_normal((T, dU, dU))
    V = np.linalg.qr(Q)[0]
    luu = V @ (rng.uniform(-4.0, 1.0, (T, dU))[:, :, None] * np.swapaxes(V, 1, 2))
    lux = 0.5 * rng.standard_normal((T, dU, dX))
    lxx = np.tile(np.eye(dX), (T, 1, 1)) + np.swapaxes(lux, 1, 2) @ lux  # Czz's x-block dominates
    cost = CostExpansion(np.zeros((T, dX)), np.zeros((T, dU)), np.zeros(T), rng.standard_normal((T, dX)),
                         rng.standard_normal((T, dU)), lxx, luu, lux)
    x0 = rng.standard_normal(dX)
    q_bar = init_random_controller(x0, dU, T, variance=0.5)
    return q_bar, dyn, x0, 0.01 * np.eye(dX), cost, 1.0


# ---- the previous rule, reimplemented ------------------------------------------------------------

def old_update(q_bar, dyn, x0_mean, x0_cov, expansion, settings: TrajOptSettings, eta_start: float):
    """The previous dual search: η raised (η₀ + δ, δ doubling) until PD, that η the new lower end."""
    s = settings
    omega = 1.0 if s.max_ent else 0.0
    cost = LQRCost.from_expansion(expansion)
    Pzz, pz = kl_cost_terms(q_bar)
    passes = 0

    def solve(eta):
        nonlocal passes
        eta0, delta, raised = eta, max(s.pd_eta_step, 1e-3 * eta), False
        while True:
            a, b = 1.0 / (eta + omega), eta / (eta + omega)
            passes += 1
            try:
                return backward(a * cost.Czz + b * Pzz, a * cost.cz + b * pz, dyn, q_bar.dX), eta, raised
            except NotPositiveDefinite:
                raised, eta, delta = True, eta0 + delta, 2.0 * delta

    def evaluate(eta):
        new, eta, raised = solve(eta)
        mu, sigma = forward(new, dyn, x0_mean, x0_cov)
        return new, eta, raised, float(kl_divergence(new, q_bar, mu, sigma).sum())

    def next_eta(lo, hi, kl_lo, kl_hi, target):
        if kl_hi is not None and kl_lo is None:
            return lo
        if kl_lo is not None and kl_hi is None:
            return min(math.sqrt(lo * hi), 10.0 * lo)
        a, b = math.log(lo), math.log(hi)
        fa, fb = math.log(kl_lo) - math.log(target), math.log(max(kl_hi, 1e-300)) - math.log(target)
        x = a + (b - a) * fa / (fa - fb) if fa != fb else 0.5 * (a + b)
        return math.exp(min(max(x, a + 0.1 * (b - a)), b - 0.1 * (b - a)))

    target = s.kl_step * q_bar.horizon
    tol = s.kl_tolerance
    lo, hi = s.min_eta, s.max_eta
    kl_lo = kl_hi = None
    eta = float(np.clip(eta_start, lo, hi))
    tried, converged, its = [], False, 0
    for its in range(1, s.max_dual_iterations + 1):
        new, eta, raised, kl = evaluate(eta)
        tried.append((eta, kl, new))
        if raised and eta > lo:
            lo, kl_lo = eta, None
        if abs(kl - target) <= tol * target:
            converged = True
            break
        if kl < target:
            if eta <= lo * (1.0 + 1e-9):
                converged = True
                break
            hi, kl_hi = eta, kl
        else:
            lo, kl_lo = eta, kl
        if hi <= lo * (1.0 + 1e-9):
            break
        eta = next_eta(lo, hi, kl_lo, kl_hi, target)
    eta, kl, _ = tried[-1]
    if kl > target * (1.0 + tol):
        feasible = [r for r in tried if r[1] <= target * (1.0 + tol)]
        if feasible:
            eta, kl, _ = max(feasible, key=lambda r: r[1])
        else:
            eta = max(r[0] for r in tried)
            while kl > target * (1.0 + tol) and eta < s.max_eta:
                _, eta, _, kl = evaluate(min(10.0 * eta, s.max_eta))
                its += 1
    return dict(eta=eta, kl=kl, target=target, converged=converged, its=its, passes=passes)


def new_update(q_bar, dyn, x0_mean, x0_cov, expansion, settings: TrajOptSettings, eta_start: float):
    passes = 0
    solve = optimizer.backward

    def counted(*args):
        nonlocal passes
        passes += 1
        return solve(*args)

    opt = TrajectoryOptimizer(settings)
    opt.eta = eta_start
    optimizer.backward = counted  # counts the backward passes of the search
    try:
        r = opt.update(q_bar, dyn, x0_mean, x0_cov, expansion)
    finally:
        optimizer.backward = solve
    return dict(eta=r.eta, kl=r.kl, target=r.kl_target, converged=r.converged, its=r.dual_iterations,
                passes=passes)


def timed(repeats: int, fn, *args):
    """``fn(*args)`` with the median wall time of ``repeats`` runs (ms)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn(*args)
        times.append(time.perf_counter() - t0)
    out["ms"] = 1e3 * float(np.median(times))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0, help="seed of the random problem")
    parser.add_argument("--repeats", type=int, default=5, help="runs per timing (median)")
    args = parser.parse_args()
    problems = {"decoupled": decoupled(), "dblint": double_integrator(), "random": random_system(args.seed)}
    print(f"load average: {' '.join(f'{x:.2f}' for x in os.getloadavg())}  (T = {T}; default "
          f"TrajOptSettings but kl_step; old = previous rule, new = current; ms: median of {args.repeats})")
    head = (f"{'problem':<10} {'max_ent':>7} {'eta0':>6} | {'eps':>5} | {'KL old':>7} {'KL new':>7} | "
            f"{'KL/eps old':>10} {'new':>5} | {'eta old':>8} {'eta new':>8} | {'conv old':>8} {'new':>5} | "
            f"{'passes old':>10} {'new':>4} | {'ms old':>6} {'new':>6}")
    print(head)
    print("-" * len(head))
    ratios = {"old": [], "new": []}
    for name, (q_bar, dyn, x0, S0, cost, kl_step) in problems.items():
        for max_ent in (False, True):
            settings = TrajOptSettings(kl_step=kl_step, max_ent=max_ent)
            for eta0 in (1e-3, 1.0, 1e3):
                o = timed(args.repeats, old_update, q_bar, dyn, x0, S0, cost, settings, eta0)
                n = timed(args.repeats, new_update, q_bar, dyn, x0, S0, cost, settings, eta0)
                ratios["old"].append(o["kl"] / o["target"])
                ratios["new"].append(n["kl"] / n["target"])
                print(f"{name:<10} {str(max_ent):>7} {eta0:>6.0e} | {n['target']:>5.0f} | {o['kl']:>7.2f} "
                      f"{n['kl']:>7.2f} | {o['kl'] / o['target']:>10.2f} {n['kl'] / n['target']:>5.2f} | "
                      f"{o['eta']:>8.3g} {n['eta']:>8.3g} | {str(o['converged']):>8} {str(n['converged']):>5} | "
                      f"{o['passes']:>10} {n['passes']:>4} | {o['ms']:>6.1f} {n['ms']:>6.1f}")
    for key in ratios:
        r = np.array(ratios[key])
        print(f"{key}: KL/eps median {np.median(r):.2f}, min {r.min():.2f}; "
              f"within tol {int(np.sum(np.abs(r - 1) <= TrajOptSettings().kl_tolerance))}/{len(r)}")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
