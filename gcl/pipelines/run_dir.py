"""The run directory of a ``train`` stage: the one module that writes it and reads it back.

- ``run.json``: task, resolved settings (nested as the TOML tables), conditions, split, state
  layout and sample counts;
- ``controllers.safetensors``: the final and initial q per condition (``final/<c>/K`` …);
- ``costs/<c>.safetensors`` + ``costs/<c>.json``: the learned cost each condition's controller was
  optimised under (the same shared cost on training conditions), weights and ``Cost.spec``;
- ``features/``: a copy of the encoder when the run used vision;
- ``history.json``: one record per iteration;
- ``tensorboard/``: TensorBoard event files and ``scalars.json``, one point per iteration
  (:mod:`gcl.pipelines.train_log`);
- ``global_policy.safetensors`` + ``global_policy.json``: the global policy π_θ (with
  ``train.global_policy``; :func:`load_robot_policy` loads it as ``act(t, x, frame)``);
- ``task/``: for a task built from the demos, ``task.json`` (env, state map, horizon, conditions)
  and ``models/`` (the demos' model XMLs), so evaluation rebuilds it without the dataset.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gcl import config, files
from gcl.algorithms.behaviour_cloning import BehaviourCloning
from gcl.algorithms.demos import DemoSet
from gcl.algorithms.gcl_loop import GuidedCostLearning
from gcl.algorithms.robot_policy import RobotPolicy
from gcl.algorithms.rollouts import METRICS, LiveFeatures
from gcl.algorithms.settings import TrainSettings
from gcl.arrays import prefixed, unprefixed
from gcl.envs import Task, get_task
from gcl.envs.robosuite_dataset import DatasetTaskSpec, RobosuiteDatasetTask
from gcl.errors import UserError
from gcl.pipelines.config import MOVED
from gcl.pipelines.demos import copy_encoder, load_live_features
from gcl.policy import LinearGaussianController

POLICY_WEIGHTS = "global_policy.safetensors"
POLICY_JSON = "global_policy.json"


def save_global_policy(work_dir: Path, policy: Any, task: Task, vision: bool) -> None:
    """π_θ into ``work_dir`` (weights and scaling, no optimiser state) with a JSON description."""
    arrays = {k: v for k, v in policy.state_arrays().items() if not k.startswith("adam")}
    files.write_arrays(Path(work_dir) / POLICY_WEIGHTS, arrays)
    files.write_json(Path(work_dir) / POLICY_JSON, {
        **policy.state_json(), "task": task.name, "state_names": list(task.state_names),
        "action_names": list(task.action_names), "vision": bool(vision),
        "input": "z_t = [x_t, f_t, f'_t] (task state, then feature points and velocities with vision)"
                 + (" and t/T" if policy.settings.time_input else ""),
        "action_low": [float(v) for v in task.action_low], "action_high": [float(v) for v in task.action_high],
    })


def load_global_policy(run_dir: Path) -> Any | None:
    """π_θ of a run directory (:class:`gcl.policy.global_policy.GlobalPolicy`), None if it has none."""
    run_dir = Path(run_dir)
    if not (run_dir / POLICY_JSON).is_file():
        return None
    from gcl.policy.global_policy import GlobalPolicy

    return GlobalPolicy.restore(files.read_arrays(run_dir / POLICY_WEIGHTS), files.read_json(run_dir / POLICY_JSON))
RUN_JSON = "run.json"
HISTORY_JSON = "history.json"
LOG_DIR = "tensorboard"  # TensorBoard event files, and the points in LOG_SCALARS (gcl.pipelines.train_log)
LOG_SCALARS = "scalars.json"
CONTROLLERS = "controllers.safetensors"
FEATURES_DIR = "features"
COSTS_DIR = "costs"
TASK_DIR = "task"  # a task built from the demos: task.json (its spec) and models/ (the demos' model XMLs)
TASK_JSON = "task.json"


def save_cost(directory: Path, name: str, cost: Any) -> None:
    """A learned cost: weights in ``name.safetensors``, architecture (``Cost.spec``) in ``name.json``."""
    from gcl.ioc import cost_state_arrays

    files.write_arrays(Path(directory) / f"{name}.safetensors",
                       {k: v.numpy() for k, v in cost_state_arrays(cost).items()})
    files.write_json(Path(directory) / f"{name}.json", cost.spec())


def load_cost(directory: Path, name: str) -> Any:
    """Inverse of :func:`save_cost`."""
    import torch

    from gcl.ioc import restore_cost

    arrays = files.read_arrays(Path(directory) / f"{name}.safetensors")
    return restore_cost({k: torch.from_numpy(np.array(v)) for k, v in arrays.items()},
                        files.read_json(Path(directory) / f"{name}.json"))


def write_history(work_dir: Path, history: list[dict[str, Any]]) -> None:
    files.write_json(Path(work_dir) / HISTORY_JSON, history)


def _write_inputs(work_dir: Path, task: Task, features: Path | None) -> bool:
    """The encoder copy and, for a task built from the demos, its spec; whether it is one."""
    if features is not None:
        dest = work_dir / FEATURES_DIR
        if dest.exists():
            shutil.rmtree(dest)
        copy_encoder(Path(features), dest)
    dataset_task = isinstance(task, RobosuiteDatasetTask)
    if dataset_task:
        files.write_json(work_dir / TASK_DIR / TASK_JSON, task.describe())
    return dataset_task


def write_bc_run(work_dir: Path, bc: BehaviourCloning, features: Path | None) -> dict[str, Any]:
    """A behaviour-cloning run: the policy as the global policy files, run.json, history.json."""
    settings, task, demos, policy, history = bc.settings, bc.task, bc.demos, bc.global_policy, bc.history
    dataset_task = _write_inputs(work_dir, task, features)
    conditions = sorted(set(demos.conditions))
    run = {
        "task": task.name, "method": "bc", "dataset_task": f"{TASK_DIR}/{TASK_JSON}" if dataset_task else None,
        "settings": config.to_dict(settings), "conditions": conditions, "split": "train",
        "state_names": list(task.state_names), "action_names": list(task.action_names),
        "dZ": demos.dZ, "dU": demos.dU, "vision": features is not None, "demos": str(demos.root),
        "num_demos": int(demos.Z.shape[0]), "samples_used": 0, "iterations": len(history),
        "optimisation_samples": 0,
    }
    save_global_policy(work_dir, policy, task, features is not None)
    files.write_json(work_dir / RUN_JSON, run)
    write_history(work_dir, [r.to_json() for r in history])
    return {"task": task.name, "method": "bc", "iterations": len(history), "samples_used": 0,
            "conditions": conditions, "bc_loss": history[-1].bc_loss if history else None}


def write_run(work_dir: Path, alg: GuidedCostLearning, demos: DemoSet, features: Path | None) -> dict[str, Any]:
    """Write the finished run of ``alg`` into ``work_dir``; returns the stage summary."""
    work_dir, settings, task = Path(work_dir), alg.settings, alg.task
    arrays: dict[str, np.ndarray] = {}
    for pol in alg.condition_controllers:
        arrays |= prefixed(f"final/{pol.condition.index}", pol.controller.to_arrays())
        arrays |= prefixed(f"initial/{pol.condition.index}", pol.initial.to_arrays())
    files.write_arrays(work_dir / CONTROLLERS, arrays)
    (work_dir / COSTS_DIR).mkdir(exist_ok=True)
    for i, pol in enumerate(alg.condition_controllers):
        save_cost(work_dir / COSTS_DIR, str(pol.condition.index), alg.learner_of(i)[0].cost)
    dataset_task = _write_inputs(work_dir, task, features)
    run = {
        "task": task.name, "dataset_task": f"{TASK_DIR}/{TASK_JSON}" if dataset_task else None,
        "settings": config.to_dict(settings),
        "conditions": [c.index for c in alg.conditions], "split": settings.split,
        "guide_conditions": [pol.condition.index for pol in alg.guide_controllers],
        "state_names": list(task.state_names), "action_names": list(task.action_names),
        "dZ": demos.dZ, "dU": demos.dU, "vision": features is not None, "demos": str(demos.root),
        "num_demos": int(demos.Z.shape[0]), "samples_used": alg.samples_used, "iterations": alg.iteration,
        # the baselines' controller was optimised with as many extra samples, which IOC never saw
        "optimisation_samples": alg.samples_used if settings.ioc.fixed_sampler else 0,
    }
    files.write_json(work_dir / RUN_JSON, run)
    if alg.global_policy is not None:
            save_global_policy(work_dir, alg.global_policy, task, features is not None)
    write_history(work_dir, [r.to_json() for r in alg.history])
    last = alg.history[-1].means if alg.history else {}
    return {"task": task.name, "method": settings.ioc.method, "iterations": alg.iteration,
            "samples_used": alg.samples_used, "conditions": run["conditions"],
            **{k: last.get(k) for k in METRICS if k in last}}


@dataclass
class TrainedRun:
    """A run directory, loaded: what evaluation needs."""

    path: Path
    meta: dict[str, Any]
    settings: TrainSettings
    task: Task
    features: LiveFeatures | None
    costs: dict[int, Any]
    final: dict[int, LinearGaussianController]
    initial: dict[int, LinearGaussianController]
    history: list[dict[str, Any]]
    global_policy: Any = None  # gcl.policy.global_policy.GlobalPolicy, when the run trained one
    log_points: list[dict[str, Any]] = None  # tensorboard/scalars.json: {step, wall_time, scalars}, [] without

    def __post_init__(self) -> None:
        self.log_points = self.log_points or []

    @property
    def split(self) -> str:
        return self.settings.split

    @property
    def method(self) -> str:
        """gcl, relent, piirl, or bc (behaviour cloning)."""
        return self.settings.ioc.method

    @property
    def trained(self) -> list[int]:
        """The condition indices the run trained on (a BC run: those its demos were recorded on)."""
        return [int(c) for c in self.meta["conditions"]]


def load_run(run_dir: Path) -> TrainedRun:
    """Read a run directory written by :func:`write_run`; a missing or bad field is one line."""
    run_dir = Path(run_dir)
    path = run_dir / RUN_JSON
    if not path.is_file():
        raise UserError(f"{path}: not found (not a train output folder)")
    meta = files.read_json(path)
    try:
        settings = config.build(TrainSettings, meta["settings"], "train", MOVED)
        if meta.get("dataset_task"):
            spec = DatasetTaskSpec.from_json(files.read_json(run_dir / meta["dataset_task"]))
            task: Task = RobosuiteDatasetTask(spec, run_dir / TASK_DIR)
        else:
            task = get_task(meta["task"])
        trained = [int(c) for c in meta["conditions"]]
    except UserError as exc:
        raise UserError(f"{path}: {exc}") from None
    except (KeyError, TypeError, ValueError) as exc:
        raise UserError(f"{path}: {exc}: missing or invalid") from None
    features = load_live_features(run_dir / FEATURES_DIR, task) if meta.get("vision") else None
    if not settings.ioc.kind.learns_cost:  # behaviour cloning: the cloned π_θ only
        return TrainedRun(run_dir, meta, settings, task, features, {}, {}, {},
                          files.read_json(run_dir / HISTORY_JSON), load_global_policy(run_dir), _log_points(run_dir))
    arrays = files.read_arrays(run_dir / CONTROLLERS)
    final = {c: LinearGaussianController.from_arrays(unprefixed(f"final/{c}", arrays)) for c in trained}
    initial = {c: LinearGaussianController.from_arrays(unprefixed(f"initial/{c}", arrays)) for c in trained}
    history = files.read_json(run_dir / HISTORY_JSON)
    costs = {c: load_cost(run_dir / COSTS_DIR, str(c)) for c in trained}
    return TrainedRun(run_dir, meta, settings, task, features, costs, final, initial, history,
                      load_global_policy(run_dir), _log_points(run_dir))


def _log_points(run_dir: Path) -> list[dict[str, Any]]:
    """The run's logged points (none for a run written before the logs or with none)."""
    path = run_dir / LOG_DIR / LOG_SCALARS
    points = files.read_json(path) if path.is_file() else []
    if not isinstance(points, list) or not all(isinstance(p, dict) and "scalars" in p for p in points):
        raise UserError(f"{path}: expected a list of {{step, wall_time, scalars}} points")
    return points


def load_robot_policy(run_dir: Path, task: Task | None = None, features: LiveFeatures | None = None) -> RobotPolicy:
    """The global policy of a ``train`` output folder as a :class:`RobotPolicy` (its task and, with
    vision, its encoder loaded from the run unless given)."""
    run_dir = Path(run_dir)
    policy = load_global_policy(run_dir)
    if policy is None:
        raise UserError(f"{run_dir / POLICY_JSON}: not found (train with --global-policy)")
    if task is None:
        run = load_run(run_dir)
        task, features = run.task, run.features
    return RobotPolicy(policy, task, features)
