"""Guided cost learning, Algorithm 1 of Finn, Levine & Abbeel (ICML 2016), with checkpoint/resume.

Per condition a time-varying linear-Gaussian controller q_k(u_t|z_t) is initialised (fitted to
that condition's demos, or random around z_0). On the training conditions one cost c_θ is shared
by all of them (docs/contracts.md): the IOC objective sums, per condition c, the mean demo cost of
c plus log Z_c estimated from c's own samples and demos with c's own fusion weights, so the
members of each fusion distribution share p(x_1) and the dynamics, whose terms cancel in q(τ).
With ``split="test"`` (the protocol of paper Fig. 2: "4 runs of IOC on 4 different initial
conditions") each test condition runs its own IOC problem, with every demo and its own samples.
Each iteration:

1. sample M trajectories D_traj from q_k (line 3);
2. GCL: append them to D_samp with q_k, the fusion distribution's new member (line 4);
3. run K steps of Algorithm 2 on c_θ (line 5);
4. one KL-constrained LQR step of q_k on dynamics fitted to D_traj, under the current c_θ (line 6,
   Levine & Abbeel 2014; max-ent objective when ``maxent``).

The baselines of §6.1 (``relent``, ``piirl``) learn the cost from samples of the *fixed* initial
controller q_0 (so their sample count is what IOC saw) and optimise a separate controller under the
cost learned so far with additional samples that IOC never sees, so all methods are scored alike.

The run directory holds what ``evaluate`` needs: ``run.json`` (task, settings, conditions, state
layout), ``controllers.safetensors`` (final and initial q per condition), ``costs/<c>.safetensors``
+ ``costs/<c>.json`` (the learned cost each condition's controller was optimised under; the same
shared cost on training conditions), ``features/`` (a copy of the encoder when vision was used)
and ``history.json``.
"""

from __future__ import annotations

import shutil
import sys
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from gcl.envs import Condition, Task, get_task
from gcl.errors import UserError
from gcl.pipelines import checkpoint as ckpt
from gcl.pipelines.demos import DemoSet, copy_encoder, load_demos, load_vision
from gcl.pipelines.policy_step import (ConditionPolicy, improve, initial_controller, new_condition_policy,
                                       save_cost)
from gcl.pipelines.rollouts import Vision, sample_condition, score

METHODS = ("gcl", "relent", "piirl")
COSTS = ("nn", "affine")
INITS = ("demo", "random")
SPLITS = ("train", "test")
RUN_JSON = "run.json"
HISTORY_JSON = "history.json"
CONTROLLERS = "controllers.safetensors"
FEATURES_DIR = "features"
COSTS_DIR = "costs"

__all__ = ["TrainSettings", "train", "fields"]


