"""The KL-constrained trajectory update: LQR optimum, max-ent covariance, KL constraint, non-PD Q_uu,
forward pass, KL, step adaptation, state round trip."""

from __future__ import annotations

import numpy as np
import pytest

from gcl.config import SettingError
from gcl.errors import UserError
from gcl.policy import (CostExpansion, DynamicsPrior, DynamicsPriorSettings, LinearGaussianController,
                        TrajectoryOptimizer, TrajOptSettings, UpdateResult, fit_dynamics, forward,
                        init_random_controller, initial_state_distribution, kl_divergence,
                        step_multiplier_change)
from policy_linear_system import LinearQuadratic


def _assert_kl_ok(r: UpdateResult) -> None:
    """Every update satisfies its KL constraint within the tolerance it reports."""
    assert r.kl <= r.kl_target * (1.0 + r.kl_tolerance)
    assert r.kl >= 0.0
    if r.converged and r.eta > 1e-7:  # active constraint: KL ≈ ε
        assert abs(r.kl - r.kl_target) <= r.kl_tolerance * r.kl_target
    np.linalg.cholesky(r.controller.cov)  # a valid controller


def _x0(sys: LinearQuadratic) -> tuple[np.ndarray, np.ndarray]:
    return sys.x0, sys.x0_std ** 2 * np.eye(sys.dX)


def test_maxent_converges_to_riccati_gains_and_inverse_quu() -> None:
    """Known dynamics: the max-ent update reaches K_t of the Riccati recursion and Σ_t = Q_uu,t⁻¹."""
    sys = LinearQuadratic()
    K_star, Quu = sys.riccati()
    opt = TrajectoryOptimizer(TrajOptSettings(kl_step=2.0, max_ent=True, min_step_mult=0.01, max_step_mult=10.0))
    ctrl = init_random_controller(sys.x0, sys.dU, sys.T, variance=1.0)
    for _ in range(30):
        r = opt.update(ctrl, sys.true_dynamics(), *_x0(sys), sys.expansion())
        _assert_kl_ok(r)
        ctrl = r.controller
    assert r.eta <= 1e-7  # the constraint became inactive: this is the max-ent optimum
    np.testing.assert_allclose(ctrl.K, K_star, atol=1e-5 * np.abs(K_star).max())
    np.testing.assert_allclose(ctrl.k, 0.0, atol=1e-6)
    np.testing.assert_allclose(ctrl.cov, np.linalg.inv(Quu), rtol=1e-6)


def test_standard_update_converges_to_riccati_gains() -> None:
    """Known dynamics, no entropy term: the mean gains converge to the LQR solution."""
    sys = LinearQuadratic()
    K_star, _ = sys.riccati()
    opt = TrajectoryOptimizer(TrajOptSettings(kl_step=2.0, max_ent=False, min_step_mult=0.01, max_step_mult=10.0))
    ctrl = init_random_controller(sys.x0, sys.dU, sys.T, variance=1.0)
    for _ in range(25):
        r = opt.update(ctrl, sys.true_dynamics(), *_x0(sys), sys.expansion())
        _assert_kl_ok(r)
        ctrl = r.controller
    np.testing.assert_allclose(ctrl.K[:-1], K_star[:-1], atol=1e-3 * np.abs(K_star).max())


def test_five_samples_per_iteration_reach_lqr_gains() -> None:
    """Fitted dynamics (GMM prior, 5 samples per iteration): F_t matches [A B] and the gains come within
    10 % (of the largest gain) of the Riccati solution."""
    sys = LinearQuadratic()
    K_star, _ = sys.riccati()
    rng = np.random.default_rng(0)
    prior = DynamicsPrior(DynamicsPriorSettings(), seed=0)
    opt = TrajectoryOptimizer(TrajOptSettings(kl_step=1.0, max_ent=True, min_step_mult=0.01, max_step_mult=10.0))
    ctrl = init_random_controller(sys.x0, sys.dU, sys.T, variance=1.0)
    for _ in range(10):
        X, U = sys.sample(ctrl, 5, rng)
        prior.update(X, U)
        dyn = fit_dynamics(X, U, prior)
        r = opt.update(ctrl, dyn, *initial_state_distribution(X), sys.expansion())
        _assert_kl_ok(r)
        ctrl = r.controller
    assert np.abs(dyn.F - np.hstack([sys.A, sys.B])).max() < 0.05
    assert np.abs(ctrl.K[:-1] - K_star[:-1]).max() < 0.1 * np.abs(K_star).max()


