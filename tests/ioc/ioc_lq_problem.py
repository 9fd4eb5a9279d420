"""A 1-D linear-Gaussian MaxEnt problem with a closed-form solution (paper Appendix B).

Deterministic dynamics x_{t+1} = x_t + u_t from a fixed x_1 and a quadratic per-step cost
c(x, u) = ½ zᵀ C z + cᵀ z, z = [x; u]: the MaxEnt trajectory distribution p(τ) ∝ exp(−c(τ)) is a
linear-Gaussian controller, found by the soft (max-ent) LQR backward pass below.
"""

from __future__ import annotations

import numpy as np

from gcl.policy import LinearGaussianController

T = 8
X0 = 0.0
F = np.array([[1.0, 1.0]])  # x_{t+1} = F [x; u]


def true_cost_quadratic(weight_x: float = 1.0, goal: float = 1.0, weight_u: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """c*(x, u) = ½ weight_x (x − goal)² + ½ weight_u u² as (C (2,2), c (2,)) up to a constant."""
    return np.diag([weight_x, weight_u]), np.array([-weight_x * goal, 0.0])


def maxent_controller(C: np.ndarray, c: np.ndarray) -> LinearGaussianController | None:
    """p(τ) ∝ exp(−Σ_t c_t(x_t, u_t)) as q(u_t|x_t); C (T,2,2) or (2,2), c (T,2) or (2,). None if Q_uu ≤ 0."""
    C = np.broadcast_to(C, (T, 2, 2))
    c = np.broadcast_to(c, (T, 2))
    Vxx, vx = np.zeros((1, 1)), np.zeros(1)
    K, k, cov = np.zeros((T, 1, 1)), np.zeros((T, 1)), np.zeros((T, 1, 1))
    for t in reversed(range(T)):
        Qzz = C[t] + (F.T @ Vxx @ F if t + 1 < T else 0.0)
        qz = c[t] + (F.T @ vx if t + 1 < T else 0.0)
        Quu, Qux, Qxx = Qzz[1:, 1:], Qzz[1:, :1], Qzz[:1, :1]
        if Quu[0, 0] <= 1e-9:
            return None
        inv = np.linalg.inv(Quu)
        K[t], k[t], cov[t] = -inv @ Qux, -inv @ qz[1:], inv
        Vxx = Qxx - Qux.T @ inv @ Qux
        vx = qz[:1] - Qux.T @ inv @ qz[1:]
    return LinearGaussianController(K, k, cov)


def learned_quadratic(cost) -> tuple[np.ndarray, np.ndarray]:
    """(C (T,2,2), c (T,2)) of a learned quadratic/affine cost, read off its exact expansion."""
    rng = np.random.default_rng(0)
    e = cost.expand(rng.normal(size=(3, T, 1)), rng.normal(size=(3, T, 1)))
    C = np.zeros((T, 2, 2))
    C[:, :1, :1], C[:, 1:, 1:], C[:, 1:, :1] = e.lxx, e.luu, e.lux
    C[:, :1, 1:] = np.swapaxes(e.lux, 1, 2)
    z_ref = np.concatenate([e.x_ref, e.u_ref], axis=1)
    g = np.concatenate([e.lx, e.lu], axis=1)
    return C, g - np.einsum("tij,tj->ti", C, z_ref)


def sample(controller: LinearGaussianController, n: int, rng: np.random.Generator,
           x0: float = X0) -> tuple[np.ndarray, np.ndarray]:
    """n rollouts of the deterministic dynamics from x_1 = x0: X (n,T,1), U (n,T,1)."""
    X, U = np.zeros((n, T, 1)), np.zeros((n, T, 1))
    x = np.full((n, 1), x0)
    for t in range(T):
        X[:, t] = x
        U[:, t] = x @ controller.K[t].T + controller.k[t] + rng.standard_normal((n, 1)) @ controller.chol[t].T
        x = x + U[:, t]
    return X, U


def kl(p: LinearGaussianController, q: LinearGaussianController, x0: float = X0) -> float:
    """KL(p(τ) ‖ q(τ)) in closed form from x_1 = x0: Σ_t E_{x_t ~ p}[KL(p(u|x_t) ‖ q(u|x_t))], states
    propagated under p."""
    mu, var, total = x0, 0.0, 0.0
    for t in range(T):
        sp, sq = p.cov[t, 0, 0], q.cov[t, 0, 0]
        dK, dk = p.K[t, 0, 0] - q.K[t, 0, 0], p.k[t, 0] - q.k[t, 0]
        mean_sq = (dK * mu + dk) ** 2 + dK ** 2 * var
        total += 0.5 * (sp / sq - 1.0 + np.log(sq / sp) + mean_sq / sq)
        a = 1.0 + p.K[t, 0, 0]             # x' = x + u = (1 + K) x + k + noise
        mu, var = a * mu + p.k[t, 0], a * a * var + sp
    return float(total)