@dataclass
class TrainSettings:
    """Settings of ``gcl-pipeline train`` (names as in the paper: M, I, K, ε; §4, §6.1, App. C)."""

    task: str = "nav2d"
    method: str = "gcl"
    cost: str = "nn"
    init: str = "demo"
    samples_per_iter: int = 5
    iterations: int = 10
    ioc_steps: int = 100
    kl_step: float = 1.0  # ε per time step before the multiplier (cbfinn/gps IOC pointmass: 1.0)
    maxent: bool = False
    max_step_mult: float = 2.0  # cap of ε's adaptive multiplier (cbfinn/gps IOC experiments: 2-4)
    # floor of ε's adaptive multiplier (cbfinn/gps: 0.01). The learned cost moves every iteration, so
    # a step can look like a loss under it; with 0.01 ε shrank until q_k froze short of the hole in
    # peg7 runs (GCL, seed 0, 85 samples: demo init 0.072 → 0.039 m, random init 0.203 → 0.100 m with
    # 0.1); nav2d was unchanged (97.1, 90.7) and reacher3 0.089 → 0.083 m
    min_step_mult: float = 0.1
    conditions: list[int] | None = None
    split: str = "train"
    seed: int = 0
    hidden_units: int = 42
    feature_size: int = 20
    cost_inputs: list[str] | None = None  # state names the cost sees; None: the task's; ["all"]: every one
    wu: float | None = None  # fixed torque weight w_u of Eq. 2; None: the task's ioc_torque_weight
    lr: float = 1e-2
    lcr_weight: float | None = None  # weight of g_lcr (Eq. 5); None: the task's ioc_lcr_weight
    mono_weight: float | None = None  # weight of g_mono (Eq. 6); None: the task's ioc_mono_weight
    mono_margin: float | None = None  # g_mono = Σ max(0, c_t − c_{t−1} − margin)²; None: the task's ioc_mono_margin
    demo_batch: int = 5
    sample_batch: int = 5
    init_variance: float | None = None  # of q_0, × (half the action range)²; None: the task's
    init_ridge: float = 10.0  # of the demo-fitted q_0's regression (few demos: near open loop)

    def validate(self) -> None:
        """Raise :class:`UserError` on a bad value (one line naming the setting)."""
        for name, allowed in (("method", METHODS), ("cost", COSTS), ("init", INITS), ("split", SPLITS)):
            if getattr(self, name) not in allowed:
                raise UserError(f"train: {name}: {getattr(self, name)!r} is not one of {', '.join(allowed)}")
        for name in ("samples_per_iter", "iterations", "ioc_steps", "hidden_units", "feature_size",
                     "demo_batch", "sample_batch"):
            if int(getattr(self, name)) < 1:
                raise UserError(f"train: {name}: must be at least 1, got {getattr(self, name)}")
        for name in ("kl_step", "lr", "init_variance", "min_step_mult", "max_step_mult"):
            value = getattr(self, name)
            if value is not None and not float(value) > 0:
                raise UserError(f"train: {name}: must be positive, got {value}")
        if float(self.min_step_mult) > float(self.max_step_mult):
            raise UserError(f"train: min_step_mult: {self.min_step_mult} is above max_step_mult {self.max_step_mult}")
        for name in ("wu", "lcr_weight", "mono_weight"):
            value = getattr(self, name)
            if value is not None and not float(value) >= 0:
                raise UserError(f"train: {name}: must be >= 0, got {value}")

    def to_json(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "TrainSettings":
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})


@dataclass
class _State:
    """Everything that changes from iteration to iteration (what a checkpoint holds)."""

    iteration: int
    policies: list[ConditionPolicy]
    learners: list[Any]
    shared: bool  # one cost for every condition (train split) or one IOC run per condition (test split)
    rng: np.random.Generator
    history: list[dict[str, Any]] = field(default_factory=list)
    samples_used: int = 0


# -- rng state <-> JSON / arrays --------------------------------------------------------------
def _rng_json(rng: np.random.Generator) -> dict[str, Any]:
    state = rng.bit_generator.state
    return {"bit_generator": state["bit_generator"],
            "state": {k: str(v) for k, v in state["state"].items()},
            "has_uint32": state["has_uint32"], "uinteger": str(state["uinteger"])}


def _rng_from_json(d: dict[str, Any]) -> np.random.Generator:
    rng = np.random.Generator(getattr(np.random, d["bit_generator"])())
    rng.bit_generator.state = {"bit_generator": d["bit_generator"],
                               "state": {k: int(v) for k, v in d["state"].items()},
                               "has_uint32": d["has_uint32"], "uinteger": int(d["uinteger"])}
    return rng


# -- building the run ---------------------------------------------------------------------------
def _train_conditions(task: Task, settings: TrainSettings, demos: DemoSet) -> list[Condition]:
    """The conditions to run GCL on: training conditions (default: those with demos), or with
    ``split="test"`` the test conditions, as in paper Fig. 2 (IOC run on each test condition)."""
    available = task.conditions(settings.split)
    if settings.conditions is None:
        wanted = sorted(set(demos.conditions)) if settings.split == "train" else list(range(len(available)))
    else:
        wanted = [int(c) for c in settings.conditions]
    for c in wanted:
        if not 0 <= c < len(available):
            raise UserError(f"train: conditions: {c} is not a {settings.split} condition of {task.name} "
                            f"(0..{len(available) - 1})")
    if settings.init == "demo" and settings.split == "train":
        missing = [c for c in wanted if c not in demos.conditions]
        if missing:
            raise UserError(f"{demos.root}: conditions: no demonstrations for training condition(s) "
                            f"{missing} (init=demo needs them; use init=random)")
    return [available[c] for c in wanted]


def _or_task(value: float | None, default: float) -> float:
    return float(default if value is None else value)


