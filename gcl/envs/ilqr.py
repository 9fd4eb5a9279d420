"""A small iterative LQR (Li & Todorov 2004; Tassa et al. 2012) for experts on known models.

Used by the nav2d expert (the demonstrator of paper §6.1 is a trajectory optimiser on the true
cost). It is the envs package's own code: ``gcl.envs`` knows nothing of ``gcl.policy``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

# step(X (N,dX), U (N,dU)) -> X' ; derivs(X (T,dX), U (T,dU)) -> (lx, lu, lxx, luu, lux)
StepFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
CostFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
DerivFn = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, ...]]


@dataclass
class ILQRSolution:
    """Nominal trajectory (x̄_t, ū_t) and feedback gains K_t: u_t = ū_t + K_t (x_t − x̄_t)."""

    X: np.ndarray
    U: np.ndarray
    K: np.ndarray
    cost: float

    def action(self, t: int, x: np.ndarray) -> np.ndarray:
        """The time-varying linear feedback law at step t."""
        return self.U[t] + self.K[t] @ (x - self.X[t])


def simulate(step: StepFn, x0: np.ndarray, U: np.ndarray) -> np.ndarray:
    """States x_1..x_T under actions u_1..u_T (the last action has no successor)."""
    T = U.shape[0]
    X = np.zeros((T, x0.shape[0]))
    X[0] = x0
    for t in range(T - 1):
        X[t + 1] = step(X[t][None], U[t][None])[0]
    return X


def ilqr(
    x0: np.ndarray,
    U_init: np.ndarray,
    step: StepFn,
    A: np.ndarray,
    B: np.ndarray,
    cost: CostFn,
    derivs: DerivFn,
    u_low: np.ndarray,
    u_high: np.ndarray,
    iterations: int = 60,
    tol: float = 1e-6,
) -> ILQRSolution:
    """iLQR for linear dynamics x' = A x + B u and a smooth non-convex cost Σ_t c(x_t, u_t).

    Backward pass with Levenberg–Marquardt regularisation μ on Q_uu, backtracking line search
    on the feed-forward term, actions clamped to the bounds in the forward pass.
    """
    T, dU = U_init.shape
    dX = x0.shape[0]
    U = np.clip(U_init.astype(np.float64), u_low, u_high)
    X = simulate(step, x0, U)
    J = float(cost(X[None], U[None])[0].sum())
    K = np.zeros((T, dU, dX))
    mu = 1e-6
    for _ in range(iterations):
        lx, lu, lxx, luu, lux = derivs(X, U)
        k = np.zeros((T, dU))
        K = np.zeros((T, dU, dX))
        Vx, Vxx = lx[-1], lxx[-1]
        ok = True
        for t in range(T - 2, -1, -1):
            Qx = lx[t] + A.T @ Vx
            Qu = lu[t] + B.T @ Vx
            Qxx = lxx[t] + A.T @ Vxx @ A
            Qux = lux[t] + B.T @ Vxx @ A
            Quu = luu[t] + B.T @ Vxx @ B + mu * np.eye(dU)
            try:
                L = np.linalg.cholesky(Quu)
            except np.linalg.LinAlgError:
                ok = False
                break
            k[t] = -np.linalg.solve(L.T, np.linalg.solve(L, Qu))
            K[t] = -np.linalg.solve(L.T, np.linalg.solve(L, Qux))
            Vx = Qx + K[t].T @ Quu @ k[t] + K[t].T @ Qu + Qux.T @ k[t]
            Vxx = Qxx + K[t].T @ Quu @ K[t] + K[t].T @ Qux + Qux.T @ K[t]
            Vxx = 0.5 * (Vxx + Vxx.T)
        if not ok:
            mu = max(mu * 10.0, 1e-4)
            if mu > 1e8:
                break
            continue
        improved = False
        for alpha in (1.0, 0.5, 0.25, 0.1, 0.03, 0.01):
            Xn = np.zeros_like(X)
            Un = np.zeros_like(U)
            Xn[0] = x0
            for t in range(T):
                Un[t] = np.clip(U[t] + alpha * k[t] + K[t] @ (Xn[t] - X[t]), u_low, u_high)
                if t < T - 1:
                    Xn[t + 1] = step(Xn[t][None], Un[t][None])[0]
            Jn = float(cost(Xn[None], Un[None])[0].sum())
            if Jn < J:
                improved = True
                break
        if not improved:
            mu = max(mu * 10.0, 1e-4)
            if mu > 1e8:
                break
            continue
        rel = (J - Jn) / max(abs(J), 1e-12)
        X, U, J = Xn, Un, Jn
        mu = max(mu / 10.0, 1e-9)
        if rel < tol:
            break
    return ILQRSolution(X=X, U=U, K=K, cost=J)
