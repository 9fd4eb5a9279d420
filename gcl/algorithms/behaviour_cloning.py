"""Behaviour cloning, the baseline a user tries first (``train --method bc``): the global policy's
network family (:mod:`gcl.policy.global_policy`) regressed on the demonstrations' actions at their
states (the task state and, with vision, the feature points and velocities), with no cost, no
rollouts and no samples. It gets as many Adam steps as the global policy gets over a GCL run of the
same settings (``iterations`` × ``gps.steps``), and eval scores it as variant ``global``.

The object knows no files: :mod:`gcl.pipelines.trainer` calls :meth:`BehaviourCloning.iterate` and
writes the run.
"""

from __future__ import annotations

import torch

from gcl.algorithms.demos import DemoSet
from gcl.algorithms.records import CloningRecord
from gcl.algorithms.settings import TrainSettings
from gcl.envs import Task


class BehaviourCloning:
    """π_θ fitted to D_demo, one round of ``gps.steps`` Adam steps per :meth:`iterate`."""

    def __init__(self, task: Task, settings: TrainSettings, demos: DemoSet) -> None:
        from gcl.policy.global_policy import GlobalPolicy

        torch.manual_seed(settings.seed)
        self.task, self.settings, self.demos = task, settings, demos
        self.global_policy = GlobalPolicy(demos.dZ, demos.dU, int(demos.Z.shape[1]), settings.gps, seed=settings.seed,
                                          action_low=task.action_low, action_high=task.action_high)
        self.iteration = 0
        self.history: list[CloningRecord] = []

    def iterate(self) -> CloningRecord:
        """One round of regression on the demos' (z_t, u_t); returns (and keeps) the history record."""
        fit = self.global_policy.fit_actions(self.demos.Z, self.demos.U)
        self.iteration += 1
        record = CloningRecord(self.iteration, fit["loss"])
        self.history.append(record)
        return record
