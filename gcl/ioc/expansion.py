"""Averaging per-sample quadratic cost models into one :class:`CostExpansion` (paper §4.2, Appendix A)."""

from __future__ import annotations

import numpy as np

from gcl.policy.expansion import CostExpansion


def average_expansion(X: np.ndarray, U: np.ndarray, l: np.ndarray, lx: np.ndarray, lu: np.ndarray,
                      lxx: np.ndarray, luu: np.ndarray, lux: np.ndarray) -> CostExpansion:
    """Mean over samples of the local quadratic models q_n(z) = l_n + g_nᵀ(z − z_n) + ½(z − z_n)ᵀH_n(z − z_n),
    re-expressed about the per-t sample mean z̄_t = (x̄_t, ū_t).

    Inputs are per-sample arrays with a leading N axis; the result is exact for quadratic costs.
    """
    x_ref, u_ref = X.mean(axis=0), U.mean(axis=0)
    dx, du = x_ref[None] - X, u_ref[None] - U                       # δ_n = z̄ − z_n
    Hdx = np.einsum("ntij,ntj->nti", lxx, dx) + np.einsum("ntui,ntu->nti", lux, du)
    Hdu = np.einsum("ntuj,ntj->ntu", lux, dx) + np.einsum("ntuv,ntv->ntu", luu, du)
    gx, gu = lx + Hdx, lu + Hdu
    value = l + np.einsum("nti,nti->nt", lx, dx) + np.einsum("ntu,ntu->nt", lu, du) \
        + 0.5 * (np.einsum("nti,nti->nt", dx, Hdx) + np.einsum("ntu,ntu->nt", du, Hdu))
    lxx_m = lxx.mean(axis=0)
    luu_m = luu.mean(axis=0)
    return CostExpansion(x_ref=x_ref, u_ref=u_ref, l=value.mean(axis=0), lx=gx.mean(axis=0), lu=gu.mean(axis=0),
                         lxx=0.5 * (lxx_m + np.swapaxes(lxx_m, 1, 2)), luu=0.5 * (luu_m + np.swapaxes(luu_m, 1, 2)),
                         lux=lux.mean(axis=0))
