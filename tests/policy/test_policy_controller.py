"""LinearGaussianController: log_prob against scipy, save/load round trip, initialisers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from gcl.errors import UserError
from gcl.policy import LinearGaussianController, init_demo_controller, init_random_controller


def _random_controller(rng: np.random.Generator, T: int = 6, dX: int = 4, dU: int = 3) -> LinearGaussianController:
    A = rng.standard_normal((T, dU, dU))
    cov = np.einsum("tij,tkj->tik", A, A) + 0.1 * np.eye(dU)
    return LinearGaussianController(rng.standard_normal((T, dU, dX)), rng.standard_normal((T, dU)), cov)


def test_log_prob_matches_scipy() -> None:
    rng = np.random.default_rng(0)
    c = _random_controller(rng)
    X = rng.standard_normal((5, c.horizon, c.dX))
    U = rng.standard_normal((5, c.horizon, c.dU))
    expected = [sum(multivariate_normal(c.K[t] @ X[n, t] + c.k[t], c.cov[t]).logpdf(U[n, t])
                    for t in range(c.horizon)) for n in range(5)]
    np.testing.assert_allclose(c.log_prob(X, U), expected, rtol=1e-10, atol=1e-10)


def test_action_noise_is_scaled_by_cholesky() -> None:
    rng = np.random.default_rng(1)
    c = _random_controller(rng)
    x = rng.standard_normal(c.dX)
    eps = rng.standard_normal((20000, c.dU))
    us = np.stack([c.action(2, x, e) for e in eps])
    np.testing.assert_allclose(us.mean(0), c.K[2] @ x + c.k[2], atol=0.05 * np.sqrt(c.cov[2].diagonal().max()))
    np.testing.assert_allclose(np.cov(us.T), c.cov[2], atol=0.05 * c.cov[2].diagonal().max())
    np.testing.assert_array_equal(c.action(2, x, None), c.K[2] @ x + c.k[2])


def test_round_trip_is_exact() -> None:
    c = _random_controller(np.random.default_rng(2))
    d = c.to_arrays()
    c2 = LinearGaussianController.from_arrays(d)
    for name in ("K", "k", "cov"):
        np.testing.assert_array_equal(getattr(c2, name), getattr(c, name))
    X = np.random.default_rng(3).standard_normal((2, c.horizon, c.dX))
    U = np.random.default_rng(4).standard_normal((2, c.horizon, c.dU))
    np.testing.assert_array_equal(c2.log_prob(X, U), c.log_prob(X, U))


def test_bad_input_raises_user_error() -> None:
    rng = np.random.default_rng(5)
    c = _random_controller(rng)
    with pytest.raises(UserError, match="cov"):
        LinearGaussianController(c.K, c.k, -c.cov)
    with pytest.raises(UserError, match="missing"):
        LinearGaussianController.from_arrays({"K": c.K})
    with pytest.raises(UserError, match="X/U"):
        c.log_prob(np.zeros((1, c.horizon, c.dX + 1)), np.zeros((1, c.horizon, c.dU)))
    with pytest.raises(UserError, match="actions"):
        init_demo_controller(np.zeros((2, 3, 2)), np.full((2, 3, 1), np.nan))


def test_random_controller_explores_around_x0() -> None:
    x0 = np.array([1.0, -2.0, 0.5])
    c = init_random_controller(x0, dU=2, T=4, variance=0.3, gain=2.0)
    np.testing.assert_allclose(c.mean_action(0, x0), 0.0)
    np.testing.assert_allclose(c.mean_action(3, x0 + np.array([1.0, 0.0, 0.0])), [-2.0, 0.0])
    np.testing.assert_allclose(c.cov, np.broadcast_to(0.3 * np.eye(2), (4, 2, 2)))
    pd = init_random_controller(np.zeros(4), dU=2, T=3, variance=[0.1, 0.2], gain=3.0, damping=0.5,
                                u0=np.array([1.0, 2.0]))
    np.testing.assert_allclose(pd.K[1], [[-3.0, 0.0, -0.5, 0.0], [0.0, -3.0, 0.0, -0.5]])
    np.testing.assert_allclose(pd.mean_action(2, np.zeros(4)), [1.0, 2.0])
    np.testing.assert_allclose(pd.cov[0], np.diag([0.1, 0.2]))


def test_demo_controller_recovers_linear_feedback() -> None:
    rng = np.random.default_rng(6)
    N, T, dX, dU = 200, 5, 3, 2
    K_true = rng.standard_normal((T, dU, dX))
    k_true = rng.standard_normal((T, dU))
    X = rng.standard_normal((N, T, dX))
    U = np.einsum("tux,ntx->ntu", K_true, X) + k_true + 0.01 * rng.standard_normal((N, T, dU))
    c = init_demo_controller(X, U, variance=0.05, ridge=1e-6)
    np.testing.assert_allclose(c.K, K_true, atol=0.02)
    np.testing.assert_allclose(c.k, k_true, atol=0.02)
    np.testing.assert_allclose(c.cov[0], 0.05 * np.eye(dU))
    single = init_demo_controller(X[:1], U[:1], variance=0.05)
    np.testing.assert_allclose(single.k, U[0], atol=1e-12)


def test_sample_uses_the_step_function_and_seeded_noise() -> None:
    c = _random_controller(np.random.default_rng(7), T=5, dX=2, dU=2)
    K = np.array([[1.0, 0.1], [0.0, 0.9]])

    def x_next(t: int, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return K @ x + 0.1 * u

    X, U = c.sample(x_next, np.ones(2), np.random.default_rng(8))
    X2, U2 = c.sample(x_next, np.ones(2), np.random.default_rng(8))
    np.testing.assert_array_equal(X, X2)
    np.testing.assert_array_equal(U, U2)
    np.testing.assert_allclose(X[1:], X[:-1] @ K.T + 0.1 * U[:-1])
    eps = np.random.default_rng(8).standard_normal((5, 2))
    np.testing.assert_allclose(U, [c.action(t, X[t], eps[t]) for t in range(5)])