def test_negative_curvature_raises_eta_and_stays_valid() -> None:
    """Q_uu not positive definite (luu = −5 I, concave in u) for small η: η is raised, no crash."""
    sys = LinearQuadratic()
    e = sys.expansion()
    concave = CostExpansion(e.x_ref, e.u_ref, e.l, e.lx, e.lu, e.lxx, -5.0 * e.luu, e.lux)
    for max_ent in (False, True):
        opt = TrajectoryOptimizer(TrajOptSettings(kl_step=0.5, max_ent=max_ent, min_step_mult=0.01, max_step_mult=10.0))
        opt.eta = 1e-3
        ctrl = init_random_controller(sys.x0, sys.dU, sys.T, variance=1.0)
        r = opt.update(ctrl, sys.true_dynamics(), *_x0(sys), concave)
        assert r.eta_raised_for_pd
        # Q_uu,T-1 = −5/(η+ω) + η/(η+ω)·1 (old precision 1) is PD only for η > 5
        assert r.eta > 5.0
        _assert_kl_ok(r)
        assert np.all(np.isfinite(r.controller.K)) and np.all(np.isfinite(r.controller.k))


def test_kl_constraint_over_a_range_of_steps() -> None:
    sys = LinearQuadratic()
    ctrl = init_random_controller(sys.x0, sys.dU, sys.T, variance=0.5, gain=1.0)
    for kl_step in (1e-3, 0.05, 0.5, 5.0):
        for max_ent in (False, True):
            opt = TrajectoryOptimizer(TrajOptSettings(kl_step=kl_step, max_ent=max_ent, min_step_mult=0.01,
                                                      max_step_mult=10.0))
            r = opt.update(ctrl, sys.true_dynamics(), *_x0(sys), sys.expansion())
            assert r.kl_target == pytest.approx(kl_step * sys.T)
            _assert_kl_ok(r)
            assert r.converged


def test_forward_pass_matches_monte_carlo() -> None:
    sys = LinearQuadratic(noise_std=0.05)
    rng = np.random.default_rng(1)
    ctrl = init_random_controller(sys.x0, sys.dU, sys.T, variance=0.3, gain=0.5)
    mu, sigma = forward(ctrl, sys.true_dynamics(), *_x0(sys))
    X, U = sys.sample(ctrl, 40000, rng)
    Z = np.concatenate([X, U], axis=2)
    np.testing.assert_allclose(mu, Z.mean(0), atol=0.02)
    emp = np.einsum("nti,ntj->tij", Z - Z.mean(0), Z - Z.mean(0)) / Z.shape[0]
    np.testing.assert_allclose(sigma, emp, atol=0.03 * np.abs(sigma).max())


def test_kl_matches_monte_carlo_log_ratio() -> None:
    """Σ_t E[KL(q_new(u|x) ‖ q_old(u|x))] = E_{τ~q_new}[log q_new(τ) − log q_old(τ)] (same dynamics)."""
    sys = LinearQuadratic()
    rng = np.random.default_rng(2)
    old = init_random_controller(sys.x0, sys.dU, sys.T, variance=1.0)
    new = LinearGaussianController(old.K + 0.3 * rng.standard_normal(old.K.shape), old.k + 0.2,
                                   0.5 * old.cov)
    mu, sigma = forward(new, sys.true_dynamics(), *_x0(sys))
    kl = kl_divergence(new, old, mu, sigma).sum()
    X, U = sys.sample(new, 40000, rng)
    mc = np.mean(new.log_prob(X, U) - old.log_prob(X, U))
    assert kl == pytest.approx(mc, rel=0.02)
    np.testing.assert_allclose(kl_divergence(old, old, *forward(old, sys.true_dynamics(), *_x0(sys))), 0.0,
                               atol=1e-12)


def test_step_multiplier_rule() -> None:
    assert step_multiplier_change(1.0, 1.0) == 5.0       # as predicted: grow (clipped)
    assert step_multiplier_change(1.0, 0.5) == pytest.approx(1.0)
    assert step_multiplier_change(1.0, -2.0) == pytest.approx(1.0 / 6.0)
    assert step_multiplier_change(1.0, -100.0) == 0.1    # much worse than predicted: shrink (clipped)


