"""Time-varying linear-Gaussian controllers q(u_t|x_t) = N(K_t x_t + k_t, Σ_t) (paper §4.2).

The IOC importance weights need log q(τ) = Σ_t log N(u_t | K_t x_t + k_t, Σ_t) (paper §4, Eq. 4);
the dynamics terms of q(τ) are the same under every controller and are left out.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gcl.arrays import check_trajectories
from gcl.config import check, setting
from gcl.errors import UserError

_LOG_2PI = float(np.log(2.0 * np.pi))


def _check_finite(name: str, a: np.ndarray, where: str) -> None:
    if not np.all(np.isfinite(a)):
        raise UserError(f"{where}: {name}: contains NaN or inf")


@dataclass(frozen=True)
class LinearGaussianController:
    """q(u_t|x_t) = N(K_t x_t + k_t, cov_t) for t = 0..T-1.

    Shapes: K (T, dU, dX), k (T, dU), cov (T, dU, dU) symmetric positive definite.
    ``chol`` (lower Cholesky factor of cov) and ``inv_cov`` are derived once.
    """

    K: np.ndarray
    k: np.ndarray
    cov: np.ndarray

    def __post_init__(self) -> None:
        K = np.ascontiguousarray(self.K, dtype=np.float64)
        k = np.ascontiguousarray(self.k, dtype=np.float64)
        cov = np.ascontiguousarray(self.cov, dtype=np.float64)
        where = "controller"
        if K.ndim != 3 or k.ndim != 2 or cov.ndim != 3:
            raise UserError(f"{where}: K/k/cov: expected shapes (T,dU,dX), (T,dU), (T,dU,dU), "
                            f"got {K.shape}, {k.shape}, {cov.shape}")
        T, dU, _ = K.shape
        if k.shape != (T, dU) or cov.shape != (T, dU, dU):
            raise UserError(f"{where}: k/cov: shapes {k.shape}, {cov.shape} do not match K {K.shape}")
        for name, a in (("K", K), ("k", k), ("cov", cov)):
            _check_finite(name, a, where)
        cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
        try:
            chol = np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            raise UserError(f"{where}: cov: not positive definite") from None
        eye = np.broadcast_to(np.eye(dU), cov.shape)
        inv_chol = np.linalg.solve(chol, eye)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "k", k)
        object.__setattr__(self, "cov", cov)
        object.__setattr__(self, "chol", chol)
        object.__setattr__(self, "inv_cov", np.einsum("tji,tjk->tik", inv_chol, inv_chol))
        object.__setattr__(self, "_log_det", 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(-1))

    @property
    def log_det_cov(self) -> np.ndarray:
        """(T,) array of log det Σ_t."""
        return self._log_det

    @property
    def horizon(self) -> int:
        return int(self.K.shape[0])

    @property
    def dX(self) -> int:
        return int(self.K.shape[2])

    @property
    def dU(self) -> int:
        return int(self.K.shape[1])

    def mean_action(self, t: int, x: np.ndarray) -> np.ndarray:
        """K_t x + k_t."""
        return self.K[t] @ np.asarray(x, dtype=np.float64) + self.k[t]

    def action(self, t: int, x: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        """u_t = K_t x + k_t + chol(Σ_t) ε with ε ~ N(0, I) given as ``noise`` (None: the mean)."""
        u = self.mean_action(t, x)
        if noise is not None:
            u = u + self.chol[t] @ np.asarray(noise, dtype=np.float64)
        return u

    def log_prob_steps(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """(N, T) array of log N(u_t | K_t x_t + k_t, Σ_t)."""
        X = np.asarray(X, dtype=np.float64)
        U = np.asarray(U, dtype=np.float64)
        if X.ndim == 2:
            X, U = X[None], U[None]
        T = self.horizon
        if X.shape[1:] != (T, self.dX) or U.shape[1:] != (T, self.dU) or X.shape[0] != U.shape[0]:
            raise UserError(f"controller: X/U: shapes {X.shape}, {U.shape} do not match "
                            f"(N, {T}, {self.dX}) and (N, {T}, {self.dU})")
        resid = U - np.einsum("tux,ntx->ntu", self.K, X) - self.k[None]
        maha = np.einsum("ntu,tuv,ntv->nt", resid, self.inv_cov, resid)
        return -0.5 * (maha + self._log_det[None] + self.dU * _LOG_2PI)

    def log_prob(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """(N,) array of Σ_t log N(u_t | K_t x_t + k_t, Σ_t) (the controller part of log q(τ))."""
        return self.log_prob_steps(X, U).sum(axis=1)

    def sample(self, x_next: Callable[[int, np.ndarray, np.ndarray], np.ndarray], x0: np.ndarray,
               rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Roll out one trajectory with a step function ``x_next(t, x, u) -> x``: (X (T,dX), U (T,dU))."""
        T = self.horizon
        X = np.empty((T, self.dX))
        U = np.empty((T, self.dU))
        x = np.asarray(x0, dtype=np.float64)
        for t in range(T):
            X[t] = x
            U[t] = self.action(t, x, rng.standard_normal(self.dU))
            if t + 1 < T:
                x = np.asarray(x_next(t, x, U[t]), dtype=np.float64)
        return X, U

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Plain arrays for safetensors: K, k, cov."""
        return {"K": self.K.copy(), "k": self.k.copy(), "cov": self.cov.copy()}

    @classmethod
    def from_arrays(cls, d: dict[str, np.ndarray]) -> "LinearGaussianController":
        """Inverse of :meth:`to_arrays` (exact)."""
        missing = [name for name in ("K", "k", "cov") if name not in d]
        if missing:
            raise UserError(f"controller arrays: {', '.join(missing)}: missing")
        return cls(np.asarray(d["K"]), np.asarray(d["k"]), np.asarray(d["cov"]))


INIT_SOURCES = ("demo", "random")


@dataclass(frozen=True)
class InitSettings:
    """q_0, the controller Algorithm 1 starts from (line 1; ``[train.init]``)."""

    source: str = setting("demo", choices=INIT_SOURCES, help="demo: fitted to the condition's demos; random: "
                          "exploration around z_0 (paper §6.1)")
    variance: float = setting(0.03, above=0, help="exploration variance of q_0 as a fraction of (half the action "
                              "range)², so it means the same on every task")
    ridge: float = setting(10.0, low=0, help="ridge of the demo-fitted q_0's regression of u on z: with few demos "
                           "it keeps q_0 near open loop")

    def __post_init__(self) -> None:
        check(self)


def _variance_cov(variance: float | np.ndarray, T: int, dU: int) -> np.ndarray:
    var = np.broadcast_to(np.asarray(variance, dtype=np.float64), (dU,))
    if np.any(var <= 0) or not np.all(np.isfinite(var)):
        raise UserError(f"controller init: variance: must be positive and finite, got {variance}")
    return np.broadcast_to(np.diag(var), (T, dU, dU)).copy()


def init_random_controller(x0: np.ndarray, dU: int, T: int, variance: float | np.ndarray = 1.0,
                           gain: float = 0.0, damping: float = 0.0,
                           u0: np.ndarray | None = None) -> LinearGaussianController:
    """Random exploration around x0 (Algorithm 1, line 1):
    u_t ~ N(u0 − gain·(q_t − q0) − damping·(q̇_t − q̇0), variance·I).

    q are the first min(dU, dX) state coordinates and q̇ the next dU ones (the layout [q, q̇] of a
    torque-controlled arm), so gain/damping > 0 give a PD pull back toward x0 that keeps long rollouts
    near it; gain = damping = 0 is pure Gaussian exploration. ``variance`` is a scalar or per action.
    """
    x0 = np.asarray(x0, dtype=np.float64).reshape(-1)
    _check_finite("x0", x0, "controller init")
    dX = x0.shape[0]
    if T < 1 or dU < 1:
        raise UserError(f"controller init: T/dU: must be positive, got T={T}, dU={dU}")
    G = np.zeros((dU, dX))
    m = min(dU, dX)
    G[np.arange(m), np.arange(m)] = gain
    mv = max(0, min(dU, dX - dU))
    G[np.arange(mv), dU + np.arange(mv)] = damping
    K = np.broadcast_to(-G, (T, dU, dX)).copy()
    u_bias = np.zeros(dU) if u0 is None else np.asarray(u0, dtype=np.float64).reshape(dU)
    k = np.broadcast_to(u_bias - K[0] @ x0, (T, dU)).copy()
    return LinearGaussianController(K, k, _variance_cov(variance, T, dU))


def init_demo_controller(X: np.ndarray, U: np.ndarray, variance: float | np.ndarray = 1.0,
                         ridge: float = 1e-2) -> LinearGaussianController:
    """Controller fitted to demonstrations: per-t ridge regression of u_t on x_t (Algorithm 1, line 1).

    X (N, T, dX), U (N, T, dU). The regression is centred (k_t from the means) and the ridge is
    relative to the state covariance's trace, so N = 1 demo gives K_t = 0, k_t = u_t (open loop).
    The exploration covariance is ``variance``·I (a setting, not the residual).
    """
    X, U = check_trajectories(X, U, "demos")
    N, T, dX = X.shape
    dU = U.shape[2]
    x_mean = X.mean(axis=0)
    u_mean = U.mean(axis=0)
    dx = X - x_mean[None]
    du = U - u_mean[None]
    sxx = np.einsum("ntx,nty->txy", dx, dx) / N
    sux = np.einsum("ntu,ntx->tux", du, dx) / N
    scale = np.trace(sxx, axis1=1, axis2=2) / dX + 1e-8
    reg = sxx + ridge * scale[:, None, None] * np.eye(dX)[None]
    # K_t = sux_t reg_t^{-1}  ⇔  reg_t K_tᵀ = sux_tᵀ
    K = np.swapaxes(np.linalg.solve(reg, np.swapaxes(sux, 1, 2)), 1, 2)
    k = u_mean - np.einsum("tux,tx->tu", K, x_mean)
    return LinearGaussianController(K, k, _variance_cov(variance, T, dU))
