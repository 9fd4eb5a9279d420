"""The consistency experiment of the paper's Appendix B, as a test.

1-D linear-Gaussian problem (ioc_lq_problem): p*(τ) ∝ exp(−c*(τ)) for a quadratic c* is a known
linear-Gaussian controller. 200 demos are drawn from p*. Metric: KL(p* ‖ p_θ) between p* and the
MaxEnt distribution of the learned cost, in closed form. Measured (seeded): GCL quadratic 0.020,
GCL affine 0.024, RelEnt 0.043, PI-IRL 3.56 nats — the noise floor of 200 demos and minibatch Adam
is a few 1e-2; the test demands < 0.1 with importance weights and > 1.0 without them.
"""

from __future__ import annotations

import numpy as np
import pytest

import ioc_lq_problem as lq
from gcl.ioc import CostLearner, IOCSettings, build_cost
from gcl.policy import LinearGaussianController

RECOVERED_KL = 0.1
NOT_RECOVERED_KL = 1.0


@pytest.fixture(scope="module")
def p_star() -> LinearGaussianController:
    return lq.maxent_controller(*lq.true_cost_quadratic(weight_x=1.0, goal=1.0, weight_u=2.0))


@pytest.fixture(scope="module")
def demos(p_star):
    return lq.sample(p_star, 200, np.random.default_rng(1))


def _broad() -> LinearGaussianController:
    return LinearGaussianController(np.zeros((lq.T, 1, 1)), np.zeros((lq.T, 1)), np.ones((lq.T, 1, 1)))


def _learn(method: str, kind: str, demos, adaptive: bool, w_u: float = 1e-3,
           iterations: int = 5, per_iteration: int = 50, steps: int = 300) -> float:
    """Algorithm 1 with the MaxEnt policy step solved exactly (soft LQR) when ``adaptive``; else a
    fixed broad sampler. Returns KL(p* ‖ p_θ) at the end (inf if the learned cost has no MaxEnt
    distribution)."""
    settings = IOCSettings(method=method, learning_rate=0.05, demo_batch_size=50, sample_batch_size=100,
                           lcr_weight=0.0, mono_weight=0.0, w_u=w_u)
    cost = build_cost(kind, 1, 1, settings, seed=0)
    learner = CostLearner(cost, *demos, settings, seed=0, progress=False)
    rng = np.random.default_rng(2)
    q = _broad()
    p_theta = None
    for _ in range(iterations):
        learner.add_samples(*lq.sample(q, per_iteration, rng), q)
        learner.update(steps)
        p_theta = lq.maxent_controller(*lq.learned_quadratic(cost))
        if adaptive and p_theta is not None:
            q = p_theta
    return np.inf if p_theta is None else lq.kl(lq.maxent_controller(*lq.true_cost_quadratic()), p_theta)


def test_problem_is_solved_in_closed_form(p_star, demos) -> None:
    """Sanity of the fixture: the soft-LQR controller is the Gaussian ∝ exp(−c*) over U (checked
    against the explicit precision matrix of c* as a function of U)."""
    C, c = lq.true_cost_quadratic()
    # x_t = Σ_{s<t} u_s (x_1 = 0): c*(U) = ½ Uᵀ H U + hᵀ U + const
    S = np.tril(np.ones((lq.T, lq.T)), -1)
    H = C[0, 0] * S.T @ S + C[1, 1] * np.eye(lq.T)
    h = c[0] * S.sum(axis=0)
    mean = -np.linalg.solve(H, h)
    X, U = lq.sample(p_star, 20000, np.random.default_rng(0))
    np.testing.assert_allclose(U[:, :, 0].mean(0), mean, atol=0.02)
    np.testing.assert_allclose(np.cov(U[:, :, 0].T), np.linalg.inv(H), atol=0.02)
    assert lq.kl(p_star, p_star) == pytest.approx(0.0, abs=1e-12)


def test_gcl_with_importance_weights_recovers_p_star(demos) -> None:
    """Adaptive samplers (MaxEnt-optimal under the current cost), fusion importance weights."""
    assert _learn("gcl", "quadratic", demos, adaptive=True) < RECOVERED_KL


def test_gcl_affine_cost_recovers_p_star(demos) -> None:
    """The affine cost of Eq. 2 (y = x, fixed w_u = ½·weight_u) also contains c*."""
    assert _learn("gcl", "affine", demos, adaptive=True, w_u=1.0) < RECOVERED_KL


def test_fixed_sampler_with_weights_recovers_and_without_does_not(demos) -> None:
    """RelEnt (importance-weighted) vs PI-IRL (weights dropped) on the same fixed broad sampler."""
    relent = _learn("relent", "quadratic", demos, adaptive=False)
    piirl = _learn("piirl", "quadratic", demos, adaptive=False)
    assert relent < RECOVERED_KL
    assert piirl > NOT_RECOVERED_KL
