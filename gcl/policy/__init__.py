"""gcl.policy: linear-Gaussian controllers under fitted local dynamics (paper §4.2 and Appendix A,
after Levine & Abbeel 2014), and the global policy of guided policy search (:mod:`gcl.policy.global_policy`,
torch, imported on its own so that this package stays numpy-only)."""

from gcl.policy.controller import InitSettings, LinearGaussianController, init_demo_controller, init_random_controller
from gcl.policy.dynamics import (DynamicsPrior, DynamicsPriorSettings, LinearDynamics, fit_dynamics,
                                 initial_state_distribution)
from gcl.policy.expansion import CostExpansion
from gcl.policy.gmm import GaussianMixture, fit_gmm
from gcl.policy.gps_settings import GlobalPolicySettings
from gcl.policy.lqr import LQRCost, forward, kl_divergence
from gcl.policy.optimizer import (NoPositiveDefiniteStep, TrajectoryOptimizer, TrajOptSettings, UpdateResult,
                                  expected_cost, step_multiplier_change)

__all__ = [
    "CostExpansion", "DynamicsPrior", "DynamicsPriorSettings", "GaussianMixture", "GlobalPolicySettings", "InitSettings", "LinearDynamics",
    "LinearGaussianController", "LQRCost", "NoPositiveDefiniteStep", "TrajOptSettings", "TrajectoryOptimizer", "UpdateResult",
    "expected_cost", "fit_dynamics", "fit_gmm", "forward", "init_demo_controller", "init_random_controller",
    "initial_state_distribution", "kl_divergence", "step_multiplier_change",
]
