"""gcl.ioc: guided cost learning's cost learner (paper §4.1, §4.3, §5; Algorithm 2) and the RelEnt-IRL
and PI-IRL baselines (§6.1) as settings of the same objective. Pure math on arrays/tensors.

Names load on first use (PEP 562), so importing :mod:`gcl.ioc.settings` does not import torch.
"""

from __future__ import annotations

from gcl.lazy import lazy_names

_WHERE = {
    **dict.fromkeys(("AffineCost", "Cost", "Derivatives", "NeuralCost", "QuadraticCost", "build_cost",
                     "cost_state_arrays", "restore_cost"), "gcl.ioc.costs"),
    "fit_demo_density": "gcl.ioc.demo_density",
    "UnboundedObjectiveError": "gcl.ioc.errors",
    "CostLearner": "gcl.ioc.learner",
    "InputNormaliser": "gcl.ioc.normaliser",
    **dict.fromkeys(("ObjectiveTerms", "ioc_objective", "log_fusion_weights"), "gcl.ioc.objective"),
    **dict.fromkeys(("g_lcr", "g_mono"), "gcl.ioc.regularisers"),
    **dict.fromkeys(("COST_KINDS", "METHODS", "IOCSettings"), "gcl.ioc.settings"),
}

__all__ = sorted(_WHERE)
__getattr__, __dir__ = lazy_names(__name__, _WHERE)
