"""gcl.ioc: guided cost learning's cost learner (paper §4.1, §4.3, §5; Algorithm 2) and the RelEnt-IRL
and PI-IRL baselines (§6.1) as settings of the same objective. Pure math on arrays/tensors."""

from gcl.ioc.costs import (AffineCost, Cost, Derivatives, NeuralCost, QuadraticCost, build_cost,
                           cost_state_arrays, restore_cost)
from gcl.ioc.demo_density import fit_demo_density
from gcl.ioc.errors import UnboundedObjectiveError
from gcl.ioc.learner import CostLearner
from gcl.ioc.normaliser import InputNormaliser
from gcl.ioc.objective import ObjectiveTerms, ioc_objective, log_fusion_weights
from gcl.ioc.regularisers import g_lcr, g_mono
from gcl.ioc.settings import COST_KINDS, METHODS, IOCSettings

__all__ = ["AffineCost", "COST_KINDS", "Cost", "CostLearner", "Derivatives", "IOCSettings", "InputNormaliser",
           "METHODS", "NeuralCost", "ObjectiveTerms", "QuadraticCost", "UnboundedObjectiveError", "build_cost",
           "cost_state_arrays", "fit_demo_density", "g_lcr", "g_mono", "ioc_objective", "log_fusion_weights",
           "restore_cost"]
