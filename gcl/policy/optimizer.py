"""The KL-constrained trajectory update (Levine & Abbeel 2014; the paper's §4.2 and Appendix A).

minimise E_q[c] (− H(q) in the max-ent variant)  s.t.  KL(q ‖ q̄) ≤ ε
Lagrangian, divided by η + ω (ω = 1 max-ent, else 0):  c/(η+ω) − η/(η+ω) log q̄ − H(q).
The dual variable η is found by a bracketing search in log η so that KL ≈ ε; an η at which some Q_uu
is not positive definite is a lower end of the bracket (KL → ∞ as η falls to the PD boundary);
ε = kl_step · step_mult · T, and step_mult is adapted from the predicted vs the actual improvement
of the last update (the GPS step-size rule).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcl import config
from gcl.config import SettingError, check, setting
from gcl.errors import UserError
from gcl.policy.controller import LinearGaussianController
from gcl.policy.dynamics import LinearDynamics
from gcl.policy.expansion import CostExpansion
from gcl.policy.lqr import (NotPositiveDefinite, LQRCost, backward, check_inputs, forward,
                            kl_cost_terms, kl_divergence)


@dataclass(frozen=True)
class TrajOptSettings:
    """Trajectory-update settings (``[train.traj_opt]``; after cbfinn/gps TRAJ_OPT_LQR and ALG)."""

    kl_step: float = setting(1.0, above=0, help="KL step ε per time step before the multiplier; smaller stays "
                             "nearer q_k (cbfinn/gps IOC pointmass: 1.0)")
    min_step_mult: float = setting(0.1, above=0, help="floor of ε's adaptive multiplier: the learned cost moves "
                                   "every iteration, so a good step can look like a loss under it, and a low "
                                   "floor lets ε shrink until q_k freezes")
    max_step_mult: float = setting(2.0, above=0, help="cap of ε's adaptive multiplier (cbfinn/gps IOC runs: 2-4)")
    max_ent: bool = setting(False, help="the max-ent objective E[c] − H(q), optimum q ∝ exp(−c) (paper §4.2); "
                            "off: KL-constrained LQR only")
    adapt_step: bool = setting(True, help="adapt ε from predicted vs actual improvement")
    kl_tolerance: float = setting(0.1, above=0, high=0.999, help="|KL − ε| ≤ tol·ε counts as converged")
    min_eta: float = setting(1e-8, above=0, help="lower end of the η dual search")
    max_eta: float = setting(1e16, above=0, help="upper end of the η dual search")
    max_dual_iterations: int = setting(50, low=1, help="most steps of the η dual search")
    pd_eta_step: float = setting(1e-4, above=0, help="first increment of η when Q_uu is not positive definite "
                                 "(doubled each time)")

    def __post_init__(self) -> None:
        check(self)
        if self.min_step_mult > self.max_step_mult:
            raise SettingError("min_step_mult", f"{self.min_step_mult} is above max_step_mult {self.max_step_mult}")
        if not self.min_eta < self.max_eta:
            raise SettingError("min_eta", f"{self.min_eta} is not below max_eta {self.max_eta}")


@dataclass(frozen=True)
class UpdateResult:
    """One trajectory update: the new controller and what the dual search found."""

    controller: LinearGaussianController
    eta: float
    kl: float
    kl_target: float
    kl_tolerance: float            # relative; the update satisfies kl ≤ kl_target·(1 + kl_tolerance)
    predicted_cost: float          # E[Σ_t c_t] of the new controller under the fitted dynamics
    converged: bool                # |kl − ε| ≤ tol·ε, or the constraint is inactive at the lowest admissible η
    eta_raised_for_pd: bool        # some η tried had a Q_uu that is not positive definite
    dual_iterations: int
    step_mult: float               # the step multiplier used for kl_target
    improvement: dict[str, float] = field(default_factory=dict)  # previous/predicted/actual costs


def step_multiplier_change(predicted_improvement: float, actual_improvement: float) -> float:
    """GPS step-size rule: pred / (2·max(1e-4, pred − actual)), clipped to [0.1, 5]."""
    new_mult = predicted_improvement / (2.0 * max(1e-4, predicted_improvement - actual_improvement))
    return float(np.clip(new_mult, 0.1, 5.0))


# two η closer than this (relative) are one point: the bracket has closed
_ETA_RTOL = 1e-9


def _next_eta(lo: float, hi: float, kl_lo: float | None, kl_hi: float | None, target: float) -> float:
    """Next η of the dual search in log η: below the target with the lower end unevaluated, try the
    lowest admissible η (the constraint may be inactive there); above it with the upper end open,
    step up at most ×10; with Q_uu not PD at the lower end (``kl_lo`` = ∞), bisect in log η towards
    the PD boundary; once bracketed by two PD ends, interpolate log KL linearly in log η (kept inside
    the middle 80 % of the bracket)."""
    if kl_hi is not None and kl_lo is None:
        return lo
    if kl_lo is not None and kl_hi is None:
        return min(math.sqrt(lo * hi), 10.0 * lo)
    if kl_lo is None or math.isinf(kl_lo):
        return math.sqrt(lo * hi)
    a, b = math.log(lo), math.log(hi)
    fa, fb = math.log(kl_lo) - math.log(target), math.log(max(kl_hi, 1e-300)) - math.log(target)
    x = a + (b - a) * fa / (fa - fb) if fa != fb else 0.5 * (a + b)
    return math.exp(min(max(x, a + 0.1 * (b - a)), b - 0.1 * (b - a)))


def expected_cost(controller: LinearGaussianController, dynamics: LinearDynamics,
                  x0_mean: np.ndarray, x0_cov: np.ndarray, cost: LQRCost) -> float:
    """E[Σ_t c_t] under the forward pass of the controller through the dynamics (Laplace estimate)."""
    mu, sigma = forward(controller, dynamics, x0_mean, x0_cov)
    return float(cost.expected(mu, sigma).sum())


class NoPositiveDefiniteStep(UserError):
    """No η up to ``max_eta`` gives a positive-definite backward pass: the trajectory update has no
    solution for this cost, dynamics and KL reference."""


class TrajectoryOptimizer:
    """Per-condition step state (η, step_mult, the last update's inputs) and the trajectory update."""

    def __init__(self, settings: TrajOptSettings | None = None) -> None:
        self.settings = settings if settings is not None else TrajOptSettings()
        self.eta = 1.0
        self.step_mult = 1.0
        # the last update's input controller, dynamics, x0 distribution and the cost it was planned under
        self._prev: tuple[LinearGaussianController, LinearDynamics, np.ndarray, np.ndarray, LQRCost] | None = None

    # ---- the η-parameterised pieces -------------------------------------------------------------

    def _solve(self, eta: float, cost: LQRCost, Pzz: np.ndarray, pz: np.ndarray, dynamics: LinearDynamics,
               dX: int, limit: float | None = None
               ) -> tuple[LinearGaussianController | None, float, float | None]:
        """Backward pass at η. Where some Q_uu is not PD, η is raised (η₀ + δ, δ doubling from
        max(pd_eta_step, 1e-3 η₀), as cbfinn/gps does) until every Q_uu is PD, staying below ``limit``
        (an η known to be PD; reaching it gives no controller). Returns (the controller or None, the η
        used, the largest η found not PD or None): the dual search bisects between the last two."""
        s = self.settings
        omega = 1.0 if s.max_ent else 0.0
        eta0, delta, failed = eta, max(s.pd_eta_step, 1e-3 * eta), None
        while True:
            a, b = 1.0 / (eta + omega), eta / (eta + omega)
            try:
                return backward(a * cost.Czz + b * Pzz, a * cost.cz + b * pz, dynamics, dX), eta, failed
            except NotPositiveDefinite:
                failed = eta
                eta = eta0 + delta
                delta *= 2.0
                if limit is not None and eta >= limit:
                    return None, failed, failed
                if eta > s.max_eta:
                    raise NoPositiveDefiniteStep(f"trajectory update: Q_uu: no positive-definite solution even "
                                                 f"for eta={eta:.3g}") from None

    # ---- step-size adaptation -------------------------------------------------------------------

    def _adapted_step_mult(self, controller: LinearGaussianController, dynamics: LinearDynamics,
                           x0_mean: np.ndarray, x0_cov: np.ndarray, cost: LQRCost
                           ) -> tuple[float, dict[str, float]]:
        """GPS step adjustment: the last update went from q_prev to ``controller``, predicting E[c]
        under the old dynamics and the cost expansion it was planned with; the new dynamics and
        ``cost`` (that cost expanded about the new samples) give the actual value."""
        if self._prev is None or not self.settings.adapt_step:
            return self.step_mult, {}
        prev_ctrl, prev_dyn, prev_m, prev_S, prev_cost = self._prev
        if prev_ctrl.K.shape != controller.K.shape:
            return self.step_mult, {}
        previous = expected_cost(prev_ctrl, prev_dyn, prev_m, prev_S, prev_cost)
        predicted = expected_cost(controller, prev_dyn, prev_m, prev_S, prev_cost)
        actual = expected_cost(controller, dynamics, x0_mean, x0_cov, cost)
        change = step_multiplier_change(previous - predicted, previous - actual)
        s = self.settings
        step_mult = float(np.clip(self.step_mult * change, s.min_step_mult, s.max_step_mult))
        return step_mult, {"previous": previous, "predicted": predicted, "actual": actual,
                           "multiplier_change": change}

    # ---- the dual search on η -------------------------------------------------------------------

    def _dual_search(self, evaluate: Callable[[float, float | None],
                                              tuple[LinearGaussianController | None, float, float | None, float]],
                     target: float) -> tuple[LinearGaussianController, float, float, bool, bool, int]:
        """Find η with |KL(η) − ε| ≤ tol·ε (KL falls as η grows), or the smallest admissible η if KL < ε
        there. ``evaluate(η, limit)`` is :meth:`_solve` then KL, with KL = ∞ and no controller where
        Q_uu is not PD below ``limit``.

        Q_uu,t grows with η (the cost c + η·(−log q̄) grows with η, so does each value function), so
        the PD η form an interval (η*, ∞), and KL → ∞ as η falls to η* (Σ = Q_uu⁻¹ diverges). A non-PD
        η is therefore a lower end of the bracket with KL = ∞: the search bisects between the last
        failing η and the first PD one, then goes on until KL ≈ ε (cbfinn/gps's
        ``traj_opt_lqr_python`` also goes on bisecting after raising η, with min_eta as its lower end).
        ``converged`` only when |KL − ε| ≤ tol·ε, or KL < ε at min_eta or at η* found to the bracket's
        closing tolerance.

        Returns (controller, η, KL, converged, η raised for PD, iterations). The returned controller
        always satisfies KL ≤ ε(1 + tol): failing that, η is raised ×10 until it does (q → q̄ as η → ∞).
        """
        s = self.settings
        tol = s.kl_tolerance
        lo, hi = s.min_eta, s.max_eta
        kl_lo = kl_hi = None  # KL at the bracket ends once evaluated; kl_lo = ∞: Q_uu is not PD at lo
        eta = float(np.clip(self.eta, lo, hi))
        tried: list[tuple[float, float, LinearGaussianController]] = []
        any_raised, converged, iterations = False, False, 0
        for iterations in range(1, s.max_dual_iterations + 1):
            new, eta, failed, kl = evaluate(eta, hi if kl_hi is not None else None)
            if failed is not None:
                any_raised = True
                if failed >= lo:
                    lo, kl_lo = failed, math.inf
            if new is not None:
                tried.append((eta, kl, new))
                if abs(kl - target) <= tol * target:
                    converged = True
                    break
                if kl < target:  # too conservative: lower η
                    if eta <= lo * (1.0 + _ETA_RTOL) and (kl_lo is None or math.isinf(kl_lo)):
                        converged = True  # the constraint is inactive at the smallest admissible η
                        break
                    hi, kl_hi = eta, kl
                else:  # too far from q̄: raise η
                    lo, kl_lo = eta, kl
            if hi <= lo * (1.0 + _ETA_RTOL):
                break
            eta = _next_eta(lo, hi, kl_lo, kl_hi, target)
        eta, kl, best = tried[-1]
        if not converged:
            feasible = [r for r in tried if r[1] <= target * (1.0 + tol)]
            if feasible:  # the closest to ε from below, or within tol above
                eta, kl, best = max(feasible, key=lambda r: r[1])
            else:
                eta = max(r[0] for r in tried)
                while kl > target * (1.0 + tol) and eta < s.max_eta:
                    found, eta, failed, kl = evaluate(min(10.0 * eta, s.max_eta), None)
                    assert found is not None  # without a limit, _solve returns a controller or raises
                    best = found
                    any_raised |= failed is not None
                    iterations += 1
        return best, eta, kl, converged, any_raised, iterations

    # ---- the update -----------------------------------------------------------------------------

    def update(self, controller: LinearGaussianController, dynamics: LinearDynamics,
               x0_mean: np.ndarray, x0_cov: np.ndarray, expansion: CostExpansion,
               step_expansion: CostExpansion | None = None,
               reference: LinearGaussianController | None = None) -> UpdateResult:
        """One KL-constrained update of ``controller`` under the expanded cost (Appendix A):
        ε = kl_step · step_mult · T (step_mult adapted first), then the dual search on η.

        ``reference``: q̄ of the KL constraint; None: ``controller`` itself. Mirror-descent GPS
        (Montgomery & Levine 2016) passes the global policy's linearisation π̄_θ here, so the step is
        KL(q ‖ π̄_θ) ≤ ε (cbfinn/gps ``algorithm_mdgps``, C-step).

        ``step_expansion``: when the cost changes between updates (IOC, Algorithm 1 line 5), the
        expansion about the same samples of the cost the *previous* update was planned under. The
        previous step's actual improvement is measured under it, as cbfinn/gps does in IOC mode;
        measured under the new cost, a good step can look like a loss, and ε collapses to its
        floor. None: ``expansion``.
        """
        x0_mean = np.asarray(x0_mean, dtype=np.float64)
        x0_cov = np.asarray(x0_cov, dtype=np.float64)
        check_inputs(controller, dynamics, x0_mean, x0_cov, expansion)
        cost = LQRCost.from_expansion(expansion)
        if step_expansion is None:
            step_cost = cost
        else:
            check_inputs(controller, dynamics, x0_mean, x0_cov, step_expansion)
            step_cost = LQRCost.from_expansion(step_expansion)
        step_mult, improvement = self._adapted_step_mult(controller, dynamics, x0_mean, x0_cov, step_cost)
        target = self.settings.kl_step * step_mult * controller.horizon
        q_bar = controller if reference is None else reference
        if q_bar.K.shape != controller.K.shape:
            raise UserError(f"trajectory update: reference: K shape {q_bar.K.shape} does not match the "
                            f"controller's {controller.K.shape}")
        Pzz, pz = kl_cost_terms(q_bar)

        def evaluate(eta: float, limit: float | None
                     ) -> tuple[LinearGaussianController | None, float, float | None, float]:
            new, eta_used, failed = self._solve(eta, cost, Pzz, pz, dynamics, controller.dX, limit)
            if new is None:
                return None, eta_used, failed, math.inf
            mu, sigma = forward(new, dynamics, x0_mean, x0_cov)
            return new, eta_used, failed, float(kl_divergence(new, q_bar, mu, sigma).sum())

        best, eta, kl, converged, raised, iterations = self._dual_search(evaluate, target)
        # commit the step state only once the update succeeded
        self.eta, self.step_mult = eta, step_mult
        self._prev = (controller, dynamics, x0_mean.copy(), x0_cov.copy(), cost)
        predicted = expected_cost(best, dynamics, x0_mean, x0_cov, cost)
        return UpdateResult(best, eta, kl, target, self.settings.kl_tolerance, predicted, converged, raised,
                            iterations, step_mult, improvement)

    # ---- state ----------------------------------------------------------------------------------

    def state_arrays(self) -> dict[str, np.ndarray]:
        """The last update's controller, dynamics, x0 distribution and planned cost (for the step adaptation)."""
        if self._prev is None:
            return {}
        ctrl, dyn, m, S, cost = self._prev
        out = {"prev." + key: val for key, val in ctrl.to_arrays().items()}
        out.update(dyn.to_arrays("prev.dynamics."))
        out["prev.x0_mean"], out["prev.x0_cov"] = m.copy(), S.copy()
        out |= {f"prev.cost.{name}": getattr(cost, name).copy() for name in ("Czz", "cz", "c0")}
        return out

    def state_json(self) -> dict[str, Any]:
        return {"settings": config.to_dict(self.settings), "eta": self.eta, "step_mult": self.step_mult}

    @classmethod
    def restore(cls, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> "TrajectoryOptimizer":
        """Inverse of :meth:`state_arrays` / :meth:`state_json` (exact)."""
        try:
            opt = cls(config.build(TrajOptSettings, meta["settings"], "trajectory optimiser state: settings"))
            opt.eta, opt.step_mult = float(meta["eta"]), float(meta["step_mult"])
        except (KeyError, TypeError) as e:
            raise UserError(f"trajectory optimiser state: settings/eta/step_mult: invalid ({e})") from None
        if "prev.K" in arrays:
            ctrl = LinearGaussianController.from_arrays({n: arrays["prev." + n] for n in ("K", "k", "cov")})
            dyn = LinearDynamics.from_arrays(arrays, "prev.dynamics.")
            try:
                cost = LQRCost(*(np.asarray(arrays[f"prev.cost.{n}"], dtype=np.float64)
                                       for n in ("Czz", "cz", "c0")))
            except KeyError:
                raise UserError("trajectory optimiser state: prev.cost: missing (a checkpoint of an older "
                                "version; start a fresh run)") from None
            opt._prev = (ctrl, dyn, np.asarray(arrays["prev.x0_mean"], dtype=np.float64),
                         np.asarray(arrays["prev.x0_cov"], dtype=np.float64), cost)
        return opt
