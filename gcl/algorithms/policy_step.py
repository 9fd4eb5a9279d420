"""The policy side of Algorithm 1 per condition: q_0, and the update q_k → q_{k+1} (line 6).

q_0 is fitted to the condition's demos or random around z_0 (line 1). The update fits
time-varying linear dynamics to the new samples with the GMM prior, expands the current learned
cost c_θ about the samples, and takes one KL-constrained LQR step (Levine & Abbeel 2014; the
max-ent variant when ``max_ent``), adapting ε from predicted vs actual improvement.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from gcl.envs import Condition, Task
from gcl.console import log
from gcl.arrays import prefixed, unprefixed
from gcl.algorithms.rollouts import LiveFeatures, Samples, initial_state, nearest_condition
from gcl.policy import (CostExpansion, DynamicsPrior, DynamicsPriorSettings, InitSettings, LinearGaussianController,
                        LQRCost, NoPositiveDefiniteStep, TrajectoryOptimizer, TrajOptSettings, expected_cost,
                        fit_dynamics, init_demo_controller, init_random_controller, initial_state_distribution)


@dataclass
class LocalController:
    """Per-condition policy state: q_0, the current q_k, the ε/η step state and the dynamics prior."""

    condition: Condition
    initial: LinearGaussianController
    controller: LinearGaussianController
    optimizer: TrajectoryOptimizer
    prior: DynamicsPrior

    def state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Arrays (safetensors) and JSON that restore this state exactly."""
        arrays = (prefixed("initial", self.initial.to_arrays())
                  | prefixed("controller", self.controller.to_arrays())
                  | prefixed("optimizer", self.optimizer.state_arrays())
                  | prefixed("prior", self.prior.state_arrays()))
        meta = {"condition": self.condition.index, "optimizer": self.optimizer.state_json(),
                "prior": self.prior.state_json()}
        return arrays, meta

    @classmethod
    def restore(cls, condition: Condition, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> "LocalController":
        """Inverse of :meth:`state`."""
        return cls(condition=condition,
                   initial=LinearGaussianController.from_arrays(unprefixed("initial", arrays)),
                   controller=LinearGaussianController.from_arrays(unprefixed("controller", arrays)),
                   optimizer=TrajectoryOptimizer.restore(unprefixed("optimizer", arrays), meta["optimizer"]),
                   prior=DynamicsPrior.restore(unprefixed("prior", arrays), meta["prior"]))


def exploration_variance(task: Task, init: InitSettings) -> np.ndarray:
    """Per-action variance of q_0: ``init.variance`` × (half the action range)², so it means the same on
    every task."""
    half_range = 0.5 * (np.asarray(task.action_high, dtype=np.float64) - np.asarray(task.action_low, dtype=np.float64))
    return float(init.variance) * half_range**2


def random_initial_controller(task: Task, condition: Condition, init: InitSettings,
                              features: LiveFeatures | None) -> LinearGaussianController:
    """Random exploration around z_0 (Algorithm 1, line 1; §6.1 "random")."""
    z0 = initial_state(task, condition, features)
    return init_random_controller(z0, task.dU, task.horizon, variance=exploration_variance(task, init))


def nearest_demo_condition(task: Task, condition: Condition, demos: Any, features: LiveFeatures | None) -> int:
    """The training condition whose demos start nearest to ``condition``'s z_0 (itself when it has demos)."""
    if condition.split == "train" and condition.index in demos.conditions:
        return condition.index
    starts = {c: demos.of_condition(c)[0][:, 0].mean(axis=0) for c in sorted(set(demos.conditions))}
    return nearest_condition(initial_state(task, condition, features), starts)


def initial_controller(task: Task, condition: Condition, init: InitSettings, demos: Any,
                       features: LiveFeatures | None) -> LinearGaussianController:
    """q_0 of a condition (Algorithm 1, line 1): fitted to the demos of that condition (of the
    nearest training condition for a test condition; §6.1 "demo"), or random around z_0."""
    if init.source == "demo":
        Z, U = demos.of_condition(nearest_demo_condition(task, condition, demos, features))
        return init_demo_controller(Z, U, variance=exploration_variance(task, init), ridge=float(init.ridge))
    return random_initial_controller(task, condition, init, features)


def new_local_controller(condition: Condition, initial: LinearGaussianController, traj_opt: TrajOptSettings,
                         dynamics_prior: DynamicsPriorSettings, seed: int) -> LocalController:
    """Fresh per-condition state starting at q_0 = ``initial``."""
    return LocalController(condition=condition, initial=initial, controller=initial,
                           optimizer=TrajectoryOptimizer(traj_opt), prior=DynamicsPrior(dynamics_prior, seed=seed))


def update_controller(policy: LocalController, cost: Any, samples: Samples,
                      step_expansion: CostExpansion | None = None,
                      reference: LinearGaussianController | None = None) -> dict[str, float]:
    """q_k → q_{k+1} under ``cost`` using dynamics fitted to ``samples`` (Algorithm 1, line 6).

    ``step_expansion``: the cost q_k was optimised under, expanded about ``samples`` (taken before
    the IOC update of line 5), to judge q_k's step for the ε adaptation; None: ``cost``.
    ``reference``: the KL constraint's q̄ (MDGPS: the global policy linearised about ``samples``);
    None: q_k. Where no η gives a positive-definite step toward ``reference`` (a steep π̄_θ), the step
    is bounded toward q_k instead; where none toward q_k either, q_k is kept for this iteration.
    ``kl_bound`` in the result says which: "global", "previous" or "none".
    """
    policy.prior.update(samples.Z, samples.U)
    dynamics = fit_dynamics(samples.Z, samples.U, policy.prior)
    x0_mean, x0_cov = initial_state_distribution(samples.Z)
    expansion = cost.expand(samples.Z, samples.U)
    bounds = ([(reference, "global")] if reference is not None else []) + [(None, "previous")]
    result, bound = None, "none"
    for q_bar, name in bounds:
        try:
            result = policy.optimizer.update(policy.controller, dynamics, x0_mean, x0_cov, expansion, step_expansion,
                                             reference=q_bar)
        except NoPositiveDefiniteStep:
            continue
        bound = name
        break
    if result is None:
        # the optimiser commits nothing on failure: its η and step multiplier stay those of its last step
        predicted = expected_cost(policy.controller, dynamics, x0_mean, x0_cov, LQRCost.from_expansion(expansion))
        log(f"trajectory update: condition {policy.condition.name}: no positive-definite step for any η; "
            f"its controller is kept for this iteration")
        return {"kl": 0.0, "kl_target": 0.0, "eta": float(policy.optimizer.eta),
                "step_mult": float(policy.optimizer.step_mult), "predicted_cost": float(predicted), "kl_bound": bound}
    policy.controller = result.controller
    return {"kl": float(result.kl), "kl_target": float(result.kl_target), "eta": float(result.eta),
            "step_mult": float(result.step_mult), "predicted_cost": float(result.predicted_cost), "kl_bound": bound}