def torque_weight(settings: TrainSettings, task: Task) -> float:
    """w_u of Eq. 2: the setting, or by default the task's IOC torque weight."""
    return _or_task(settings.wu, task.ioc_torque_weight)


def lcr_weight(settings: TrainSettings, task: Task) -> float:
    """Weight of the lcr regulariser (Eq. 5): the setting, or by default the task's."""
    return _or_task(settings.lcr_weight, task.ioc_lcr_weight)


def mono_regulariser(settings: TrainSettings, task: Task) -> tuple[float, float]:
    """(weight, margin) of the monotonic demo-cost regulariser (Eq. 6): the settings, or the task's."""
    return _or_task(settings.mono_weight, task.ioc_mono_weight), _or_task(settings.mono_margin, task.ioc_mono_margin)


def cost_inputs(settings: TrainSettings, task: Task, dZ: int) -> tuple[int, ...] | None:
    """Indices of z_t the cost sees (§6.2): the named task-state dimensions plus, with vision, every
    feature-point dimension after them. None: all of z_t."""
    names = task.cost_state_names if settings.cost_inputs is None else tuple(settings.cost_inputs)
    if names is None or tuple(names) == ("all",):
        return None
    unknown = [n for n in names if n not in task.state_names]
    if unknown or not names:
        raise UserError(f"train: cost_inputs: {', '.join(map(str, unknown)) or 'empty'}: not state names of "
                        f"{task.name} ({', '.join(task.state_names)}, or all)")
    return tuple(sorted(task.state_names.index(n) for n in names)) + tuple(range(task.dX, dZ))


def ioc_settings(settings: TrainSettings, task: Task, dZ: int) -> Any:
    """The cost learner's settings (Algorithm 2; Eq. 2 sizes; lcr/mono weights, §5)."""
    from gcl.ioc import IOCSettings

    mono_weight, mono_margin = mono_regulariser(settings, task)
    return IOCSettings(method=settings.method, learning_rate=float(settings.lr),
                       demo_batch_size=int(settings.demo_batch), sample_batch_size=int(settings.sample_batch),
                       lcr_weight=lcr_weight(settings, task), mono_weight=mono_weight, mono_margin=mono_margin,
                       hidden=(int(settings.hidden_units), int(settings.hidden_units)),
                       features=int(settings.feature_size), action_weight=torque_weight(settings, task),
                       inputs=cost_inputs(settings, task, dZ),
                       seed=int(settings.seed), progress=False)


def _build_learner(settings: TrainSettings, task: Task, demos: DemoSet, shared: bool) -> Any:
    """Shared: the demos labelled by their condition, one log Z_c each; else every demo in one condition."""
    from gcl.ioc import CostLearner, build_cost

    ioc = ioc_settings(settings, task, demos.dZ)
    labels = np.asarray(demos.conditions, dtype=np.int64) if shared else None
    return CostLearner(build_cost(settings.cost, demos.dZ, demos.dU, ioc), demos.Z, demos.U, ioc,
                       demo_conditions=labels)


