"""Settings of the global policy and its S-step (:mod:`gcl.policy.global_policy`), free of torch so
that ``--help`` and the settings machinery never import it."""

from __future__ import annotations

from dataclasses import dataclass

from gcl.config import check, setting


@dataclass(frozen=True)
class GlobalPolicySettings:
    """The global policy network and its S-step (``[train.gps]``; after cbfinn/gps POLICY_OPT)."""

    hidden: tuple[int, ...] = setting((64, 64), low=1, metavar="H,...",
                                      help="hidden layer widths of the MLP mean μ_θ (tanh units); none: linear")
    time_input: bool = setting(True, help="give the policy the phase t/T besides o_t: the controllers it "
                               "imitates are time-varying (finite horizon)")
    steps: int = setting(100, low=1, high=1_000_000, help="Adam steps of one S-step (π_θ warm-starts from the last one)")
    batch_size: int = setting(128, low=1, high=1_000_000, help="(state, time) pairs per Adam step")
    learning_rate: float = setting(3e-3, above=0, help="Adam learning rate of the S-step")
    weight_decay: float = setting(1e-5, low=0, help="L2 weight decay of the S-step")
    conditions: int = setting(0, low=0, high=10_000, help="guide conditions: the C- and S-steps also run on the "
                              "first N draws of the task's training-condition stream past the demo conditions "
                              "(no demos there: q_0 is the nearest demo condition's, the cost the one learned on "
                              "the demo conditions), so π_θ sees more of the start distribution than the demos "
                              "cover (train split only; 0: the demo conditions alone)")
    demo_weight: float = setting(0.0, low=0, help="weight λ of the demos' own (state, action) pairs in the S-step, "
                                 "each weighted λ times the samples' mean precision (0: MDGPS alone); keeps π_θ on "
                                 "what the expert did where the learned cost pulls the controllers off it")

    def __post_init__(self) -> None:
        check(self)
