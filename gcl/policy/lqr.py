"""LQR machinery on fitted linear-Gaussian dynamics: the forward pass (state-action marginals),
the backward pass on the KL-augmented cost, KL(q‖q̄) and the expected quadratic cost
(Levine & Abbeel 2014; the paper's §4.2 and Appendix A).

Notation: z_t = [x_t; u_t], d = dX + dU. The quadratic cost in absolute coordinates is
c_t(z) = c0_t + cz_tᵀ z + ½ zᵀ Czz_t z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcl.errors import UserError
from gcl.policy.controller import LinearGaussianController
from gcl.policy.dynamics import LinearDynamics
from gcl.policy.expansion import CostExpansion


@dataclass(frozen=True)
class LQRCost:
    """The LQR pass's cost c_t(z) = c0_t + cz_t·z + ½ zᵀ Czz_t z, z = [x; u], in absolute coordinates;
    Czz (T, d, d), cz (T, d), c0 (T,)."""

    Czz: np.ndarray
    cz: np.ndarray
    c0: np.ndarray

    @classmethod
    def from_expansion(cls, e: CostExpansion) -> "LQRCost":
        """Re-centre the expansion about its reference (x̄, ū) into absolute coordinates."""
        T, dX = e.lx.shape
        dU = e.lu.shape[1]
        Czz = np.empty((T, dX + dU, dX + dU))
        Czz[:, :dX, :dX] = e.lxx
        Czz[:, dX:, dX:] = e.luu
        Czz[:, dX:, :dX] = e.lux
        Czz[:, :dX, dX:] = np.swapaxes(e.lux, 1, 2)
        Czz = 0.5 * (Czz + np.swapaxes(Czz, 1, 2))
        zref = np.concatenate([e.x_ref, e.u_ref], axis=1)
        g = np.concatenate([e.lx, e.lu], axis=1)
        Cz_ref = np.einsum("tij,tj->ti", Czz, zref)
        cz = g - Cz_ref
        c0 = e.l - np.einsum("ti,ti->t", g, zref) + 0.5 * np.einsum("ti,ti->t", zref, Cz_ref)
        return cls(Czz, cz, c0)

    def expected(self, mu: np.ndarray, sigma: np.ndarray) -> np.ndarray:
        """(T,) array of E[c_t] under z_t ~ N(mu_t, sigma_t)."""
        return (self.c0 + np.einsum("ti,ti->t", self.cz, mu)
                + 0.5 * np.einsum("ti,tij,tj->t", mu, self.Czz, mu)
                + 0.5 * np.einsum("tij,tji->t", self.Czz, sigma))


def check_inputs(controller: LinearGaussianController, dynamics: LinearDynamics,
                 x0_mean: np.ndarray, x0_cov: np.ndarray, cost: CostExpansion | None = None) -> None:
    """Shapes agree and nothing is NaN, else a one-line UserError."""
    T, dX, dU = controller.horizon, controller.dX, controller.dU
    if dynamics.F.shape != (T - 1, dX, dX + dU) or dynamics.f.shape != (T - 1, dX) \
            or dynamics.cov.shape != (T - 1, dX, dX):
        raise UserError(f"trajectory update: dynamics: shapes {dynamics.F.shape}, {dynamics.f.shape}, "
                        f"{dynamics.cov.shape} do not match T={T}, dX={dX}, dU={dU}")
    if not (np.all(np.isfinite(dynamics.F)) and np.all(np.isfinite(dynamics.f))
            and np.all(np.isfinite(dynamics.cov))):
        raise UserError("trajectory update: dynamics: NaNs encountered in dynamics")
    if np.shape(x0_mean) != (dX,) or np.shape(x0_cov) != (dX, dX):
        raise UserError(f"trajectory update: x0_mean/x0_cov: shapes {np.shape(x0_mean)}, "
                        f"{np.shape(x0_cov)}, expected ({dX},), ({dX}, {dX})")
    if cost is not None and (cost.lx.shape != (T, dX) or cost.lu.shape != (T, dU)
                             or cost.lxx.shape != (T, dX, dX) or cost.luu.shape != (T, dU, dU)
                             or cost.lux.shape != (T, dU, dX) or cost.l.shape != (T,)):
        raise UserError(f"trajectory update: expansion: shapes do not match T={T}, dX={dX}, dU={dU}")
    if cost is not None and not all(np.all(np.isfinite(a)) for a in
                                    (cost.l, cost.lx, cost.lu, cost.lxx, cost.luu, cost.lux)):
        raise UserError("trajectory update: expansion: contains NaN or inf")


def forward(controller: LinearGaussianController, dynamics: LinearDynamics,
            x0_mean: np.ndarray, x0_cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Propagate N(x0_mean, x0_cov) through the dynamics under the controller.

    Returns the state-action marginals mu (T, d) and sigma (T, d, d) of z_t = [x_t; u_t].
    """
    T, dX, dU = controller.horizon, controller.dX, controller.dU
    d = dX + dU
    mu = np.empty((T, d))
    sigma = np.empty((T, d, d))
    mx = np.asarray(x0_mean, dtype=np.float64)
    Sx = np.asarray(x0_cov, dtype=np.float64)
    K, k, cov = controller.K, controller.k, controller.cov
    for t in range(T):
        KS = K[t] @ Sx
        mu[t, :dX] = mx
        mu[t, dX:] = K[t] @ mx + k[t]
        sigma[t, :dX, :dX] = Sx
        sigma[t, dX:, :dX] = KS
        sigma[t, :dX, dX:] = KS.T
        sigma[t, dX:, dX:] = KS @ K[t].T + cov[t]
        if t + 1 < T:
            Ft = dynamics.F[t]
            mx = Ft @ mu[t] + dynamics.f[t]
            Sx = Ft @ sigma[t] @ Ft.T + dynamics.cov[t]
            Sx = 0.5 * (Sx + Sx.T)
    return mu, sigma


