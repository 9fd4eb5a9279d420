"""The records a learning loop keeps per iteration (its history), and their JSON form.

The loops hand these to their callbacks; :mod:`gcl.pipelines.run_dir` writes them as
``history.json`` with :meth:`IterationRecord.to_json`, and a checkpoint's history comes back with
:func:`record_from_json`, so a resumed run continues the same list.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

FINAL = "final"  # the controller label of the record that scores the final controllers q_I


@dataclass
class IterationRecord:
    """One iteration of Algorithm 1: the scores of q_k's M samples per condition (the controller
    before this iteration's update, trained on ``controller_samples`` samples) and the losses; or,
    with ``controller == "final"``, the final controllers' fresh evaluation rollouts."""

    iteration: int
    samples: int  # samples drawn by the run's controllers once this iteration is done
    controller: str  # "q_k", or FINAL
    controller_samples: int
    conditions: list[dict[str, Any]]  # per IOC condition: its scores, its policy step, its IOC terms
    means: dict[str, float] = field(default_factory=dict)  # the conditions' mean of each metric (and kl)
    ioc_loss: float | None = None  # mean over the IOC problems of the last Algorithm 2 step's loss
    global_loss: float | None = None  # MDGPS: the S-step's loss
    guide_conditions: list[dict[str, Any]] | None = None  # MDGPS guide conditions: scores and step only
    evaluation_rollouts: int | None = None  # FINAL only: rollouts drawn to score q_I

    def to_json(self) -> dict[str, Any]:
        """The history.json entry: the fixed fields, the metric means flat beside them."""
        out: dict[str, Any] = {"iteration": self.iteration, "samples": self.samples, "controller": self.controller,
                               "controller_samples": self.controller_samples}
        if self.evaluation_rollouts is not None:
            out["evaluation_rollouts"] = self.evaluation_rollouts
        out["conditions"] = self.conditions
        if self.guide_conditions:
            out["guide_conditions"] = self.guide_conditions
        if self.global_loss is not None:
            out["global_loss"] = self.global_loss
        out |= self.means
        if self.ioc_loss is not None:
            out["ioc_loss"] = self.ioc_loss
        return out


@dataclass
class CloningRecord:
    """One round of behaviour cloning: the regression loss on the demos (no samples)."""

    iteration: int
    bc_loss: float
    samples: int = 0

    def to_json(self) -> dict[str, Any]:
        return {"iteration": self.iteration, "samples": self.samples, "bc_loss": self.bc_loss}


_FIELDS = ("iteration", "samples", "controller", "controller_samples", "conditions", "ioc_loss", "global_loss",
           "guide_conditions", "evaluation_rollouts")


def record_from_json(d: dict[str, Any]) -> IterationRecord | CloningRecord:
    """Inverse of ``to_json``."""
    if "bc_loss" in d:
        return CloningRecord(int(d["iteration"]), d["bc_loss"], int(d.get("samples", 0)))
    return IterationRecord(**{k: d[k] for k in _FIELDS if k in d},
                           means={k: v for k, v in d.items() if k not in _FIELDS})
