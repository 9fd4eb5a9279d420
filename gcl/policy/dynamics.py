"""Time-varying linear-Gaussian dynamics p(x_{t+1}|x_t,u_t) = N(F_t [x_t; u_t] + f_t, Σ_t) fitted from
samples with a Normal-inverse-Wishart prior from a GMM over (x, u, x') tuples (Levine & Abbeel 2014;
the paper's §4.2 and Appendix A: "iteratively fitting time-varying linear dynamics to samples").
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcl import config
from gcl.arrays import check_trajectories
from gcl.config import check, setting
from gcl.errors import UserError
from gcl.policy.gmm import GaussianMixture, fit_gmm


@dataclass(frozen=True)
class LinearDynamics:
    """x_{t+1} ~ N(F_t [x_t; u_t] + f_t, cov_t), t = 0..T-2.

    Shapes: F (T-1, dX, dX+dU), f (T-1, dX), cov (T-1, dX, dX).
    """

    F: np.ndarray
    f: np.ndarray
    cov: np.ndarray

    @property
    def dX(self) -> int:
        return int(self.F.shape[1])

    @property
    def dU(self) -> int:
        return int(self.F.shape[2] - self.F.shape[1])

    def to_arrays(self, prefix: str = "dynamics.") -> dict[str, np.ndarray]:
        return {prefix + "F": self.F.copy(), prefix + "f": self.f.copy(), prefix + "cov": self.cov.copy()}

    @classmethod
    def from_arrays(cls, d: dict[str, np.ndarray], prefix: str = "dynamics.") -> "LinearDynamics":
        try:
            return cls(*(np.asarray(d[prefix + n], dtype=np.float64) for n in ("F", "f", "cov")))
        except KeyError as e:
            raise UserError(f"dynamics arrays: {e.args[0]}: missing") from None


def transition_tuples(X: np.ndarray, U: np.ndarray) -> np.ndarray:
    """(N, T-1, 2dX+dU) array of [x_t, u_t, x_{t+1}]."""
    return np.concatenate([X[:, :-1], U[:, :-1], X[:, 1:]], axis=2)


@dataclass(frozen=True)
class DynamicsPriorSettings:
    """GMM prior settings (``[train.dynamics_prior]``; after cbfinn/gps DYN_PRIOR_GMM, with fewer
    clusters and EM steps)."""

    max_clusters: int = setting(8, low=1, help="most GMM clusters over (x_t, u_t, x_t+1) tuples")
    min_samples_per_cluster: int = setting(40, low=1, help="tuples per cluster: fewer clusters on few samples")
    max_samples: int = setting(20, low=1, help="most recent trajectories kept for the GMM")
    strength: float = setting(1.0, above=0, help="pseudo-counts m = n0 of the Normal-inverse-Wishart prior")
    max_iterations: int = setting(20, low=1, help="EM iterations of the first fit (warm starts stop earlier)")

    def __post_init__(self) -> None:
        check(self)


@dataclass
class DynamicsPrior:
    """GMM over recent (x_t, u_t, x_{t+1}) tuples, turned into a Normal-inverse-Wishart prior per t."""

    settings: DynamicsPriorSettings = field(default_factory=DynamicsPriorSettings)
    X: np.ndarray | None = None
    U: np.ndarray | None = None
    gmm: GaussianMixture | None = None
    n_updates: int = 0
    seed: int = 0  # of the GMM's initialisation, with the update count

    def update(self, X: np.ndarray, U: np.ndarray) -> None:
        """Append trajectories (keep the last ``max_samples``) and refit the GMM (warm start)."""
        X, U = check_trajectories(X, U, "dynamics prior", min_T=2)
        if self.X is not None:
            if self.X.shape[1:] != X.shape[1:] or self.U.shape[1:] != U.shape[1:]:
                raise UserError(f"dynamics prior: X/U: shapes {X.shape}, {U.shape} differ from the "
                                f"stored {self.X.shape}, {self.U.shape}")
            X = np.concatenate([self.X, X])
            U = np.concatenate([self.U, U])
        s = self.settings
        self.X, self.U = X[-s.max_samples:], U[-s.max_samples:]
        points = transition_tuples(self.X, self.U).reshape(-1, 2 * X.shape[2] + U.shape[2])
        n_clusters = max(2, min(s.max_clusters, points.shape[0] // s.min_samples_per_cluster))
        rng = np.random.default_rng([self.seed, self.n_updates])
        self.gmm = fit_gmm(points, n_clusters, rng, s.max_iterations, warm_start=self.gmm)
        self.n_updates += 1

    def eval(self, tuples: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
        """NIW hyperparameters per step from tuples (T-1, N, d): μ0 (T-1, d), Φ (T-1, d, d), m, n0.

        The cluster weights at t are the posterior p(k|·) averaged over that step's N tuples;
        μ0 and Φ/m are the mixture's moments under those weights (Levine & Abbeel 2014, App. A.3 of
        Levine, Finn et al. 2015).
        """
        if self.gmm is None:
            raise UserError("dynamics prior: gmm: eval before update")
        Tm1, N, d = tuples.shape
        resp = self.gmm.responsibilities(tuples.reshape(-1, d)).reshape(Tm1, N, -1)
        w = resp.mean(axis=1)  # (T-1, K)
        mu0 = w @ self.gmm.means
        diff = self.gmm.means[None] - mu0[:, None]  # (T-1, K, d)
        phi = (np.einsum("tk,kij->tij", w, self.gmm.covs)
               + np.swapaxes(diff * w[:, :, None], 1, 2) @ diff)
        m = n0 = float(self.settings.strength)
        return mu0, phi * m, m, n0

    def state_arrays(self) -> dict[str, np.ndarray]:
        """Buffer and GMM as plain arrays (safetensors)."""
        out: dict[str, np.ndarray] = {}
        if self.X is not None:
            out["prior.X"], out["prior.U"] = self.X.copy(), self.U.copy()
        if self.gmm is not None:
            out.update(self.gmm.to_arrays("prior.gmm."))
        return out

    def state_json(self) -> dict[str, Any]:
        return {"settings": config.to_dict(self.settings), "n_updates": self.n_updates, "seed": self.seed}

    @classmethod
    def restore(cls, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> "DynamicsPrior":
        """Inverse of :meth:`state_arrays` / :meth:`state_json` (exact)."""
        try:
            settings = config.build(DynamicsPriorSettings, meta["settings"], "dynamics prior state: settings")
            n_updates, seed = int(meta["n_updates"]), int(meta["seed"])
        except (KeyError, TypeError) as e:
            raise UserError(f"dynamics prior state: settings/n_updates/seed: invalid ({e})") from None
        prior = cls(settings=settings, n_updates=n_updates, seed=seed)
        if "prior.X" in arrays:
            prior.X = np.asarray(arrays["prior.X"], dtype=np.float64)
            prior.U = np.asarray(arrays["prior.U"], dtype=np.float64)
        if "prior.gmm.means" in arrays:
            prior.gmm = GaussianMixture.from_arrays(arrays, "prior.gmm.")
        return prior


def fit_dynamics(X: np.ndarray, U: np.ndarray, prior: DynamicsPrior | None = None,
                 regularization: float = 1e-6) -> LinearDynamics:
    """Per-t MAP fit of the joint Gaussian over [x_t, u_t, x_{t+1}], conditioned on (x_t, u_t).

    With a prior (μ0, Φ, m, n0):  Σ = (N Σ̂ + Φ + N m/(N+m) (μ̂−μ0)(μ̂−μ0)ᵀ) / (N + n0), μ = μ̂.
    Without a prior N ≥ 2 samples are needed (and N > dX + dU for a well-posed fit).
    All time steps are solved at once (batched over t).
    """
    X, U = check_trajectories(X, U, "fit_dynamics", min_T=2)
    N, T, dX = X.shape
    dU = U.shape[2]
    dXU = dX + dU
    if prior is None and N < 2:
        raise UserError(f"fit_dynamics: X: needs at least 2 samples without a prior, got {N}")
    pts = np.swapaxes(transition_tuples(X, U), 0, 1)  # (T-1, N, d)
    mu = pts.mean(axis=1)
    diff = pts - mu[:, None]
    emp = (np.swapaxes(diff, 1, 2) @ diff) / N
    if prior is not None:
        mu0, phi, m, n0 = prior.eval(pts)
        dm = mu - mu0
        sigma = (N * emp + phi + (N * m / (N + m)) * np.einsum("ti,tj->tij", dm, dm)) / (N + n0)
    else:
        sigma = emp
    sigma = 0.5 * (sigma + np.swapaxes(sigma, 1, 2))
    sigma[:, :dXU, :dXU] += regularization * np.eye(dXU)
    s_in = sigma[:, :dXU, :dXU]
    s_cross = sigma[:, :dXU, dXU:]
    F = np.swapaxes(np.linalg.solve(s_in, s_cross), 1, 2)  # (T-1, dX, dXU)
    f = mu[:, dXU:] - np.einsum("tij,tj->ti", F, mu[:, :dXU])
    cov = sigma[:, dXU:, dXU:] - F @ s_in @ np.swapaxes(F, 1, 2)
    cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    if not (np.all(np.isfinite(F)) and np.all(np.isfinite(cov))):
        raise UserError("fit_dynamics: F/cov: NaN in the fitted dynamics")
    # C-contiguous, like arrays restored from a checkpoint, so a resumed run computes bit for bit alike.
    return LinearDynamics(np.ascontiguousarray(F), np.ascontiguousarray(f), np.ascontiguousarray(_psd_floor(cov)))


def _psd_floor(cov: np.ndarray) -> np.ndarray:
    """Clip negative eigenvalues (round-off of the conditional covariance) to zero."""
    lam, vec = np.linalg.eigh(cov)
    if lam.min() >= 0.0:
        return cov
    return (vec * np.maximum(lam, 0.0)[:, None, :]) @ np.swapaxes(vec, 1, 2)


def initial_state_distribution(X: np.ndarray, min_variance: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Empirical mean and covariance of x_0 over samples (N, T, dX), floored at ``min_variance``·I."""
    x0 = np.asarray(X, dtype=np.float64)[:, 0]
    mean = x0.mean(axis=0)
    diff = x0 - mean
    cov = diff.T @ diff / max(1, x0.shape[0]) + min_variance * np.eye(x0.shape[1])
    return mean, cov