def _restore_learner(arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> Any:
    from gcl.ioc import CostLearner

    return CostLearner.restore({k: torch.from_numpy(np.array(v)) for k, v in arrays.items()}, meta)


def _fresh_state(task: Task, settings: TrainSettings, demos: DemoSet, conds: list[Condition],
                 vision: Vision | None) -> _State:
    rng = np.random.default_rng(settings.seed)
    torch.manual_seed(settings.seed)
    shared = settings.split == "train"
    learners = [_build_learner(settings, task, demos, shared) for _ in range(1 if shared else len(conds))]
    policies = [new_condition_policy(cond, initial_controller(task, cond, settings, demos, vision), settings)
                for cond in conds]
    return _State(iteration=0, policies=policies, learners=learners, shared=shared, rng=rng)


def _resume_key(settings: TrainSettings) -> dict[str, Any]:
    """The settings a checkpoint must match to be resumed (all but the iteration count)."""
    return {k: v for k, v in settings.to_json().items() if k != "iterations"}


def _save(work_dir: Path, state: _State, settings: TrainSettings) -> None:
    arrays: dict[str, np.ndarray] = {}
    meta: dict[str, Any] = {"iteration": state.iteration, "rng": _rng_json(state.rng),
                            "settings": _resume_key(settings),
                            "history": state.history, "samples_used": state.samples_used,
                            "policies": []}
    for i, pol in enumerate(state.policies):
        a, m = pol.state()
        arrays |= ckpt.prefixed(f"policy{i}", a)
        meta["policies"].append(m)
    meta["learners"], meta["shared"] = [], state.shared
    for i, learner in enumerate(state.learners):
        arrays |= ckpt.prefixed(f"learner{i}", {k: v.numpy() for k, v in learner.state_arrays().items()})
        meta["learners"].append(learner.state_json())
    arrays["torch_rng"] = torch.get_rng_state().numpy()
    ckpt.save_checkpoint(work_dir, state.iteration, arrays, meta)


def _load(work_dir: Path, task: Task, settings: TrainSettings, demos: DemoSet, conds: list[Condition],
          vision: Vision | None) -> _State | None:
    found = ckpt.load_latest_checkpoint(work_dir)
    if found is None:
        return None
    iteration, arrays, meta = found
    if meta.get("settings") != _resume_key(settings):
        raise UserError(f"{work_dir}: checkpoint: settings: the checkpoint was made with other settings "
                        "(start a fresh run instead of resuming)")
    policies = [ConditionPolicy.restore(cond, ckpt.unprefixed(f"policy{i}", arrays), meta["policies"][i])
                for i, cond in enumerate(conds)]
    learners = [_restore_learner(ckpt.unprefixed(f"learner{i}", arrays), m) for i, m in enumerate(meta["learners"])]
    torch.set_rng_state(torch.from_numpy(np.array(arrays["torch_rng"], dtype=np.uint8)))
    return _State(iteration=iteration, policies=policies, learners=learners, shared=bool(meta["shared"]),
                  rng=_rng_from_json(meta["rng"]),
                  history=list(meta["history"]), samples_used=int(meta["samples_used"]))


# -- one iteration of Algorithm 1 ---------------------------------------------------------------
def _learner_of(state: _State, i: int) -> tuple[Any, int]:
    """The cost learner of policy ``i`` and the condition label its samples go under."""
    if state.shared:
        return state.learners[0], state.policies[i].condition.index
    return state.learners[i], 0


def _iteration(task: Task, settings: TrainSettings, state: _State, vision: Vision | None) -> dict[str, Any]:
    """Lines 3-6 of Algorithm 1 on every condition; returns the history record."""
    M = settings.samples_per_iter
    record: dict[str, Any] = {"iteration": state.iteration + 1, "samples": state.samples_used + M,
                              "conditions": []}
    drawn = []
    for i, pol in enumerate(state.policies):  # lines 3-4
        learner, label = _learner_of(state, i)
        samples = sample_condition(task, pol.condition, pol.controller, M, state.rng, vision)
        if settings.method == "gcl":
            learner.add_samples(samples.Z, samples.U, pol.controller, condition=label)
        else:  # §6.1 baselines: IOC only ever sees samples of the fixed initial controller q_0
            fixed = sample_condition(task, pol.condition, pol.initial, M, state.rng, vision)
            learner.add_samples(fixed.Z, fixed.U, pol.initial, condition=label)
        drawn.append(samples)
    # the cost q_k was optimised under, about its new samples: q_k's step is judged under it (ε rule)
    judged = [_learner_of(state, i)[0].cost.expand(s.Z, s.U) if state.iteration > 0 else None
              for i, s in enumerate(drawn)]
    ioc = [learner.update(settings.ioc_steps) for learner in state.learners]  # line 5
    for i, (pol, samples) in enumerate(zip(state.policies, drawn, strict=True)):  # line 6
        learner, label = _learner_of(state, i)
        parts = ioc[0 if state.shared else i]
        step = improve(pol, learner.cost, samples, judged[i])
        record["conditions"].append({"condition": pol.condition.index, **score(task, pol.condition, samples),
                                     **step, "ioc_loss": float(parts.get(f"ioc.{label}", parts["ioc"])),
                                     "ess": float(parts.get(f"ess.{label}", parts.get("ess", float("nan"))))})
    state.samples_used += M
    for key in ("true_cost", "success_rate", "final_distance", "kl"):
        record[key] = float(np.mean([c[key] for c in record["conditions"]]))
    record["ioc_loss"] = float(np.mean([parts["loss"] for parts in ioc]))
    return record


# -- the stage body ------------------------------------------------------------------------------
def train(settings: TrainSettings, demos: Path, features: Path | None, work_dir: Path,
          resume: bool = False) -> dict:
    """Run Algorithm 1 into ``work_dir`` (checkpoint per iteration; ``resume`` continues the last one).

    Torch runs on one thread inside (the caller's count is restored): the cost network and the
    feature tracker are small, so a second thread only added contention (live tracking took 13-77 ms
    a frame on 2 busy cores against 4-6 ms on one), and the run no longer depends on the core count.
    """
    from gcl.perception.training import single_thread

    with single_thread():
        return _train(settings, demos, features, work_dir, resume)


def _train(settings: TrainSettings, demos: Path, features: Path | None, work_dir: Path, resume: bool) -> dict:
    settings.validate()
    task = get_task(settings.task)
    vision = load_vision(Path(features), task) if features is not None else None
    demo_set = load_demos(Path(demos), task, vision, Path(features) if features is not None else None)
    conds = _train_conditions(task, settings, demo_set)
    work_dir = Path(work_dir)
    work_dir.mkdir(parents=True, exist_ok=True)
    state = _load(work_dir, task, settings, demo_set, conds, vision) if resume else None
    if state is None:
        ckpt.remove_checkpoints(work_dir)  # a fresh run never resumes someone else's checkpoint later
        state = _fresh_state(task, settings, demo_set, conds, vision)
    bar = tqdm(total=settings.iterations, initial=state.iteration, desc=f"train {task.name} {settings.method}",
               file=sys.stderr, unit="it", dynamic_ncols=True, disable=None)
    try:
        while state.iteration < settings.iterations:
            record = _iteration(task, settings, state, vision)
            state.iteration += 1
            state.history.append(record)
            _save(work_dir, state, settings)
            ckpt.write_json(work_dir / HISTORY_JSON, state.history)
            bar.update(1)
            bar.set_postfix(samples=record["samples"], ioc=f"{record['ioc_loss']:.3g}",
                            kl=f"{record['kl']:.3g}", cost=f"{record['true_cost']:.4g}")
    finally:
        bar.close()
    summary = _write_run(work_dir, task, settings, state, conds, demo_set, features)
    ckpt.remove_checkpoints(work_dir)
    return summary


def _write_run(work_dir: Path, task: Task, settings: TrainSettings, state: _State, conds: list[Condition],
               demos: DemoSet, features: Path | None) -> dict[str, Any]:
    arrays: dict[str, np.ndarray] = {}
    for pol in state.policies:
        arrays |= ckpt.prefixed(f"final/{pol.condition.index}", pol.controller.to_arrays())
        arrays |= ckpt.prefixed(f"initial/{pol.condition.index}", pol.initial.to_arrays())
    ckpt.write_arrays(work_dir / CONTROLLERS, arrays)
    (work_dir / COSTS_DIR).mkdir(exist_ok=True)
    for i, pol in enumerate(state.policies):
        save_cost(work_dir / COSTS_DIR, str(pol.condition.index), _learner_of(state, i)[0].cost)
    if features is not None:
        dest = work_dir / FEATURES_DIR
        if dest.exists():
            shutil.rmtree(dest)
        copy_encoder(Path(features), dest)
    last = state.history[-1] if state.history else {}
    run = {
        "task": task.name, "settings": settings.to_json(), "method": settings.method,
        "conditions": [c.index for c in conds], "split": settings.split, "state_names": list(task.state_names),
        "action_names": list(task.action_names), "dZ": demos.dZ, "dU": demos.dU,
        "vision": features is not None, "demos": str(demos.root), "num_demos": int(demos.Z.shape[0]),
        "samples_used": state.samples_used, "iterations": state.iteration,
        # the baselines' controller was optimised with as many extra samples, which IOC never saw
        "optimisation_samples": 0 if settings.method == "gcl" else state.samples_used,
    }
    ckpt.write_json(work_dir / RUN_JSON, run)
    ckpt.write_json(work_dir / HISTORY_JSON, state.history)
    return {"task": task.name, "method": settings.method, "iterations": state.iteration,
            "samples_used": state.samples_used, "conditions": run["conditions"],
            "true_cost": last.get("true_cost"), "success_rate": last.get("success_rate"),
            "final_distance": last.get("final_distance")}
