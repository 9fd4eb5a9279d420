"""Dynamics fitting with and without the GMM / Normal-inverse-Wishart prior; GMM EM; state round trips."""

from __future__ import annotations

import numpy as np
import pytest

from gcl.errors import UserError
from gcl.policy import (DynamicsPrior, DynamicsPriorSettings, fit_dynamics, fit_gmm, init_random_controller,
                        initial_state_distribution)
from gcl.policy.gmm import gaussian_log_density
from policy_linear_system import LinearQuadratic


def _errors(sys: LinearQuadratic, dyn) -> tuple[float, float, float]:
    return (float(np.abs(dyn.F[:, :, :sys.dX] - sys.A).max()), float(np.abs(dyn.F[:, :, sys.dX:] - sys.B).max()),
            float(np.abs(dyn.f).max()))


def test_fit_without_prior_matches_true_matrices() -> None:
    sys = LinearQuadratic()
    rng = np.random.default_rng(0)
    X, U = sys.sample(init_random_controller(sys.x0, sys.dU, sys.T, variance=1.0), 200, rng)
    dyn = fit_dynamics(X, U, regularization=1e-10)  # the default 1e-6 ridge would add ~1e-6 to cov
    eA, eB, ef = _errors(sys, dyn)
    assert eA < 0.01 and eB < 0.01 and ef < 0.01
    np.testing.assert_allclose(dyn.cov, np.broadcast_to(sys.noise_std ** 2 * np.eye(4), dyn.cov.shape),
                               atol=0.5 * sys.noise_std ** 2)


def test_prior_makes_five_samples_suffice() -> None:
    sys = LinearQuadratic()
    rng = np.random.default_rng(1)
    ctrl = init_random_controller(sys.x0, sys.dU, sys.T, variance=1.0)
    prior = DynamicsPrior(DynamicsPriorSettings(), seed=0)
    for _ in range(4):  # four earlier iterations of 5 samples fill the prior's buffer
        prior.update(*sys.sample(ctrl, 5, rng))
    X, U = sys.sample(ctrl, 5, rng)
    prior.update(X, U)
    with_prior = _errors(sys, fit_dynamics(X, U, prior))
    without = _errors(sys, fit_dynamics(X, U))
    assert max(with_prior) < 0.05
    assert without[0] > 10 * with_prior[0]  # 5 samples in 6 input dimensions: ill-posed alone


def test_prior_and_fit_are_deterministic_and_resume_exactly() -> None:
    sys = LinearQuadratic()
    ctrl = init_random_controller(sys.x0, sys.dU, sys.T, variance=1.0)
    batches = [sys.sample(ctrl, 5, np.random.default_rng(i)) for i in range(3)]
    a, b = DynamicsPrior(DynamicsPriorSettings(), seed=3), DynamicsPrior(DynamicsPriorSettings(), seed=3)
    for X, U in batches[:2]:
        a.update(X, U)
        b.update(X, U)
    restored = DynamicsPrior.restore(a.state_arrays(), a.state_json())
    a.update(*batches[2])
    restored.update(*batches[2])
    b.update(*batches[2])
    for other in (restored, b):
        np.testing.assert_array_equal(other.gmm.means, a.gmm.means)
        np.testing.assert_array_equal(other.gmm.covs, a.gmm.covs)
        np.testing.assert_array_equal(fit_dynamics(*batches[2], other).F, fit_dynamics(*batches[2], a).F)


def test_gmm_recovers_separated_clusters() -> None:
    rng = np.random.default_rng(4)
    centres = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    pts = np.concatenate([c + rng.standard_normal((300, 2)) * s for c, s in zip(centres, (0.5, 1.0, 0.3))])
    gmm = fit_gmm(pts, 3, np.random.default_rng(0))
    order = np.argsort(gmm.means[:, 0] + 2 * gmm.means[:, 1])
    np.testing.assert_allclose(gmm.means[order], centres, atol=0.15)
    np.testing.assert_allclose(np.exp(gmm.log_weights), 1 / 3, atol=0.01)
    np.testing.assert_allclose(np.sqrt(gmm.covs[order][:, 0, 0]), [0.5, 1.0, 0.3], rtol=0.15)
    warm = fit_gmm(pts, 3, np.random.default_rng(99), warm_start=gmm)
    np.testing.assert_allclose(warm.means, gmm.means, atol=1e-3)


def test_gaussian_log_density_matches_direct_formula() -> None:
    rng = np.random.default_rng(5)
    pts, mean = rng.standard_normal((4, 3)), rng.standard_normal((1, 3))
    A = rng.standard_normal((3, 3))
    cov = A @ A.T + np.eye(3)
    diff = pts - mean
    direct = -0.5 * (np.einsum("ni,ij,nj->n", diff, np.linalg.inv(cov), diff)
                     + np.log(np.linalg.det(2 * np.pi * cov)))
    np.testing.assert_allclose(gaussian_log_density(pts, mean, cov[None])[:, 0], direct, rtol=1e-12)


def test_initial_state_distribution() -> None:
    X = np.random.default_rng(6).standard_normal((50, 3, 2))
    m, S = initial_state_distribution(X, min_variance=1e-3)
    np.testing.assert_allclose(m, X[:, 0].mean(0))
    np.testing.assert_allclose(S, np.cov(X[:, 0].T, bias=True) + 1e-3 * np.eye(2))


def test_bad_samples_raise_user_error() -> None:
    X = np.zeros((5, 4, 2))
    U = np.zeros((5, 4, 1))
    with pytest.raises(UserError, match="NaN"):
        fit_dynamics(np.full_like(X, np.nan), U)
    with pytest.raises(UserError, match="X/U"):
        fit_dynamics(X, U[:, :3])
    with pytest.raises(UserError, match="at least 2"):
        fit_dynamics(X[:1], U[:1])
    with pytest.raises(UserError, match="before update"):
        fit_dynamics(X, U, DynamicsPrior())
