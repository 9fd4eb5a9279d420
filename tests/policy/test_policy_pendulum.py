"""A nonlinear task written here: torque-limited pendulum swing-up from 5 samples per iteration.

θ̈ = −(g/l) sin θ − b θ̇ + clip(u, ±u_max), semi-implicit Euler, θ = 0 hanging down, goal θ = π.
True cost c_t = ½ (x − x*)ᵀ W_t (x − x*) + ½ w_u u² (W_T = 20 W); its expansion is exact (quadratic),
taken about the samples' mean as the IOC costs do. The dynamics are unknown to the optimiser: it only
sees the 5 sampled trajectories per iteration (fitted dynamics with the GMM prior).
"""

from __future__ import annotations

import numpy as np

from gcl.policy import (CostExpansion, DynamicsPrior, DynamicsPriorSettings, LinearGaussianController,
                        TrajectoryOptimizer, TrajOptSettings, fit_dynamics, init_random_controller,
                        initial_state_distribution)

T, DT, U_MAX, DAMPING, G_OVER_L = 60, 0.05, 12.0, 0.1, 9.81
GOAL = np.array([np.pi, 0.0])
W = np.diag([1.0, 0.1])
W_U = 0.01
ITERATIONS, SAMPLES = 15, 5


def step(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """One step for a batch x (n, 2), u (n, 1)."""
    th, w = x[:, 0], x[:, 1]
    w2 = w + DT * (-G_OVER_L * np.sin(th) - DAMPING * w + np.clip(u[:, 0], -U_MAX, U_MAX))
    return np.stack([th + DT * w2, w2], axis=1)


def rollout(c: LinearGaussianController, n: int, rng: np.random.Generator | None) -> tuple[np.ndarray, np.ndarray]:
    X, U = np.empty((n, T, 2)), np.empty((n, T, 1))
    x = np.zeros((n, 2))
    for t in range(T):
        X[:, t] = x
        U[:, t] = x @ c.K[t].T + c.k[t]
        if rng is not None:
            U[:, t] += rng.standard_normal((n, 1)) @ c.chol[t].T
        x = step(x, U[:, t])
    return X, U


def expansion(X: np.ndarray, U: np.ndarray) -> CostExpansion:
    xm, um = X.mean(0), U.mean(0)
    Wt = np.broadcast_to(W, (T, 2, 2)).copy()
    Wt[-1] *= 20.0
    dx = xm - GOAL
    l = 0.5 * np.einsum("ti,tij,tj->t", dx, Wt, dx) + 0.5 * W_U * (um ** 2).sum(1)
    return CostExpansion(xm, um, l, np.einsum("tij,tj->ti", Wt, dx), W_U * um, Wt,
                         np.full((T, 1, 1), W_U), np.zeros((T, 1, 2)))


def test_pendulum_swing_up_within_15_iterations_of_5_samples() -> None:
    rng = np.random.default_rng(0)
    ctrl = init_random_controller(np.zeros(2), 1, T, variance=1.0)
    prior = DynamicsPrior(DynamicsPriorSettings(), seed=0)
    opt = TrajectoryOptimizer(TrajOptSettings(kl_step=0.5, min_step_mult=0.01, max_step_mult=10.0))
    first_cost = None
    for _ in range(ITERATIONS):
        X, U = rollout(ctrl, SAMPLES, rng)
        prior.update(X, U)
        r = opt.update(ctrl, fit_dynamics(X, U, prior), *initial_state_distribution(X), expansion(X, U))
        assert r.kl <= r.kl_target * (1 + r.kl_tolerance)
        ctrl = r.controller
        first_cost = r.predicted_cost if first_cost is None else first_cost
    X, _ = rollout(ctrl, 1, None)  # the mean controller
    theta, omega = X[0, -1]
    assert abs(theta - np.pi) < 0.15 and abs(omega) < 0.5
    Xs, _ = rollout(ctrl, 20, rng)  # and its samples
    assert np.mean(np.abs(Xs[:, -1, 0] - np.pi) < 0.3) >= 0.9
    assert r.predicted_cost < 0.5 * first_cost
