"""Settings of the cost learner: one objective, three methods (paper §4.1, §4.3, §6.1)."""

from __future__ import annotations

from dataclasses import dataclass

from gcl.config import check, setting

@dataclass(frozen=True)
class Method:
    """What one ``ioc.method`` is, as the learning loops and evaluation ask it."""

    name: str
    learns_cost: bool  # bc learns none: no cost, no rollouts, the cloned π_θ is the run's one policy
    fixed_sampler: bool  # IOC sees samples of the fixed q_0 only (§6.1 baselines), not of every q_k
    importance_weights: bool  # PI-IRL drops them (§4.3, Appendix B)
    help: str

    @property
    def batches_per_condition(self) -> int:
        """Sample batches per condition and iteration: q_k's, and for a baseline also the fixed q_0's."""
        return 2 if self.fixed_sampler else 1


# the method registry: every method the CLI, the trainer and evaluation know
METHODS: dict[str, Method] = {m.name: m for m in (
    Method("gcl", True, False, True, "guided cost learning: fusion importance weights over every sampler (§4.3)"),
    Method("relent", True, True, True, "relative entropy IRL: importance weights, one fixed sampler "
           "(Boularias et al. 2011; §6.1)"),
    Method("piirl", True, True, False, "path-integral IRL: no importance weights, one fixed sampler "
           "(Kalakrishnan et al. 2013; §6.1)"),
    Method("bc", False, False, False, "behaviour cloning of the demos: no cost, no rollouts"),
)}
COST_KINDS = ("nn", "affine", "quadratic")


@dataclass(frozen=True)
class IOCSettings:
    """Settings of :class:`gcl.ioc.CostLearner` and :func:`gcl.ioc.build_cost` (``[train.ioc]``).

    ``method``: ``gcl`` (fusion importance weights over every sampler, paper §4.3), ``relent``
    (importance weights, a single fixed sampler; Boularias et al. 2011) or ``piirl`` (no importance
    weights, a single fixed sampler; Kalakrishnan et al. 2013). All three run the same objective code.
    ``bc`` learns no cost: the run is behaviour cloning of the demos (:mod:`gcl.algorithms.behaviour_cloning`),
    the baseline the IOC methods are compared with.
    """

    method: str = setting("gcl", choices=tuple(METHODS),
                          help="gcl (paper §4.3), relent, piirl (§6.1) or bc (behaviour cloning, no cost)")
    learning_rate: float = setting(1e-2, above=0, help="Adam learning rate of the cost (Algorithm 2)")
    demo_batch_size: int = setting(5, low=0, help="|D̂_demo| per step (Algorithm 2, line 2); 0: all demos")
    sample_batch_size: int = setting(5, low=0, help="|D̂_samp| per step (Algorithm 2, line 3); 0: all samples")
    demos_in_background: bool = setting(True, help="append the demo batch to the samples (Algorithm 2, line 4)")
    lcr_weight: float = setting(0.1, low=0, help="weight of g_lcr, Eq. 5, on demos and samples")
    mono_weight: float = setting(1.0, low=0, help="weight of g_mono, Eq. 6, on demos")
    mono_margin: float = setting(1.0, help="g_mono = Σ max(0, c_t − c_{t−1} − margin)²: 1 lets the demo cost rise "
                                 "by up to 1 per step (Eq. 6), −1 demands a fall of 1 per step (cbfinn/gps)")
    start_relative: bool = setting(False, help="score a trajectory by Σ_t [c_θ(x_t) − c_θ(x_1)] + w_u‖u_t‖² in "
                                   "the IOC objective: the conditional max-ent likelihood's free offset of the start "
                                   "(the context: a target, a cube) removed, so demos recorded at other starts than "
                                   "the samples cannot be told apart by the start alone; no change for the policy step")
    demo_density_ridge: float = setting(0.1, low=0, help="demo density covariance += ridge·(mean action "
                                        "variance)·I (a tiny ridge lets the demo density dominate the weights)")
    normalise_inputs: bool = setting(True, help="fit the cost's input mean/std on the demos")
    std_floor: float = setting(1e-2, above=0, help="floor of the input normaliser's std")
    hidden: tuple[int, int] = setting((42, 42), low=1, help="sizes of the cost MLP's two ReLU hidden layers "
                                      "(Eq. 2; paper §6.1: 24–52)")
    features: int = setting(20, low=1, help="size of y_t, the cost's feature layer (Eq. 2; paper: 20 for 2D "
                            "navigation, 100 otherwise)")
    w_u: float = setting(1e-2, low=0, help="fixed torque weight w_u of Eq. 2")
    unbounded_threshold: float | None = setting(None, above=0, help="a loss below −threshold means the objective "
                                                "is unbounded (default: 20 nats per trajectory dimension)")

    def __post_init__(self) -> None:
        check(self)

    @property
    def kind(self) -> Method:
        """The registry entry of ``method``."""
        return METHODS[self.method]

    @property
    def importance_weights(self) -> bool:
        """PI-IRL drops the importance weights (paper §4.3, Appendix B)."""
        return self.kind.importance_weights

    @property
    def fixed_sampler(self) -> bool:
        """RelEnt and PI-IRL use one fixed sampling distribution (paper §6.1)."""
        return self.kind.fixed_sampler
