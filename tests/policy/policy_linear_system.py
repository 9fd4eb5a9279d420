"""A small linear system with a quadratic cost, shared by the policy tests (double integrator in 2-D)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcl.policy import CostExpansion, LinearDynamics, LinearGaussianController


@dataclass
class LinearQuadratic:
    T: int = 25
    dt: float = 0.1
    noise_std: float = 1e-3
    x0_std: float = 0.3

    def __post_init__(self) -> None:
        dX, dU, dt = 4, 2, self.dt
        self.dX, self.dU = dX, dU
        self.A = np.eye(dX)
        self.A[0, 2] = self.A[1, 3] = dt
        self.B = np.zeros((dX, dU))
        self.B[2, 0] = self.B[3, 1] = dt
        self.Q = np.diag([100.0, 100.0, 10.0, 10.0])
        self.Qf = 10.0 * self.Q
        self.R = np.eye(dU)
        self.x0 = np.array([1.0, -1.0, 0.0, 0.0])

    def true_dynamics(self) -> LinearDynamics:
        T, dX = self.T, self.dX
        F = np.broadcast_to(np.hstack([self.A, self.B]), (T - 1, dX, dX + self.dU)).copy()
        cov = np.broadcast_to(self.noise_std ** 2 * np.eye(dX), (T - 1, dX, dX)).copy()
        return LinearDynamics(F, np.zeros((T - 1, dX)), cov)

    def lxx(self) -> np.ndarray:
        lxx = np.broadcast_to(self.Q, (self.T, self.dX, self.dX)).copy()
        lxx[-1] = self.Qf
        return lxx

    def expansion(self) -> CostExpansion:
        """c_t = ½ xᵀ Q x + ½ uᵀ R u (Q_f at the last step): exact, about the origin."""
        T, dX, dU = self.T, self.dX, self.dU
        return CostExpansion(np.zeros((T, dX)), np.zeros((T, dU)), np.zeros(T), np.zeros((T, dX)),
                             np.zeros((T, dU)), self.lxx(), np.broadcast_to(self.R, (T, dU, dU)).copy(),
                             np.zeros((T, dU, dX)))

    def riccati(self) -> tuple[np.ndarray, np.ndarray]:
        """Finite-horizon discrete Riccati recursion: gains K_t (T, dU, dX) and Q_uu,t (T, dU, dU)."""
        T, A, B, R = self.T, self.A, self.B, self.R
        lxx = self.lxx()
        K = np.zeros((T, self.dU, self.dX))
        Quu = np.zeros((T, self.dU, self.dU))
        Quu[-1] = R
        P = lxx[-1]
        for t in range(T - 2, -1, -1):
            Quu[t] = R + B.T @ P @ B
            Qux = B.T @ P @ A
            K[t] = -np.linalg.solve(Quu[t], Qux)
            P = lxx[t] + A.T @ P @ A + Qux.T @ K[t]
            P = 0.5 * (P + P.T)
        return K, Quu

    def sample(self, controller: LinearGaussianController, n: int, rng: np.random.Generator
               ) -> tuple[np.ndarray, np.ndarray]:
        """n rollouts from x0 + N(0, x0_std²) with Gaussian process noise (vectorised over samples)."""
        T, dX, dU = self.T, self.dX, self.dU
        X = np.empty((n, T, dX))
        U = np.empty((n, T, dU))
        x = self.x0 + self.x0_std * rng.standard_normal((n, dX))
        for t in range(T):
            X[:, t] = x
            U[:, t] = (x @ controller.K[t].T + controller.k[t]
                       + rng.standard_normal((n, dU)) @ controller.chol[t].T)
            x = x @ self.A.T + U[:, t] @ self.B.T + self.noise_std * rng.standard_normal((n, dX))
        return X, U
