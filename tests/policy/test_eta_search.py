"""The η dual search when Q_uu is not positive definite at small η (concave costs in u): the search
brackets the PD boundary η* between a failing and a PD η and goes on until KL ≈ ε, and it reports
``converged`` only when that holds. Answers are checked against a fine scan of η."""

from __future__ import annotations

import numpy as np
import pytest

from gcl.policy import (CostExpansion, LinearDynamics, LinearGaussianController, TrajectoryOptimizer,
                        TrajOptSettings, UpdateResult, forward, init_random_controller, kl_divergence)
from gcl.policy.lqr import NotPositiveDefinite, LQRCost, backward, kl_cost_terms
from policy_linear_system import LinearQuadratic

TOL = TrajOptSettings().kl_tolerance


def _honest(r: UpdateResult, min_eta: float) -> None:
    """``converged`` means KL within tol of ε, or the constraint inactive at the smallest η tried."""
    within = abs(r.kl - r.kl_target) <= r.kl_tolerance * r.kl_target
    assert r.converged == (within or (r.eta <= min_eta * (1 + 1e-9) and r.kl < r.kl_target))
    assert r.kl <= r.kl_target * (1.0 + r.kl_tolerance)


# ---- a decoupled problem with a closed-form KL(η) ------------------------------------------------
# x' = x (B = 0), c_t = ½x² − ½α u² + g u, q̄(u|x) = N(0, σ²). The augmented Q_uu is (η/σ² − α)/(η + ω)
# at every t, so η* = α σ²; Σ = 1/Q_uu, mean m = −Σ g/(η + ω), and KL_t = ½(Σ/σ² − 1 − log(Σ/σ²) + m²/σ²).

ALPHA, SIGMA2, G, T = 2.0, 1.0, 0.5, 5


def _decoupled() -> tuple[LinearGaussianController, LinearDynamics, CostExpansion]:
    q_bar = LinearGaussianController(np.zeros((T, 1, 1)), np.zeros((T, 1)), np.full((T, 1, 1), SIGMA2))
    dynamics = LinearDynamics(np.tile(np.array([[1.0, 0.0]]), (T - 1, 1, 1)), np.zeros((T - 1, 1)),
                              np.full((T - 1, 1, 1), 1e-6))
    z = np.zeros
    cost = CostExpansion(z((T, 1)), z((T, 1)), z(T), z((T, 1)), np.full((T, 1), G), np.ones((T, 1, 1)),
                         np.full((T, 1, 1), -ALPHA), z((T, 1, 1)))
    return q_bar, dynamics, cost


def _decoupled_kl(eta: np.ndarray, omega: float) -> np.ndarray:
    quu = (eta / SIGMA2 - ALPHA) / (eta + omega)
    sigma = 1.0 / quu
    m = -sigma * G / (eta + omega)
    return T * 0.5 * (sigma / SIGMA2 - 1.0 - np.log(sigma / SIGMA2) + m ** 2 / SIGMA2)


@pytest.mark.parametrize("max_ent", [False, True])
@pytest.mark.parametrize("eta_start", [1e-3, 1e3])
def test_decoupled_concave_problem_reaches_kl_target(max_ent: bool, eta_start: float) -> None:
    """η starts below η* (not PD) or far above it (PD, KL ≪ ε, so the search tries min_eta, which is
    not PD): either way it reaches KL ≈ ε at the η a fine scan of the closed form gives. Raising η by
    doubled increments alone lands at η ≈ 3.28, where KL is a fifth (a third, max-ent) of ε."""
    q_bar, dynamics, cost = _decoupled()
    settings = TrajOptSettings(kl_step=2.0, max_ent=max_ent)
    opt = TrajectoryOptimizer(settings)
    opt.eta = eta_start
    r = opt.update(q_bar, dynamics, np.zeros(1), np.eye(1), cost)
    omega = 1.0 if max_ent else 0.0
    eta_star = ALPHA * SIGMA2
    grid = eta_star * np.exp(np.linspace(1e-6, np.log(100.0), 200_001))
    kl = _decoupled_kl(grid, omega)
    assert np.all(np.diff(kl) < 0)  # KL falls as η grows, from ∞ at η*
    eps = r.kl_target
    assert eps == pytest.approx(2.0 * T)
    assert _decoupled_kl(np.array([3.2778]), omega)[0] < 0.35 * eps  # the doubling's landing point
    band = grid[np.abs(kl - eps) <= TOL * eps]
    assert band[0] * (1 - 1e-4) <= r.eta <= band[-1] * (1 + 1e-4)
    assert r.kl == pytest.approx(_decoupled_kl(np.array([r.eta]), omega)[0], rel=1e-6)
    assert abs(r.kl - eps) <= TOL * eps
    assert r.converged and r.eta_raised_for_pd
    np.testing.assert_allclose(r.controller.K, 0.0, atol=1e-12)
    _honest(r, settings.min_eta)


