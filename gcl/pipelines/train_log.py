"""Per-iteration logs of a ``train`` run: TensorBoard event files under ``RUN/tensorboard`` (and,
with ``log.wandb``, a Weights & Biases run under ``RUN/wandb``), one point per iteration.

The scalars, tagged as lerobot tags its logs (``train/<name>``):

- ``success_rate``, ``true_cost`` (``reward``, ``final_distance`` where the task has them): q_k's
  samples on the training conditions, as history.json has them;
- ``global_success_rate``, ``global_true_cost``: π_θ's mean, one rollout per training condition
  after the iteration (``log.global_rollouts``; no effect on learning: a mean rollout draws no noise);
- ``cost_demos``, ``cost_samples``: the learned cost Σ_t c_θ(x_t, u_t) of the demos and of the
  iteration's IOC samples (the gap MaxEnt IOC widens, paper Eq. 1), mean over the conditions;
- ``kl``, ``eta``, ``ess``, ``ioc_loss``, ``global_loss``, ``samples``; behaviour cloning ``bc_loss``;
- ``final/<metric>``: the final controllers' evaluation rollouts, at the last step.

The points are kept in ``RUN/tensorboard/scalars.json`` too. The logger runs before the
checkpoint of its iteration, so a resumed run keeps the points of the checkpointed iterations,
rewrites them into a fresh event file and goes on: every iteration has one point.
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from gcl import config, files
from gcl.algorithms.records import FINAL, CloningRecord, IterationRecord
from gcl.algorithms.robot_policy import RobotPolicy, sample_policy
from gcl.algorithms.rollouts import METRICS, score
from gcl.algorithms.settings import TrainSettings
from gcl.pipelines.run_dir import LOG_DIR
from gcl.pipelines.run_dir import LOG_SCALARS as SCALARS

WANDB_DIR = "wandb"


def _mean(values: list[float]) -> float | None:
    values = [float(v) for v in values if v is not None and np.isfinite(v)]
    return float(np.mean(values)) if values else None


def learned_costs(alg: Any) -> dict[str, float]:
    """Mean Σ_t c_θ of the demos and of the newest M IOC samples, over the training conditions."""
    M = alg.settings.samples_per_iter
    demos, samples = [], []
    for i in range(len(alg.condition_controllers)):
        learner, label = alg.learner_of(i)
        store = learner.stores[label]
        demos.append(float(learner.cost.evaluate(store.demo_X, store.demo_U).sum(axis=1).mean()))
        if store.num_samples:
            samples.append(float(learner.cost.evaluate(store.X[-M:], store.U[-M:]).sum(axis=1).mean()))
    out = {"cost_demos": _mean(demos), "cost_samples": _mean(samples)}
    return {k: v for k, v in out.items() if v is not None}


def global_scores(policy: Any, task: Any, conditions: list[Any], features: Any = None) -> dict[str, float]:
    """π_θ's mean, one rollout per condition: its mean success rate and true cost."""
    robot = RobotPolicy(policy, task, features)
    scores = [score(task, cond, sample_policy(task, cond, robot, 1)) for cond in conditions]
    out = {f"global_{k}": _mean([s[k] for s in scores]) for k in ("success_rate", "true_cost")}
    return {k: v for k, v in out.items() if v is not None}


def iteration_scalars(alg: Any, record: IterationRecord | CloningRecord, global_rollouts: bool,
                      features: Any = None) -> dict[str, float]:
    """The tagged scalars of one record (module docstring); ``features``: the run's live feature
    tracker (a vision run's π_θ acts on the tracked points)."""
    if isinstance(record, CloningRecord):
        out = {"train/bc_loss": record.bc_loss}
        if global_rollouts:
            conds = [alg.task.condition("train", c) for c in sorted(set(alg.demos.conditions))]
            out |= {f"train/{k}": v for k, v in global_scores(alg.global_policy, alg.task, conds, features).items()}
        return out
    if record.controller == FINAL:
        return {f"final/{k}": v for k, v in record.means.items() if k in METRICS}
    out: dict[str, Any] = {k: record.means.get(k) for k in (*METRICS, "kl")}
    out |= {"eta": _mean([c.get("eta") for c in record.conditions]),
            "ess": _mean([c.get("ess") for c in record.conditions]),
            "ioc_loss": record.ioc_loss, "global_loss": record.global_loss, "samples": record.samples}
    out |= learned_costs(alg)
    if global_rollouts and alg.global_policy is not None:
        out |= global_scores(alg.global_policy, alg.task, list(alg.conditions), features)
    return {f"train/{k}": float(v) for k, v in out.items() if v is not None and np.isfinite(v)}


class TrainLog:
    """The callback ``(algorithm, record)`` that logs each iteration; :meth:`close` at the end."""

    def __init__(self, work_dir: Path, settings: TrainSettings, done: int, features: Any = None) -> None:
        self.settings, self.work_dir, self.dir = settings, Path(work_dir), Path(work_dir) / LOG_DIR
        self.features = features  # gcl.algorithms.rollouts.LiveFeatures of a vision run
        kept = []
        if done and (self.dir / SCALARS).is_file():  # a resumed run: the checkpointed iterations' points
            kept = [p for p in files.read_json(self.dir / SCALARS) if p["step"] <= done and not p.get("final")]
        if self.dir.exists():
            shutil.rmtree(self.dir)
        self.dir.mkdir(parents=True)
        self.points: list[dict[str, Any]] = []
        self.writer = self.wandb = None
        if settings.log.tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(log_dir=str(self.dir))
        if settings.log.wandb:
            self.wandb = _wandb_run(Path(work_dir), settings)
        for point in kept:
            self._emit(point)

    def _emit(self, point: dict[str, Any]) -> None:
        self.points.append(point)
        files.write_json(self.dir / SCALARS, self.points)
        if self.writer is not None:
            for tag, value in point["scalars"].items():
                self.writer.add_scalar(tag, value, global_step=point["step"], walltime=point["wall_time"])
            self.writer.flush()
        if self.wandb is not None:
            self.wandb.log(point["scalars"], step=point["step"])  # wandb creates RUN/wandb itself

    def __call__(self, alg: Any, record: IterationRecord | CloningRecord) -> None:
        scalars = iteration_scalars(alg, record, self.settings.log.global_rollouts, self.features)
        final = isinstance(record, IterationRecord) and record.controller == FINAL
        self._emit({"step": int(record.iteration), "wall_time": time.time(), "scalars": scalars,
                    **({"final": True} if final else {})})

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
        if self.wandb is not None:
            self.wandb.finish()
            self.wandb = None
            # wandb links its latest run and its logs, some outside the run folder: an artifact holds files only
            for path in sorted((self.work_dir / WANDB_DIR).rglob("*")):
                if path.is_symlink():
                    path.unlink()


def _wandb_run(work_dir: Path, settings: TrainSettings) -> Any:
    """A wandb run in ``work_dir/wandb`` (offline unless ``log.wandb_mode`` is online), configured with
    the run's settings, as lerobot's WandBLogger starts one."""
    import wandb

    return wandb.init(project=settings.log.wandb_project, dir=str(work_dir), mode=settings.log.wandb_mode,
                      config=config.to_dict(settings), job_type="train", save_code=False,
                      name=f"{settings.task or 'dataset'}-{settings.ioc.method}-seed{settings.seed}")
