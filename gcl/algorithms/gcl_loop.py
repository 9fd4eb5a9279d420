"""Guided cost learning, Algorithm 1 of Finn, Levine & Abbeel (ICML 2016), as an object with one step.

Per condition a time-varying linear-Gaussian controller q_k(u_t|z_t) is initialised (fitted to
that condition's demos, or random around z_0). On the training conditions one cost c_θ is shared
by all of them (docs/contracts.md): the IOC objective sums, per condition c, the mean demo cost of
c plus log Z_c estimated from c's own samples and demos with c's own fusion weights, so the
members of each fusion distribution share p(x_1) and the dynamics, whose terms cancel in q(τ).
With ``split="test"`` (the protocol of paper Fig. 2: "4 runs of IOC on 4 different initial
conditions") each test condition runs its own IOC problem, with every demo and its own samples.
Each :meth:`GuidedCostLearning.iterate`:

1. samples M trajectories D_traj from q_k (line 3);
2. GCL: appends them to D_samp with q_k, the fusion distribution's new member (line 4);
3. runs K steps of Algorithm 2 on c_θ (line 5);
4. takes one KL-constrained LQR step of q_k on dynamics fitted to D_traj, under the current c_θ
   (line 6, Levine & Abbeel 2014; max-ent objective when ``traj_opt.max_ent``).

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

The object knows no files: :mod:`gcl.pipelines.trainer` loops, checkpoints and writes the run.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from gcl.envs import Condition, Task
from gcl.errors import UserError
from gcl.arrays import prefixed, unprefixed
from gcl.algorithms.settings import TrainSettings
from gcl.algorithms.demos import DemoSet
from gcl.algorithms.policy_step import LocalController, initial_controller, new_local_controller, update_controller
from gcl.algorithms.rollouts import (METRICS, LiveFeatures, SampleRequest, mean_scores, rollout_seeds,
                                    sample_batch, score)


def train_conditions(task: Task, settings: TrainSettings, demos: DemoSet) -> list[Condition]:
    """The conditions to run GCL on: training conditions (default: those with demos), or with
    ``split="test"`` the test conditions, as in paper Fig. 2 (IOC run on each test condition)."""
    # training indices past the task's fixed ones are its fixed draws (demos generated with --conditions)
    needed = max([*demos.conditions, *(settings.conditions or [])], default=0) + 1
    available = task.conditions(settings.split, count=needed if settings.split == "train" else None)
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


def cost_inputs(settings: TrainSettings, task: Task, dZ: int) -> tuple[int, ...] | None:
    """Indices of z_t the cost sees (§6.2): the named task-state dimensions plus, with vision, every
    feature-point dimension after them. None: all of z_t."""
    names = tuple(settings.cost_inputs)
    if names == ("all",):
        return None
    unknown = [n for n in names if n not in task.state_names]
    if unknown:
        raise UserError(f"train.cost_inputs: {', '.join(unknown)}: not state names of {task.name} "
                        f"({', '.join(task.state_names)}, or all)")
    return tuple(sorted(task.state_names.index(n) for n in names)) + tuple(range(task.dX, dZ))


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


class GuidedCostLearning:
    """Algorithm 1 on a set of conditions: the learned cost(s), the per-condition controllers and the
    random state, advanced one iteration at a time by :meth:`iterate`."""

    def __init__(self, task: Task, settings: TrainSettings, conditions: list[Condition],
                 features: LiveFeatures | None, policies: list[LocalController], learners: list[Any],
                 rng: np.random.Generator, iteration: int = 0, history: list[dict[str, Any]] | None = None,
                 samples_used: int = 0, global_policy: Any = None,
                 demos: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        # ``conditions``: those of the IOC problem(s); ``policies`` has one per condition, then one per guide
        # condition (MDGPS only: no demos, no IOC samples)
        self.task, self.settings, self.conditions, self.features = task, settings, conditions, features
        self.demos = demos  # (Z, U) of every demo, for the S-step's demo term (gps.demo_weight)
        self.policies, self.learners, self.rng = policies, learners, rng
        self.global_policy = global_policy
        self.iteration, self.history, self.samples_used = iteration, list(history or []), samples_used
        # one cost for every condition (train split) or one IOC run per condition (test split)
        self.shared = settings.split == "train"

    @classmethod
    def start(cls, task: Task, settings: TrainSettings, demos: DemoSet, conditions: list[Condition],
              features: LiveFeatures | None) -> "GuidedCostLearning":
        """Fresh state: q_0 per condition (line 1) and a cost learner per IOC problem."""
        from gcl.ioc import CostLearner, build_cost

        rng = np.random.default_rng(settings.seed)
        torch.manual_seed(settings.seed)
        shared = settings.split == "train"
        inputs = cost_inputs(settings, task, demos.dZ)
        labels = np.asarray(demos.conditions, dtype=np.int64) if shared else None
        learners = [CostLearner(build_cost(settings.cost, demos.dZ, demos.dU, settings.ioc, seed=settings.seed,
                                           inputs=inputs),
                                demos.Z, demos.U, settings.ioc, demo_conditions=labels, seed=settings.seed)
                    for _ in range(1 if shared else len(conditions))]
        policies = [new_local_controller(cond, initial_controller(task, cond, settings.init, demos, features),
                                         settings.traj_opt, settings.dynamics_prior, settings.seed)
                    for cond in [*conditions, *guide_conditions(task, settings, demos)]]
        global_policy = None
        if settings.global_policy:
            from gcl.policy.global_policy import GlobalPolicy

            global_policy = GlobalPolicy(demos.dZ, demos.dU, policies[0].controller.horizon, settings.gps,
                                         seed=settings.seed, action_low=task.action_low, action_high=task.action_high)
        return cls(task, settings, conditions, features, policies, learners, rng, global_policy=global_policy,
                   demos=(demos.Z, demos.U))

    @property
    def condition_controllers(self) -> list[LocalController]:
        """The policies of the IOC conditions: those the run returns, scores and saves."""
        return self.policies[: len(self.conditions)]

    @property
    def guide_controllers(self) -> list[LocalController]:
        """The guide conditions' policies (``gps.conditions``): the C- and S-steps only."""
        return self.policies[len(self.conditions):]

    def s_step(self, drawn: list[Any]) -> dict[str, float]:
        """MDGPS S-step: π_θ regressed onto every condition's current controller at its samples."""
        Z = np.concatenate([s.Z for s in drawn])
        owners = [i for i, s in enumerate(drawn) for _ in range(len(s))]
        return self.global_policy.fit(Z, [pol.controller for pol in self.policies], owners, demos=self.demos)

    def learner_of(self, i: int) -> tuple[Any, int]:
        """The cost learner of policy ``i`` and the condition label its samples go under."""
        if self.shared:
            return self.learners[0], self.policies[i].condition.index
        return self.learners[i], 0

    def iterate(self) -> dict[str, Any]:
        """Lines 3-6 of Algorithm 1 on every condition; returns (and keeps) the history record."""
        task, settings, M = self.task, self.settings, self.settings.samples_per_iter
        # the scores of this record are those of q_k's samples: the controller before this iteration's
        # update, trained on ``controller_samples`` samples (the final controller: :meth:`score_final`)
        record: dict[str, Any] = {"iteration": self.iteration + 1, "samples": self.samples_used + M,
                                  "controller": f"q_{self.iteration}", "controller_samples": self.samples_used,
                                  "conditions": []}
        # lines 3-4: every condition's M rollouts in one batch on the active executor's workers;
        # rollout j of condition c draws from its own seed (seed, iteration, c, j, stream)
        def request(pol: LocalController, controller: Any, stream: int) -> SampleRequest:
            seeds = rollout_seeds(M, settings.seed, self.iteration, pol.condition.index, stream=stream)
            return SampleRequest(pol.condition, controller, seeds)

        baseline = settings.ioc.method != "gcl"
        requests = [request(pol, pol.controller, 0) for pol in self.policies]
        if baseline:  # §6.1 baselines: IOC only ever sees samples of the fixed initial controller q_0
            requests += [request(pol, pol.initial, 1) for pol in self.condition_controllers]
        batch = sample_batch(task, requests, self.features)
        drawn = batch[:len(self.policies)]
        for i, pol in enumerate(self.condition_controllers):  # guide conditions' samples never reach the IOC
            learner, label = self.learner_of(i)
            if baseline:
                fixed = batch[len(self.policies) + i]
                learner.add_samples(fixed.Z, fixed.U, pol.initial, condition=label)
            else:
                learner.add_samples(drawn[i].Z, drawn[i].U, pol.controller, condition=label)
        # the cost q_k was optimised under, about its new samples: q_k's step is judged under it (ε rule)
        judged = [self.learner_of(i)[0].cost.expand(s.Z, s.U) if self.iteration > 0 else None
                  for i, s in enumerate(drawn)]
        ioc = [learner.update(settings.ioc_steps) for learner in self.learners]  # line 5
        gps = self.global_policy
        if gps is not None and not gps.fitted:
            self.s_step(drawn)  # π_θ catches up with q_0 before the first C-step
        guides = []
        for i, (pol, samples) in enumerate(zip(self.policies, drawn, strict=True)):  # line 6 (C-step)
            learner, label = self.learner_of(i)
            parts = ioc[0 if self.shared else i]
            reference = gps.linearize(samples.Z) if gps is not None else None
            step = update_controller(pol, learner.cost, samples, judged[i], reference=reference)
            entry = {"condition": pol.condition.index, **score(task, pol.condition, samples), **step}
            if i >= len(self.conditions):
                guides.append(entry)
                continue
            ess = parts.get(f"ess.{label}", parts.get("ess", float("nan")))
            record["conditions"].append(entry | {"ioc_loss": float(parts.get(f"ioc.{label}", parts["ioc"])),
                                                 "ess": float(ess)})
        if guides:  # kept apart: the record's means are those of the IOC conditions
            record["guide_conditions"] = guides
        if gps is not None:
            record["global_loss"] = self.s_step(drawn)["loss"]  # S-step on the improved controllers
        self.samples_used += M
        record |= mean_scores(record["conditions"], METRICS + ("kl",))
        record["ioc_loss"] = float(np.mean([parts["loss"] for parts in ioc]))
        self.iteration += 1
        self.history.append(record)
        return record

    def score_final(self) -> dict[str, Any]:
        """Score the final controllers q_I on M fresh rollouts per condition (their own seed stream; never
        given to the learner), so the history ends with the controller the run returns; appended to
        the history as ``controller: "final"``."""
        M = self.settings.samples_per_iter
        policies = self.condition_controllers
        requests = [SampleRequest(pol.condition, pol.controller,
                                  rollout_seeds(M, self.settings.seed, self.iteration, pol.condition.index, stream=2))
                    for pol in policies]
        drawn = sample_batch(self.task, requests, self.features)
        record: dict[str, Any] = {"iteration": self.iteration, "samples": self.samples_used, "controller": "final",
                                  "controller_samples": self.samples_used, "evaluation_rollouts": M * len(drawn),
                                  "conditions": [{"condition": pol.condition.index,
                                                  **score(self.task, pol.condition, s)}
                                                 for pol, s in zip(policies, drawn, strict=True)]}
        record |= mean_scores(record["conditions"], METRICS)
        self.history.append(record)
        return record

    # -- exact state, for checkpoints ------------------------------------------------------------
    def state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Arrays (safetensors) and JSON from which :meth:`restore` continues bit for bit."""
        arrays: dict[str, np.ndarray] = {}
        meta: dict[str, Any] = {"iteration": self.iteration, "rng": _rng_json(self.rng), "history": self.history,
                                "samples_used": self.samples_used, "policies": [], "learners": []}
        for i, pol in enumerate(self.policies):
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
    def restore(cls, task: Task, settings: TrainSettings, conditions: list[Condition],
                features: LiveFeatures | None, arrays: dict[str, np.ndarray],
                meta: dict[str, Any], demos: DemoSet | None = None) -> "GuidedCostLearning":
        """Inverse of :meth:`state`."""
        from gcl.ioc import CostLearner

        # the guide conditions' policies follow the conditions' (``gps.conditions``: training draws)
        guides = [task.condition("train", int(m["condition"])) for m in meta["policies"][len(conditions):]]
        conds = [*conditions, *guides]
        policies = [LocalController.restore(cond, unprefixed(f"policy{i}", arrays), meta["policies"][i])
                    for i, cond in enumerate(conds)]
        learners = [CostLearner.restore({k: torch.from_numpy(np.array(v))
                                         for k, v in unprefixed(f"learner{i}", arrays).items()}, m)
                    for i, m in enumerate(meta["learners"])]
        global_policy = None
        if meta.get("global_policy") is not None:
            from gcl.policy.global_policy import GlobalPolicy

            global_policy = GlobalPolicy.restore(unprefixed("global", arrays), meta["global_policy"])
        torch.set_rng_state(torch.from_numpy(np.array(arrays["torch_rng"], dtype=np.uint8)))
        return cls(task, settings, conditions, features, policies, learners, _rng_from_json(meta["rng"]),
                   iteration=int(meta["iteration"]), history=list(meta["history"]),
                   samples_used=int(meta["samples_used"]), global_policy=global_policy,
                   demos=None if demos is None else (demos.Z, demos.U))