def kl_divergence(new: LinearGaussianController, old: LinearGaussianController,
                  mu: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """(T,) array of E_{x_t ~ q_new}[KL(q_new(u_t|x_t) ‖ q_old(u_t|x_t))] with marginals (mu, sigma)."""
    dX, dU = new.dX, new.dU
    P = old.inv_cov
    dK = new.K - old.K
    dmean = np.einsum("tux,tx->tu", dK, mu[:, :dX]) + new.k - old.k
    dKPdK = np.swapaxes(dK, 1, 2) @ P @ dK  # (T, dX, dX)
    quad = (np.einsum("tu,tu->t", dmean, np.einsum("tuv,tv->tu", P, dmean))
            + np.einsum("txy,tyx->t", dKPdK, sigma[:, :dX, :dX]))
    trace = np.einsum("tuv,tvu->t", P, new.cov)
    return 0.5 * (trace - dU + old.log_det_cov - new.log_det_cov + quad)


def kl_cost_terms(old: LinearGaussianController) -> tuple[np.ndarray, np.ndarray]:
    """−log q̄(u|x) up to a constant as (Pzz (T,d,d), pz (T,d)):  ½ zᵀ Pzz z + pzᵀ z."""
    K, k, P = old.K, old.k, old.inv_cov
    dX = old.dX
    PK = P @ K
    T, dU = k.shape
    Pzz = np.empty((T, dX + dU, dX + dU))
    Pzz[:, :dX, :dX] = np.swapaxes(K, 1, 2) @ PK
    Pzz[:, :dX, dX:] = -np.swapaxes(PK, 1, 2)
    Pzz[:, dX:, :dX] = -PK
    Pzz[:, dX:, dX:] = P
    Pk = np.einsum("tuv,tv->tu", P, k)
    pz = np.concatenate([np.einsum("tux,tu->tx", K, Pk), -Pk], axis=1)
    return Pzz, pz


class NotPositiveDefinite(Exception):
    """Q_uu at some step is not positive definite for the η tried (the caller raises η)."""

    def __init__(self, t: int) -> None:
        super().__init__(f"Q_uu not positive definite at t={t}")
        self.t = t


def backward(Czz: np.ndarray, cz: np.ndarray, dynamics: LinearDynamics, dX: int) -> LinearGaussianController:
    """LQR backward pass (with the entropy term) on c_t(z) = cz·z + ½ zᵀ Czz z.

    K_t = −Q_uu⁻¹ Q_ux, k_t = −Q_uu⁻¹ q_u, Σ_t = Q_uu⁻¹ (the max-entropy optimum, Levine & Abbeel 2014).
    Raises :class:`NotPositiveDefinite` when a Q_uu has no Cholesky factor.
    """
    T, d, _ = Czz.shape
    dU = d - dX
    K = np.empty((T, dU, dX))
    k = np.empty((T, dU))
    cov = np.empty((T, dU, dU))
    V = np.zeros((dX, dX))
    v = np.zeros(dX)
    eye = np.eye(dU)
    for t in range(T - 1, -1, -1):
        Qzz = Czz[t].copy()
        qz = cz[t].copy()
        if t + 1 < T:
            Ft = dynamics.F[t]
            FV = Ft.T @ V
            Qzz += FV @ Ft
            qz += FV @ dynamics.f[t] + Ft.T @ v
        Qzz = 0.5 * (Qzz + Qzz.T)
        Quu = Qzz[dX:, dX:]
        try:
            L = np.linalg.cholesky(Quu)
        except np.linalg.LinAlgError:
            raise NotPositiveDefinite(t) from None
        Linv = np.linalg.solve(L, eye)
        Quu_inv = Linv.T @ Linv
        K[t] = -Quu_inv @ Qzz[dX:, :dX]
        k[t] = -Quu_inv @ qz[dX:]
        cov[t] = Quu_inv
        V = Qzz[:dX, :dX] + Qzz[:dX, dX:] @ K[t]
        V = 0.5 * (V + V.T)
        v = qz[:dX] + Qzz[:dX, dX:] @ k[t]
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(k)) and np.all(np.isfinite(cov))):
        raise NotPositiveDefinite(0)
    try:
        return LinearGaussianController(K, k, cov)
    except UserError:  # Q_uu⁻¹ numerically not PD (extreme conditioning): treat like a non-PD Q_uu
        raise NotPositiveDefinite(0) from None
