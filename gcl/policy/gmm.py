"""A small seeded Gaussian mixture fitted by EM, in numpy (the dynamics prior of Levine & Abbeel 2014,
as used by the paper's policy optimiser, §4.2 / Appendix A).

Cheap by construction: few clusters, few EM iterations, and a warm start from the previous fit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcl.errors import UserError

_LOG_2PI = float(np.log(2.0 * np.pi))


def _logsumexp(a: np.ndarray, axis: int) -> np.ndarray:
    m = np.max(a, axis=axis, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    return np.squeeze(m, axis=axis) + np.log(np.sum(np.exp(a - m), axis=axis))


def gaussian_log_density(points: np.ndarray, means: np.ndarray, covs: np.ndarray) -> np.ndarray:
    """(n, K) array of log N(x_i | μ_k, Σ_k) for points (n, d), means (K, d), covs (K, d, d)."""
    d = points.shape[1]
    chol = np.linalg.cholesky(covs)
    log_det = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(-1)
    out = np.empty((points.shape[0], means.shape[0]))
    # one 2-D product per cluster: no (K, n, d) temporary (the EM-step slowdown once blamed on the
    # stacked matmul was OpenBLAS threading, see gcl/__init__.py)
    for k in range(means.shape[0]):
        inv_chol_t = np.ascontiguousarray(np.linalg.solve(chol[k], np.eye(d)).T)  # L⁻ᵀ
        z = (points - means[k]) @ inv_chol_t  # rows: L⁻¹ (x − μ)
        out[:, k] = -0.5 * (np.einsum("nd,nd->n", z, z) + log_det[k] + d * _LOG_2PI)
    return out


@dataclass
class GaussianMixture:
    """Mixture Σ_k w_k N(μ_k, Σ_k): ``means (K, d)``, ``covs (K, d, d)``, ``log_weights (K,)``."""

    means: np.ndarray
    covs: np.ndarray
    log_weights: np.ndarray

    @property
    def n_clusters(self) -> int:
        return int(self.means.shape[0])

    @property
    def dim(self) -> int:
        return int(self.means.shape[1])

    def log_joint(self, points: np.ndarray) -> np.ndarray:
        """(n, K) array of log w_k + log N(x_i | μ_k, Σ_k)."""
        return gaussian_log_density(points, self.means, self.covs) + self.log_weights[None]

    def log_likelihood(self, points: np.ndarray) -> float:
        """Mean log p(x_i) over the points."""
        return float(np.mean(_logsumexp(self.log_joint(points), axis=1)))

    def responsibilities(self, points: np.ndarray) -> np.ndarray:
        """(n, K) posterior cluster probabilities p(k | x_i)."""
        lj = self.log_joint(points)
        return np.exp(lj - _logsumexp(lj, axis=1)[:, None])

    def to_arrays(self, prefix: str = "gmm.") -> dict[str, np.ndarray]:
        return {prefix + "means": self.means.copy(), prefix + "covs": self.covs.copy(),
                prefix + "log_weights": self.log_weights.copy()}

    @classmethod
    def from_arrays(cls, d: dict[str, np.ndarray], prefix: str = "gmm.") -> "GaussianMixture":
        try:
            return cls(np.asarray(d[prefix + "means"], dtype=np.float64),
                       np.asarray(d[prefix + "covs"], dtype=np.float64),
                       np.asarray(d[prefix + "log_weights"], dtype=np.float64))
        except KeyError as e:
            raise UserError(f"GMM arrays: {e.args[0]}: missing") from None


def _m_step(points: np.ndarray, resp: np.ndarray, ridge: float) -> GaussianMixture:
    """Maximum-likelihood means, covariances (+ ridge·I) and weights given responsibilities (n, K)."""
    n, d = points.shape
    nk = resp.sum(axis=0) + 1e-10  # (K,)
    means = (resp.T @ points) / nk[:, None]
    covs = np.empty((resp.shape[1], d, d))
    for k in range(resp.shape[1]):  # one 2-D product per cluster (see gaussian_log_density)
        diff = points - means[k]
        covs[k] = (diff.T * resp[:, k]) @ diff / nk[k]
    covs = 0.5 * (covs + np.swapaxes(covs, 1, 2)) + ridge * np.eye(d)[None]
    return GaussianMixture(means, covs, np.log(nk / nk.sum()))


def _kmeans_pp_init(points: np.ndarray, n_clusters: int, rng: np.random.Generator) -> np.ndarray:
    """Hard assignment (n, K) from k-means++ seeding (seeded, deterministic)."""
    n = points.shape[0]
    centres = [points[rng.integers(n)]]
    d2 = np.sum((points - centres[0]) ** 2, axis=1)
    for _ in range(1, n_clusters):
        total = d2.sum()
        idx = rng.choice(n, p=d2 / total) if total > 0 else rng.integers(n)
        centres.append(points[idx])
        d2 = np.minimum(d2, np.sum((points - points[idx]) ** 2, axis=1))
    c = np.stack(centres)
    labels = np.argmin(((points[:, None, :] - c[None]) ** 2).sum(-1), axis=1)
    return np.eye(n_clusters)[labels]


def fit_gmm(points: np.ndarray, n_clusters: int, rng: np.random.Generator, max_iterations: int = 20,
            tol: float = 1e-4, warm_start: GaussianMixture | None = None) -> GaussianMixture:
    """EM for a Gaussian mixture (Levine & Abbeel 2014, prior for the dynamics fit).

    ``warm_start`` (same d, at most K clusters) starts EM from a previous fit instead of k-means++
    seeding. Clusters left with less than one point's weight are dropped.
    The covariance ridge is 1e-6 × the mean per-dimension variance of the points.
    """
    points = np.asarray(points, dtype=np.float64)
    n, d = points.shape
    if n < 1 or not np.all(np.isfinite(points)):
        raise UserError("dynamics prior: points: empty or contains NaN/inf")
    n_clusters = max(1, min(int(n_clusters), n))
    ridge = 1e-6 * float(np.mean(np.var(points, axis=0))) + 1e-12
    if warm_start is not None and warm_start.dim == d and warm_start.n_clusters <= n_clusters:
        resp = _grow(warm_start, points, n_clusters, rng, ridge).responsibilities(points)
    else:
        resp = _kmeans_pp_init(points, n_clusters, rng)
    gmm = _m_step(points, resp, ridge)
    prev_ll = -np.inf
    for _ in range(max_iterations):
        lj = gmm.log_joint(points)
        norm = _logsumexp(lj, axis=1)
        ll = float(norm.mean())
        resp = np.exp(lj - norm[:, None])
        gmm = _m_step(points, resp, ridge)
        if abs(ll - prev_ll) < tol * max(1.0, abs(ll)):
            break
        prev_ll = ll
    return _prune(gmm, min_points=1.0 / n)


def _grow(gmm: GaussianMixture, points: np.ndarray, n_clusters: int, rng: np.random.Generator,
          ridge: float) -> GaussianMixture:
    """Add clusters at random points (with the data covariance) up to ``n_clusters``."""
    extra = n_clusters - gmm.n_clusters
    if extra <= 0:
        return gmm
    d = points.shape[1]
    cov = np.cov(points.T).reshape(d, d) + ridge * np.eye(d) if points.shape[0] > 1 else np.eye(d)
    means = np.concatenate([gmm.means, points[rng.choice(points.shape[0], extra, replace=False)]])
    covs = np.concatenate([gmm.covs, np.broadcast_to(cov, (extra, d, d))])
    lw = np.concatenate([gmm.log_weights + np.log(gmm.n_clusters / n_clusters),
                         np.full(extra, -np.log(n_clusters))])
    return GaussianMixture(means, covs, lw)


def _prune(gmm: GaussianMixture, min_points: float) -> GaussianMixture:
    """Drop clusters whose weight is below ``min_points`` (fewer than one point's worth)."""
    keep = np.exp(gmm.log_weights) >= min_points
    if keep.all() or not keep.any():
        return gmm
    lw = gmm.log_weights[keep]
    return GaussianMixture(gmm.means[keep], gmm.covs[keep], lw - _logsumexp(lw, axis=0))
