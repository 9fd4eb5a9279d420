"""The demo density for the importance weights of the demos in the background batch (paper §4.3).

One Gaussian trajectory distribution fitted to the demos, in the samplers' family (a linear-Gaussian
controller, so the dynamics terms shared by every q_κ cancel), regularised so that it does not
become near-singular and dominate the weights.
"""

from __future__ import annotations

import numpy as np

from gcl.policy import LinearGaussianController, init_demo_controller


def fit_demo_density(X: np.ndarray, U: np.ndarray, ridge: float) -> LinearGaussianController:
    """Per-t ridge regression u_t ≈ K_t x_t + k_t; covariance = residual covariance + ridge·s·I,
    with s the variance of the demos' actions pooled over all demos and steps, averaged over action
    dimensions (plus 1e-6): with few demos (even one) the density stays as broad as the actions vary."""
    mean_fit = init_demo_controller(X, U, variance=1.0, ridge=max(ridge, 1e-6))
    N = X.shape[0]
    resid = U - np.einsum("tux,ntx->ntu", mean_fit.K, X) - mean_fit.k[None]
    cov = np.einsum("ntu,ntv->tuv", resid, resid) / N
    scale = float(U.reshape(-1, U.shape[2]).var(axis=0).mean()) + 1e-6
    cov = cov + (ridge * scale + 1e-9) * np.eye(U.shape[2])[None]
    return LinearGaussianController(mean_fit.K, mean_fit.k, cov)
