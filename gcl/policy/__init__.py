"""gcl.policy: linear-Gaussian controllers under fitted local dynamics (paper §4.2, Levine & Abbeel 2014)."""

from gcl.policy.controller import LinearGaussianController, init_demo_controller, init_random_controller
from gcl.policy.expansion import CostExpansion

__all__ = ["CostExpansion", "LinearGaussianController", "init_demo_controller", "init_random_controller"]
