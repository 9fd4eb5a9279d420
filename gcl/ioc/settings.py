"""Settings of the cost learner: one objective, three methods (paper §4.1, §4.3, §6.1)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

from gcl.errors import UserError

METHODS = ("gcl", "relent", "piirl")
COST_KINDS = ("nn", "affine", "quadratic")


@dataclass(frozen=True)
class IOCSettings:
    """Settings of :class:`gcl.ioc.CostLearner` and :func:`gcl.ioc.build_cost`.

    ``method``: ``gcl`` (fusion importance weights over every sampler, paper §4.3), ``relent``
    (importance weights, a single fixed sampler; Boularias et al. 2011) or ``piirl`` (no importance
    weights, a single fixed sampler; Kalakrishnan et al. 2013). All three run the same objective code.
    """

    method: str = "gcl"
    learning_rate: float = 1e-3
    demo_batch_size: int = 5          # |D̂_demo| (Algorithm 2, line 2); 0 or more than N: all demos
    sample_batch_size: int = 5        # |D̂_samp| (Algorithm 2, line 3); 0 or more than M: all samples
    demos_in_background: bool = True  # Algorithm 2, line 4
    lcr_weight: float = 0.1           # weight of g_lcr (Eq. 5), demos and samples
    mono_weight: float = 1.0          # weight of g_mono (Eq. 6), demos
    mono_margin: float = 1.0          # g_mono = Σ max(0, c_t − c_{t−1} − margin)²
    demo_density_ridge: float = 0.1   # demo density covariance += ridge·(mean action variance)·I
    normalise_inputs: bool = True     # fit x mean/std on the demos
    std_floor: float = 1e-2           # floor of the normaliser's std
    hidden: tuple[int, int] = (42, 42)  # two ReLU hidden layers (paper §6.1: 24–52 units)
    features: int = 20                # size of y_t (paper: 20 for 2D navigation, 100 otherwise)
    action_weight: float = 1e-2       # w_u of Eq. 2 (fixed)
    inputs: tuple[int, ...] | None = None  # state indices the cost sees (None: all; §6.2 "input to the cost")
    unbounded_threshold: float | None = None  # loss below −threshold ⇒ UnboundedObjectiveError;
    #                                          None: 20 nats per trajectory dimension, 20·T·(dX+dU)
    seed: int = 0
    progress: bool = True

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise UserError(f"ioc settings: method: must be one of {', '.join(METHODS)}, got {self.method!r}")
        if not self.learning_rate > 0:
            raise UserError(f"ioc settings: learning_rate: must be positive, got {self.learning_rate}")
        for name in ("demo_batch_size", "sample_batch_size"):
            if getattr(self, name) < 0:
                raise UserError(f"ioc settings: {name}: must be >= 0, got {getattr(self, name)}")
        for name in ("lcr_weight", "mono_weight", "demo_density_ridge", "action_weight"):
            if getattr(self, name) < 0:
                raise UserError(f"ioc settings: {name}: must be >= 0, got {getattr(self, name)}")
        if not self.std_floor > 0:
            raise UserError(f"ioc settings: std_floor: must be positive, got {self.std_floor}")
        if len(self.hidden) != 2 or min(self.hidden) < 1 or self.features < 1:
            raise UserError(f"ioc settings: hidden/features: need two positive hidden sizes and features >= 1, "
                            f"got {self.hidden}, {self.features}")
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))
        if self.inputs is not None:
            object.__setattr__(self, "inputs", tuple(int(i) for i in self.inputs))

    @property
    def importance_weights(self) -> bool:
        """PI-IRL drops the importance weights (paper §4.3, Appendix B)."""
        return self.method != "piirl"

    @property
    def fixed_sampler(self) -> bool:
        """RelEnt and PI-IRL use one fixed sampling distribution (paper §6.1)."""
        return self.method != "gcl"

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        if self.inputs is not None:
            d["inputs"] = list(self.inputs)
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "IOCSettings":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise UserError(f"ioc settings: {', '.join(unknown)}: unknown setting")
        d = dict(d)
        if "hidden" in d:
            d["hidden"] = tuple(d["hidden"])
        if d.get("inputs") is not None:
            d["inputs"] = tuple(d["inputs"])
        return cls(**d)