def test_step_adaptation_follows_actual_improvement() -> None:
    """Second update: the same dynamics (actual = predicted) grows ε; dynamics on which the last update
    does worse than predicted shrinks it."""
    sys = LinearQuadratic()
    ctrl = init_random_controller(sys.x0, sys.dU, sys.T, variance=1.0)
    true = sys.true_dynamics()
    settings = TrajOptSettings(kl_step=0.5, min_step_mult=0.01, max_step_mult=10.0)
    grow = TrajectoryOptimizer(settings)
    r1 = grow.update(ctrl, true, *_x0(sys), sys.expansion())
    r2 = grow.update(r1.controller, true, *_x0(sys), sys.expansion())
    assert r2.step_mult == pytest.approx(5.0)
    assert r2.improvement["actual"] == pytest.approx(r2.improvement["predicted"])
    shrink = TrajectoryOptimizer(settings)
    r1 = shrink.update(ctrl, true, *_x0(sys), sys.expansion())
    wrong = type(true)(true.F * np.concatenate([np.ones(sys.dX), -np.ones(sys.dU)]), true.f, true.cov)
    r2 = shrink.update(r1.controller, wrong, *_x0(sys), sys.expansion())
    assert r2.improvement["actual"] > r2.improvement["previous"]  # the step made things worse
    assert r2.step_mult < 1.0
    assert r2.kl_target == pytest.approx(0.5 * r2.step_mult * sys.T)


def test_step_judged_under_the_cost_it_was_planned_for() -> None:
    """IOC changes the cost between updates: measured under the new cost (the goal moved away) the
    last step looks like a loss and ε shrinks; measured under the cost it was planned for
    (``step_expansion``) the step is as good as predicted and ε grows, as with an unchanged cost."""
    sys = LinearQuadratic()
    ctrl = init_random_controller(sys.x0, sys.dU, sys.T, variance=1.0)
    true = sys.true_dynamics()
    planned = sys.expansion()
    moved = CostExpansion(planned.x_ref + 3.0 * sys.x0, planned.u_ref, planned.l, planned.lx, planned.lu,
                          planned.lxx, planned.luu, planned.lux)  # the optimum is now at 3·x0
    settings = TrajOptSettings(kl_step=0.5, min_step_mult=0.01, max_step_mult=10.0)
    r2 = {}
    for judged in ("new", "planned"):
        opt = TrajectoryOptimizer(settings)
        r1 = opt.update(ctrl, true, *_x0(sys), planned)
        r2[judged] = opt.update(r1.controller, true, *_x0(sys), moved,
                                step_expansion=None if judged == "new" else planned)
    assert r2["new"].improvement["actual"] > r2["new"].improvement["previous"]
    assert r2["new"].step_mult < 1.0
    assert r2["planned"].step_mult == pytest.approx(5.0)
    assert r2["planned"].improvement["actual"] == pytest.approx(r2["planned"].improvement["predicted"])


def test_optimizer_state_round_trip_resumes_exactly() -> None:
    sys = LinearQuadratic()
    ctrl = init_random_controller(sys.x0, sys.dU, sys.T, variance=1.0)
    opt = TrajectoryOptimizer(TrajOptSettings(kl_step=0.3, max_ent=True, min_step_mult=0.01, max_step_mult=10.0))
    ctrl = opt.update(ctrl, sys.true_dynamics(), *_x0(sys), sys.expansion()).controller
    restored = TrajectoryOptimizer.restore(opt.state_arrays(), opt.state_json())
    a = opt.update(ctrl, sys.true_dynamics(), *_x0(sys), sys.expansion())
    b = restored.update(ctrl, sys.true_dynamics(), *_x0(sys), sys.expansion())
    assert (a.eta, a.kl, a.step_mult) == (b.eta, b.kl, b.step_mult)
    for name in ("K", "k", "cov"):
        np.testing.assert_array_equal(getattr(a.controller, name), getattr(b.controller, name))


def test_bad_inputs_raise_user_error() -> None:
    sys = LinearQuadratic()
    ctrl = init_random_controller(sys.x0, sys.dU, sys.T, variance=1.0)
    opt = TrajectoryOptimizer(TrajOptSettings(kl_step=0.2, min_step_mult=0.01, max_step_mult=10.0))
    dyn = sys.true_dynamics()
    nan_dyn = type(dyn)(np.full_like(dyn.F, np.nan), dyn.f, dyn.cov)
    with pytest.raises(UserError, match="NaN"):
        opt.update(ctrl, nan_dyn, *_x0(sys), sys.expansion())
    with pytest.raises(UserError, match="x0_mean"):
        opt.update(ctrl, dyn, np.zeros(3), np.eye(3), sys.expansion())
    with pytest.raises(SettingError, match=r"^kl_step: must be > 0, got -1\.0$"):
        TrajOptSettings(kl_step=-1.0)
