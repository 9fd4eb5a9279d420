"""The quadratic cost expansion that the trajectory update consumes (paper §4.2, Appendix A).

The IOC costs (:mod:`gcl.ioc`) produce it; the LQR backward pass (:mod:`gcl.policy`) consumes it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CostExpansion:
    """Second-order expansion of the per-step cost c_t about a reference (x̄_t, ū_t).

    c_t(x̄+dx, ū+du) ≈ l_t + lx_t·dx + lu_t·du + ½ dxᵀ lxx_t dx + duᵀ lux_t dx + ½ duᵀ luu_t du

    Shapes: x_ref (T, dX), u_ref (T, dU), l (T,), lx (T, dX), lu (T, dU),
    lxx (T, dX, dX), luu (T, dU, dU), lux (T, dU, dX). float64.
    """

    x_ref: np.ndarray
    u_ref: np.ndarray
    l: np.ndarray
    lx: np.ndarray
    lu: np.ndarray
    lxx: np.ndarray
    luu: np.ndarray
    lux: np.ndarray

    @property
    def horizon(self) -> int:
        return int(self.l.shape[0])

    def scaled(self, factor: float) -> "CostExpansion":
        """The expansion of factor·c (the reference point is unchanged)."""
        return CostExpansion(self.x_ref, self.u_ref, self.l * factor, self.lx * factor, self.lu * factor,
                             self.lxx * factor, self.luu * factor, self.lux * factor)
