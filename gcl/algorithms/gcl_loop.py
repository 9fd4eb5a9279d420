"""Guided cost learning, Algorithm 1 of Finn, Levine & Abbeel (ICML 2016), as an object with one step.

Per condition a time-varying linear-Gaussian controller q_k(u_t|z_t) is initialised (fitted to
that condition's demos, or random around z_0). On the training conditions one cost c_θ is shared
by all of them (docs/contracts.md): the IOC objective sums, per condition c, the mean demo cost of
c plus log Z_c estimated from c's own samples and demos with c's own fusion weights, so the
members of each fusion distribution share p(x_1) and the dynamics, whose terms cancel in q(τ).
With ``split="test"`` (the protocol of paper Fig. 2: "4 runs of IOC on 4 different initial
conditions") each test condition runs its own IOC problem, with every demo and its own samples.
Each :meth:`GuidedCostLearning.iterate` runs the named steps of one iteration:

1. :meth:`~GuidedCostLearning.sample`: M trajectories D_traj from every q_k (line 3);
2. :meth:`~GuidedCostLearning.add_samples`: GCL appends them to D_samp with q_k, the fusion
   distribution's new member (line 4);
3. :meth:`~GuidedCostLearning.update_costs`: K steps of Algorithm 2 on c_θ (line 5);
4. :meth:`~GuidedCostLearning.c_step`: one KL-constrained LQR step of q_k on dynamics fitted to
   D_traj, under the current c_θ (line 6, Levine & Abbeel 2014; max-ent objective when
   ``traj_opt.max_ent``);

and keeps an :class:`~gcl.algorithms.records.IterationRecord` in its :class:`Progress`.

With ``global_policy`` (mirror-descent guided policy search, §4.2 and §7; Montgomery & Levine 2016)
step 4 is the C-step: the KL constraint is toward the global policy π_θ linearised about each
condition's samples, and an S-step then regresses π_θ onto the improved controllers at those samples
(:mod:`gcl.policy.global_policy`). On the first iteration π_θ is first fitted to q_0, as cbfinn/gps
``algorithm_mdgps`` does. π_θ draws no samples of its own. Guide conditions (``gps.conditions``)
have controllers of their own that take part in the C- and S-steps under the shared c_θ, but no demos:
their samples never reach the IOC, so the cost is learned as in Algorithm 1 while π_θ is fitted over
more of the start distribution than the demos cover (MDGPS's many training conditions).

The baselines of §6.1 (``relent``, ``piirl``) learn the cost from samples of the *fixed* initial
controller q_0 (so their sample count is what IOC saw) and optimise a separate controller under the
cost learned so far with additional samples that IOC never sees, so all methods are scored alike.

The object knows no files: :mod:`gcl.pipelines.trainer` loops and, through callbacks, checkpoints and
writes the run.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from gcl.envs import Condition, Task
from gcl.errors import UserError
from gcl.arrays import prefixed, unprefixed
from gcl.algorithms.settings import TrainSettings
from gcl.algorithms.demos import DemoSet
from gcl.algorithms.policy_step import LocalController, initial_controller, new_local_controller, update_controller
from gcl.algorithms.records import FINAL, IterationRecord, record_from_json
from gcl.algorithms.rollouts import (METRICS, LiveFeatures, SampleRequest, Samples, mean_scores, rollout_seeds,
                                     sample_batch, score)


def train_conditions(task: Task, settings: TrainSettings, demos: DemoSet) -> list[Condition]:
    """The conditions to run GCL on: training conditions (default: those with demos), or with
    ``split="test"`` the test conditions, as in paper Fig. 2 (IOC run on each test condition)."""
    # training indices past the task's fixed ones are its fixed draws (demos generated with --conditions);
    # val is a stream of draws, so any index names one
    needed = max([*demos.conditions, *(settings.conditions or [])], default=0) + 1
    if settings.split == "val":  # the demos' indices are training ones: only the asked val ones count
        needed = max([len(task.conditions("val")), *[c + 1 for c in settings.conditions or []]])
    available = task.conditions(settings.split, count=needed if settings.split in ("train", "val") else None)
    if settings.conditions is None:
        wanted = sorted(set(demos.conditions)) if settings.split == "train" else list(range(len(available)))
    else:
        wanted = list(settings.conditions)
    for c in wanted:
        if not 0 <= c < len(available):
            raise UserError(f"train.conditions: {c} is not a {settings.split} condition of {task.name} "
                            f"(0..{len(available) - 1})")
    if settings.init.source == "demo" and settings.split == "train":
        missing = [c for c in wanted if c not in demos.conditions]
        if missing:
            raise UserError(f"{demos.root}: conditions: no demonstrations for training condition(s) "
                            f"{missing} (train.init.source demo needs them; use random)")
    return [available[c] for c in wanted]


def guide_conditions(task: Task, settings: TrainSettings, demos: DemoSet) -> list[Condition]:
    """MDGPS's guide conditions (``gps.conditions``): the first N draws of the task's training stream
    past its fixed conditions and past every condition with demos or named in ``conditions``; none
    without the global policy or on the test and val splits (one IOC problem per condition there)."""
    n = int(settings.gps.conditions)
    if n == 0 or not settings.global_policy or settings.split != "train":
        return []
    start = max(len(task.fixed_conditions("train")), max([*demos.conditions, *(settings.conditions or [])]) + 1)
    return task.conditions("train", count=start + n)[start:]


def cost_inputs(settings: TrainSettings, task: Task, dZ: int) -> tuple[int | tuple[int, int], ...] | None:
    """What the cost sees of z_t (§6.2): each named task-state dimension ("eef_x") or difference of
    two ("eef_x-cube_x", the gripper relative to the target as the paper's dish cost has it), then,
    with vision, every feature-point dimension. None: all of z_t."""
    names = tuple(settings.cost_inputs)
    if names == ("all",):
        return None
    parts = {n: _input_parts(n, task.state_names) for n in names}
    unknown = [n for n, ps in parts.items() if ps is None]
    if unknown:
        raise UserError(f"train.cost_inputs: {', '.join(unknown)}: not state names of {task.name} "
                        f"({', '.join(task.state_names)}), differences A-B of two of them, or all")
    index = task.state_names.index
    entries = [index(ps[0]) if len(ps) == 1 else (index(ps[0]), index(ps[1])) for ps in parts.values()]
    singles = sorted(e for e in entries if isinstance(e, int))
    return tuple(singles) + tuple(e for e in entries if not isinstance(e, int)) + tuple(range(task.dX, dZ))


def _input_parts(name: str, state_names: tuple[str, ...]) -> list[str] | None:
    """``[name]`` for a state name, ``[a, b]`` for a difference "a-b" of two different ones (a name
    may itself hold "-", as robosuite's ``object-state`` does), None otherwise."""
    if name in state_names:
        return [name]
    splits = [[name[:i], name[i + 1:]] for i, ch in enumerate(name) if ch == "-"]
    found = [ps for ps in splits if ps[0] != ps[1] and ps[0] in state_names and ps[1] in state_names]
    return found[0] if len(found) == 1 else None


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


@dataclass(frozen=True)
class Problem:
    """What Algorithm 1 runs on: the task, the settings, D_demo, the conditions of the IOC problem(s)
    and, with vision, the live feature tracker of the policy's z_t."""

    task: Task
    settings: TrainSettings
    demos: DemoSet
    conditions: list[Condition]
    features: LiveFeatures | None = None

    @property
    def shared(self) -> bool:
        """One cost c_θ for every condition (train split), or one IOC run per condition (test split)."""
        return self.settings.split == "train"


@dataclass
class Progress:
    """Where a run stands: iterations done, samples its controllers drew, one record per iteration."""

    iteration: int = 0
    samples_used: int = 0
    history: list[IterationRecord] = field(default_factory=list)


class GuidedCostLearning:
    """Algorithm 1 on a :class:`Problem`: the learned cost(s) c_θ, the local controllers q_k, the
    global policy π_θ (MDGPS) and the random state, advanced one iteration at a time by
    :meth:`iterate`, whose named steps are the algorithm's lines."""

    def __init__(self, problem: Problem, controllers: list[LocalController], learners: list[Any],
                 rng: np.random.Generator, global_policy: Any = None, progress: Progress | None = None) -> None:
        self.problem = problem
        # one per IOC condition, then one per guide condition (MDGPS only: no demos, no IOC samples)
        self.controllers = controllers
        self.learners, self.rng, self.global_policy = learners, rng, global_policy
        self.progress = progress if progress is not None else Progress()

    @classmethod
    def start(cls, problem: Problem) -> "GuidedCostLearning":
        """Fresh state: q_0 per condition (line 1) and a cost learner per IOC problem."""
        from gcl.ioc import CostLearner, build_cost

        task, settings, demos = problem.task, problem.settings, problem.demos
        rng = np.random.default_rng(settings.seed)
        torch.manual_seed(settings.seed)
        inputs = cost_inputs(settings, task, demos.dZ)
        labels = np.asarray(demos.conditions, dtype=np.int64) if problem.shared else None
        learners = [CostLearner(build_cost(settings.cost, demos.dZ, demos.dU, settings.ioc, seed=settings.seed,
                                           inputs=inputs),
                                demos.Z, demos.U, settings.ioc, demo_conditions=labels, seed=settings.seed)
                    for _ in range(1 if problem.shared else len(problem.conditions))]
        controllers = [new_local_controller(cond, initial_controller(task, cond, settings.init, demos,
                                                                     problem.features),
                                            settings.traj_opt, settings.dynamics_prior, settings.seed)
                       for cond in [*problem.conditions, *guide_conditions(task, settings, demos)]]
        global_policy = None
        if settings.global_policy:
            from gcl.policy.global_policy import GlobalPolicy

            global_policy = GlobalPolicy(demos.dZ, demos.dU, controllers[0].controller.horizon, settings.gps,
                                         seed=settings.seed, action_low=task.action_low, action_high=task.action_high)
        return cls(problem, controllers, learners, rng, global_policy=global_policy)

    # -- the problem and the progress, by name -----------------------------------------------------
    task = property(lambda self: self.problem.task)
    settings = property(lambda self: self.problem.settings)
    conditions = property(lambda self: self.problem.conditions)
    features = property(lambda self: self.problem.features)
    iteration = property(lambda self: self.progress.iteration)
    samples_used = property(lambda self: self.progress.samples_used)
    history = property(lambda self: self.progress.history)

    @property
    def baseline(self) -> bool:
        """A §6.1 baseline (relent, piirl): IOC only ever sees samples of the fixed initial q_0."""
        return self.settings.ioc.fixed_sampler

    @property
    def condition_controllers(self) -> list[LocalController]:
        """The controllers of the IOC conditions: those the run returns, scores and saves."""
        return self.controllers[: len(self.conditions)]

    @property
    def guide_controllers(self) -> list[LocalController]:
        """The guide conditions' controllers (``gps.conditions``): the C- and S-steps only."""
        return self.controllers[len(self.conditions):]

    def learner_of(self, i: int) -> tuple[Any, int]:
        """The cost learner of controller ``i`` and the condition label its samples go under."""
        if self.problem.shared:
            return self.learners[0], self.controllers[i].condition.index
        return self.learners[i], 0

    # -- the steps of one iteration ------------------------------------------------------------------
    def _request(self, pol: LocalController, controller: Any, stream: int) -> SampleRequest:
        # rollout j of condition c draws from its own seed (seed, iteration, c, j, stream)
        s = self.settings
        return SampleRequest(pol.condition, controller,
                             rollout_seeds(s.samples_per_iter, s.seed, self.iteration, pol.condition.index,
                                           stream=stream))

    def sample(self) -> tuple[list[Samples], list[Samples]]:
        """Line 3: M rollouts of every q_k, all in one batch on the active executor's workers; for a
        baseline also M of each IOC condition's fixed q_0 (the samples its IOC sees)."""
        requests = [self._request(pol, pol.controller, 0) for pol in self.controllers]
        if self.baseline:
            requests += [self._request(pol, pol.initial, 1) for pol in self.condition_controllers]
        batch = sample_batch(self.task, requests, self.features)
        return batch[:len(self.controllers)], batch[len(self.controllers):]

    def add_samples(self, drawn: list[Samples], fixed: list[Samples]) -> None:
        """Line 4: D_samp ← D_samp ∪ D_traj, with the sampler as the fusion distribution's new member;
        the guide conditions' samples never reach the IOC."""
        for i, pol in enumerate(self.condition_controllers):
            learner, label = self.learner_of(i)
            if self.baseline:
                learner.add_samples(fixed[i].Z, fixed[i].U, pol.initial, condition=label)
            else:
                learner.add_samples(drawn[i].Z, drawn[i].U, pol.controller, condition=label)

    def update_costs(self) -> list[dict[str, Any]]:
        """Line 5: K steps of Algorithm 2 on each c_θ; their loss terms."""
        return [learner.update(self.settings.ioc_steps) for learner in self.learners]

    def c_step(self, drawn: list[Samples], judged: list[Any],
               ioc: list[dict[str, Any]]) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
        """Line 6 (MDGPS: the C-step): one KL-constrained LQR step of every q_k under the current c_θ,
        judged under the cost it was optimised under (ε rule); the IOC conditions' entries and the
        guide conditions'."""
        gps, entries, guides = self.global_policy, [], []
        for i, (pol, samples) in enumerate(zip(self.controllers, drawn, strict=True)):
            learner, label = self.learner_of(i)
            parts = ioc[0 if self.problem.shared else i]
            reference = gps.linearize(samples.Z) if gps is not None else None
            step = update_controller(pol, learner.cost, samples, judged[i], reference=reference)
            entry = {"condition": pol.condition.index, **score(self.task, pol.condition, samples), **step}
            if i >= len(self.conditions):
                guides.append(entry)
                continue
            ess = parts.get(f"ess.{label}", parts.get("ess", float("nan")))
            entries.append(entry | {"ioc_loss": float(parts.get(f"ioc.{label}", parts["ioc"])), "ess": float(ess)})
        return entries, guides

    def s_step(self, drawn: list[Samples]) -> dict[str, float]:
        """MDGPS S-step: π_θ regressed onto every condition's current controller at its samples."""
        Z = np.concatenate([s.Z for s in drawn])
        owners = [i for i, s in enumerate(drawn) for _ in range(len(s))]
        demos = self.problem.demos
        return self.global_policy.fit(Z, [pol.controller for pol in self.controllers], owners,
                                      demos=(demos.Z, demos.U))

    def iterate(self) -> IterationRecord:
        """Lines 3-6 of Algorithm 1 on every condition; returns (and keeps) the history record, whose
        scores are those of q_k's samples (the final controller's: :meth:`score_final`)."""
        M, progress = self.settings.samples_per_iter, self.progress
        drawn, fixed = self.sample()
        self.add_samples(drawn, fixed)
        # the cost q_k was optimised under, about its new samples: q_k's step is judged under it (ε rule)
        judged = [self.learner_of(i)[0].cost.expand(s.Z, s.U) if self.iteration > 0 else None
                  for i, s in enumerate(drawn)]
        ioc = self.update_costs()
        gps = self.global_policy
        if gps is not None and not gps.fitted:
            self.s_step(drawn)  # π_θ catches up with q_0 before the first C-step
        entries, guides = self.c_step(drawn, judged, ioc)
        record = IterationRecord(iteration=self.iteration + 1, samples=progress.samples_used + M,
                                 controller=f"q_{self.iteration}", controller_samples=progress.samples_used,
                                 conditions=entries, guide_conditions=guides or None)
        if gps is not None:
            record.global_loss = self.s_step(drawn)["loss"]  # S-step on the improved controllers
        progress.samples_used += M
        record.means = mean_scores(entries, METRICS + ("kl",))  # the IOC conditions' means
        record.ioc_loss = float(np.mean([parts["loss"] for parts in ioc]))
        progress.iteration += 1
        progress.history.append(record)
        return record

    def score_final(self) -> IterationRecord:
        """Score the final controllers q_I on M fresh rollouts per condition (their own seed stream; never
        given to the learner), so the history ends with the controller the run returns; appended to
        the history as ``controller: "final"``."""
        controllers = self.condition_controllers
        drawn = sample_batch(self.task, [self._request(pol, pol.controller, 2) for pol in controllers],
                             self.features)
        conditions = [{"condition": pol.condition.index, **score(self.task, pol.condition, s)}
                      for pol, s in zip(controllers, drawn, strict=True)]
        record = IterationRecord(iteration=self.iteration, samples=self.samples_used, controller=FINAL,
                                 controller_samples=self.samples_used, conditions=conditions,
                                 means=mean_scores(conditions, METRICS),
                                 evaluation_rollouts=self.settings.samples_per_iter * len(drawn))
        self.progress.history.append(record)
        return record

    # -- exact state, for checkpoints ------------------------------------------------------------
    def state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Arrays (safetensors) and JSON from which :meth:`restore` continues bit for bit."""
        arrays: dict[str, np.ndarray] = {}
        meta: dict[str, Any] = {"iteration": self.iteration, "rng": _rng_json(self.rng),
                                "history": [r.to_json() for r in self.history],
                                "samples_used": self.samples_used, "policies": [], "learners": []}
        # "policies"/"policy{i}": the checkpoint layout's names of the local controllers
        for i, pol in enumerate(self.controllers):
            a, m = pol.state()
            arrays |= prefixed(f"policy{i}", a)
            meta["policies"].append(m)
        for i, learner in enumerate(self.learners):
            arrays |= prefixed(f"learner{i}", {k: v.numpy() for k, v in learner.state_arrays().items()})
            meta["learners"].append(learner.state_json())
        if self.global_policy is not None:
            arrays |= prefixed("global", self.global_policy.state_arrays())
            meta["global_policy"] = self.global_policy.state_json()
        arrays["torch_rng"] = torch.get_rng_state().numpy()
        return arrays, meta

    @classmethod
    def restore(cls, problem: Problem, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> "GuidedCostLearning":
        """Inverse of :meth:`state`."""
        from gcl.ioc import CostLearner

        # the guide conditions' controllers follow the conditions' (``gps.conditions``: training draws)
        guides = [problem.task.condition("train", int(m["condition"]))
                  for m in meta["policies"][len(problem.conditions):]]
        controllers = [LocalController.restore(cond, unprefixed(f"policy{i}", arrays), meta["policies"][i])
                       for i, cond in enumerate([*problem.conditions, *guides])]
        learners = [CostLearner.restore({k: torch.from_numpy(np.array(v))
                                         for k, v in unprefixed(f"learner{i}", arrays).items()}, m)
                    for i, m in enumerate(meta["learners"])]
        global_policy = None
        if meta.get("global_policy") is not None:
            from gcl.policy.global_policy import GlobalPolicy

            global_policy = GlobalPolicy.restore(unprefixed("global", arrays), meta["global_policy"])
        torch.set_rng_state(torch.from_numpy(np.array(arrays["torch_rng"], dtype=np.uint8)))
        progress = Progress(int(meta["iteration"]), int(meta["samples_used"]),
                            [record_from_json(r) for r in meta["history"]])
        return cls(problem, controllers, learners, _rng_from_json(meta["rng"]), global_policy=global_policy,
                   progress=progress)