# ---- a coupled problem: the double integrator with a concave u-cost --------------------------------

def _scan(sys: LinearQuadratic, cost: CostExpansion, q_bar: LinearGaussianController,
          x0: tuple[np.ndarray, np.ndarray], grid: np.ndarray) -> np.ndarray:
    """KL(η) of the unconstrained backward pass at each η of ``grid`` (∞ where some Q_uu is not PD)."""
    c = LQRCost.from_expansion(cost)
    Pzz, pz = kl_cost_terms(q_bar)
    dyn = sys.true_dynamics()
    out = np.empty(len(grid))
    for i, eta in enumerate(grid):
        try:
            new = backward(c.Czz / eta + Pzz, c.cz / eta + pz, dyn, sys.dX)
        except NotPositiveDefinite:
            out[i] = np.inf
            continue
        out[i] = kl_divergence(new, q_bar, *forward(new, dyn, *x0)).sum()
    return out


@pytest.mark.parametrize("kl_step", [2.0, 5.0])
def test_coupled_concave_problem_matches_a_scan_of_eta(kl_step: float) -> None:
    """luu = −20 I on the double integrator, q̄ of variance 1: Q_uu,T−1 = 1 − 20/η, so η* = 20 (the
    earlier Q_uu,t add Bᵀ V B ⪰ 0); the KL just above η* far exceeds ε, and the search's η lies in
    the band |KL − ε| ≤ tol·ε of a scan of η."""
    sys = LinearQuadratic()
    e = sys.expansion()
    concave = CostExpansion(e.x_ref, e.u_ref, e.l, e.lx, e.lu, e.lxx, -20.0 * e.luu, e.lux)
    q_bar = init_random_controller(sys.x0, sys.dU, sys.T, variance=1.0)
    x0 = (sys.x0, sys.x0_std ** 2 * np.eye(sys.dX))
    settings = TrajOptSettings(kl_step=kl_step)
    opt = TrajectoryOptimizer(settings)
    r = opt.update(q_bar, sys.true_dynamics(), *x0, concave)
    grid = np.geomspace(19.0, 60.0, 301)
    step = grid[1] / grid[0]
    kl = _scan(sys, concave, q_bar, x0, grid)
    pd = np.isfinite(kl)
    first = int(np.argmax(pd))
    assert grid[first - 1] <= 20.0 < grid[first] and pd[first:].all()  # the PD η: (η*, ∞)
    assert np.all(np.diff(kl[first:]) < 0) and kl[first] > 10 * r.kl_target
    band = grid[np.abs(kl - r.kl_target) <= TOL * r.kl_target]
    assert len(band) > 2
    assert band[0] / step <= r.eta <= band[-1] * step
    assert abs(r.kl - r.kl_target) <= TOL * r.kl_target
    assert r.converged and r.eta_raised_for_pd
    _honest(r, settings.min_eta)


def test_converged_is_reported_honestly() -> None:
    """Cut short (one or two steps of the search), the update stays within the KL bound and does not
    claim convergence; the constraint inactive at min_eta (a convex cost, a large ε) is converged."""
    q_bar, dynamics, cost = _decoupled()
    for iterations in (1, 2):
        settings = TrajOptSettings(kl_step=2.0, max_dual_iterations=iterations)
        opt = TrajectoryOptimizer(settings)
        opt.eta = 1e-3
        r = opt.update(q_bar, dynamics, np.zeros(1), np.eye(1), cost)
        assert not r.converged
        _honest(r, settings.min_eta)
    convex = CostExpansion(cost.x_ref, cost.u_ref, cost.l, cost.lx, cost.lu, cost.lxx, -cost.luu, cost.lux)
    settings = TrajOptSettings(kl_step=50.0, max_ent=True)
    r = TrajectoryOptimizer(settings).update(q_bar, dynamics, np.zeros(1), np.eye(1), convex)
    assert r.converged and r.eta == settings.min_eta and r.kl < r.kl_target and not r.eta_raised_for_pd
    _honest(r, settings.min_eta)
