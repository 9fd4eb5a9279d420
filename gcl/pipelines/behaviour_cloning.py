"""Behaviour cloning, the baseline a user tries first (``train --method bc``): the global policy's
network family (:mod:`gcl.policy.global_policy`) regressed on the demonstrations' actions at their
states (the task state and, with vision, the feature points and velocities), with no cost, no
rollouts and no samples. It gets as many Adam steps as the global policy gets over a GCL run of the
same settings (``iterations`` × ``gps.steps``), and eval scores it as variant ``policy``.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import torch
from tqdm import tqdm

from gcl.pipelines import run_dir
from gcl.pipelines.config import TrainSettings
from gcl.pipelines.demos import DemoSet


def train_bc(settings: TrainSettings, work_dir: Path, task: Any, demos: DemoSet, features: Path | None) -> dict:
    """Fit π_θ to the demos for ``settings.iterations`` rounds of ``settings.gps.steps`` Adam steps; write
    the run (global policy files, run.json with method ``bc``, history of the loss)."""
    from gcl.policy.global_policy import GlobalPolicy

    torch.manual_seed(settings.seed)
    policy = GlobalPolicy(demos.dZ, demos.dU, int(demos.Z.shape[1]), settings.gps, seed=settings.seed,
                          action_low=task.action_low, action_high=task.action_high)
    history: list[dict[str, Any]] = []
    bar = tqdm(total=settings.iterations, desc=f"train {task.name} bc", file=sys.stderr, unit="it", disable=None)
    try:
        for it in range(settings.iterations):
            fit = policy.fit_actions(demos.Z, demos.U)
            history.append({"iteration": it + 1, "samples": 0, "bc_loss": fit["loss"]})
            bar.update(1)
            bar.set_postfix(loss=f"{fit['loss']:.3g}")
    finally:
        bar.close()
    return run_dir.write_bc_run(Path(work_dir), settings, task, demos, policy, features, history)
