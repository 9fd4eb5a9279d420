"""The cost learner: nonlinear IOC with stochastic gradients (paper Algorithm 2, §4.3, §5, §6.1).

One objective for three methods: GCL (fusion importance weights over every sampler), RelEnt IRL
(importance weights, one fixed sampler) and PI-IRL (no importance weights, one fixed sampler).
One cost for several conditions (initial states): each condition has its own partition function
Z_c, estimated from its own samples, samplers and demo density.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

import gcl
from gcl import config
from gcl.arrays import check_trajectories
from gcl.errors import UserError
from gcl.ioc.costs import DTYPE, Cost, cost_state_arrays, restore_cost
from gcl.ioc.demo_density import fit_demo_density
from gcl.ioc.errors import UnboundedObjectiveError
from gcl.ioc.objective import ObjectiveTerms, ioc_objective, log_fusion_weights
from gcl.ioc.regularisers import g_lcr, g_mono
from gcl.ioc.sample_store import SampleStore, stores_from_arrays, stores_to_arrays
from gcl.ioc.settings import IOCSettings
from gcl.optim import Adam
from gcl.policy import LinearGaussianController

_STATE_VERSION = 3

Batches = dict[int, tuple[np.ndarray, np.ndarray]]  # condition -> (demo indices, sample indices)


def _check_conditions(demo_conditions: np.ndarray | None, n: int) -> np.ndarray:
    """(N,) int64 condition labels of the demos (None: all condition 0)."""
    if demo_conditions is None:
        return np.zeros(n, dtype=np.int64)
    labels = np.asarray(demo_conditions)
    integral = np.issubdtype(labels.dtype, np.integer) or (
        np.issubdtype(labels.dtype, np.floating) and bool(np.all(labels == np.round(labels))))
    if labels.shape != (n,) or not integral:
        raise UserError(f"demos: conditions: expected {n} integer condition labels (one per demo), "
                        f"got shape {labels.shape} of {labels.dtype}")
    return labels.astype(np.int64)


class CostLearner:
    """Learns one c_θ from demos (N, T, dX)/(N, T, dU) of one or more conditions and background
    samples added with their sampler and condition.

    With conditions (initial states) c, p(τ|c) = exp(−c_θ(τ))/Z_c and the loss is
    Σ_c w_c [1/N_c Σ_{demos(c)} c_θ(τ_i) + log Z_c], w_c = 1/(conditions in the batch): each
    condition's partition function is estimated from its own samples and demos with its own fusion
    weights (paper §4.1, §4.3; one cost for every condition as in §6).
    """

    def __init__(self, cost: Cost, demo_X: np.ndarray, demo_U: np.ndarray, settings: IOCSettings,
                 demo_conditions: np.ndarray | None = None, *, seed: int = 0, progress: bool = False) -> None:
        demo_X, demo_U = check_trajectories(demo_X, demo_U, "demos", cost.dX, cost.dU)
        labels = _check_conditions(demo_conditions, demo_X.shape[0])
        if settings.normalise_inputs and not cost.normaliser.is_fitted:
            cost.fit_normaliser(demo_X, settings.std_floor)
        stores = {}
        for c in np.unique(labels).tolist():
            X, U = demo_X[labels == c], demo_U[labels == c]
            stores[int(c)] = SampleStore(X, U, fit_demo_density(X, U, settings.demo_density_ridge))
        self._setup(cost, stores, settings, np.random.default_rng(seed), steps_done=0, progress=progress)

    def _setup(self, cost: Cost, stores: dict[int, SampleStore], settings: IOCSettings, rng: np.random.Generator,
               steps_done: int, progress: bool = False) -> None:
        self.cost, self.stores, self.settings, self.rng = cost, stores, settings, rng
        self.progress = progress
        self.steps_done = steps_done
        self.optimizer = Adam(cost.parameters(), lr=settings.learning_rate)
        self._demo_X = {c: torch.from_numpy(st.demo_X) for c, st in stores.items()}
        self._demo_U = {c: torch.from_numpy(st.demo_U) for c, st in stores.items()}
        self._samp_X: dict[int, torch.Tensor] = {}
        self._samp_U: dict[int, torch.Tensor] = {}
        for c in stores:
            self._refresh_sample_tensors(c)
        T, dX, dU = self._horizon, cost.dX, cost.dU
        self.unbounded_threshold = (settings.unbounded_threshold if settings.unbounded_threshold is not None
                                    else 20.0 * T * (dX + dU))

    def _refresh_sample_tensors(self, condition: int) -> None:
        self._samp_X[condition] = torch.from_numpy(self.stores[condition].X)
        self._samp_U[condition] = torch.from_numpy(self.stores[condition].U)

    # -- data ---------------------------------------------------------------------------------------
    @property
    def _horizon(self) -> int:
        return int(next(iter(self.stores.values())).demo_X.shape[1])

    @property
    def conditions(self) -> list[int]:
        """The condition labels of the demos, sorted."""
        return sorted(self.stores)

    @property
    def store(self) -> SampleStore:
        """The store of a single-condition learner (with several conditions use ``stores[c]``)."""
        if len(self.stores) != 1:
            raise UserError(f"ioc: store: the learner has conditions {self.conditions}; use stores[condition]")
        return next(iter(self.stores.values()))

    @property
    def num_samples(self) -> int:
        return sum(st.num_samples for st in self.stores.values())

    @property
    def num_demos(self) -> int:
        return sum(int(st.demo_X.shape[0]) for st in self.stores.values())

    @property
    def samplers(self) -> list[LinearGaussianController]:
        """Every condition's sampling distributions, conditions in label order."""
        return [q for c in self.conditions for q in self.stores[c].samplers]

    def add_samples(self, X: np.ndarray, U: np.ndarray, controller: LinearGaussianController,
                    condition: int = 0) -> None:
        """Append trajectories drawn from ``controller`` on ``condition`` to D_samp (Algorithm 1, line 4).

        RelEnt and PI-IRL accept samples only from each condition's first sampling controller (a
        fixed sampling distribution per condition, paper §6.1).
        """
        T, dX, dU = self._horizon, self.cost.dX, self.cost.dU
        X, U = check_trajectories(X, U, "samples", dX, dU, T)
        if (controller.horizon, controller.dX, controller.dU) != (T, dX, dU):
            raise UserError(f"samples: controller: shape (T={controller.horizon}, dX={controller.dX}, "
                            f"dU={controller.dU}) does not match the demos (T={T}, dX={dX}, dU={dU})")
        store = self.stores.get(int(condition))
        if store is None:
            raise UserError(f"samples: condition {condition}: no demos of this condition "
                            f"(demo conditions: {self.conditions})")
        if self.settings.fixed_sampler and store.samplers and store.sampler_index(controller) is None:
            raise UserError(f"samples: controller: method {self.settings.method!r} uses one fixed sampling "
                            f"distribution per condition and accepts samples of condition {condition} only "
                            f"from its first controller")
        store.add(X, U, controller)
        self._refresh_sample_tensors(int(condition))

    # -- objective ----------------------------------------------------------------------------------
    def _background_log_weights(self, demo_idx: np.ndarray, sample_idx: np.ndarray,
                                condition: int | None = None) -> np.ndarray:
        """log ẑ of one condition's background batch (its demos first, then its samples)."""
        s = self.settings
        store = self.store if condition is None else self.stores[condition]
        n_demo = len(demo_idx) if s.demos_in_background else 0
        B = n_demo + len(sample_idx)
        if not s.importance_weights:
            return np.full(B, -np.log(B))
        log_q = store.sample_log_q[sample_idx]
        if s.demos_in_background:
            log_q = np.concatenate([store.demo_log_q[demo_idx], log_q])
        log_mix = store.mixture_log_weights(len(demo_idx), len(sample_idx), s.demos_in_background)
        return log_fusion_weights(log_q, log_mix)

    def batch_objective(self, demo_idx: np.ndarray, sample_idx: np.ndarray) -> tuple[torch.Tensor, dict[str, float]]:
        """:meth:`objective` of a single-condition learner on one demo batch and one sample batch."""
        self.store  # noqa: B018 — raises with several conditions
        return self.objective({self.conditions[0]: (demo_idx, sample_idx)})

    def objective(self, batches: Batches) -> tuple[torch.Tensor, dict[str, float]]:
        """Regularised IOC loss on a demo batch and a sample batch per condition (Algorithm 2, lines
        2–5): Σ_c w_c L_c(θ) + regularisers, one network pass for all conditions.

        Returns the scalar loss (with graph) and its parts: ioc, lcr, mono, log_partition, ess (means
        over conditions) and, with several conditions, ioc.<c>, log_partition.<c>, ess.<c>.
        """
        s = self.settings
        labels = sorted(batches)
        if not labels:
            raise UserError("ioc: batches: no condition in the batch")
        demo_idx = [batches[c][0] for c in labels]
        sample_idx = [batches[c][1] for c in labels]
        X = torch.cat([self._demo_X[c][i] for c, i in zip(labels, demo_idx)] +
                      [self._samp_X[c][i] for c, i in zip(labels, sample_idx)])
        U = torch.cat([self._demo_U[c][i] for c, i in zip(labels, demo_idx)] +
                      [self._samp_U[c][i] for c, i in zip(labels, sample_idx)])
        step_costs, state_costs = self.cost.step_and_state_costs(X, U)
        traj_cost = step_costs.sum(-1)
        if s.start_relative:  # T c_θ(x_1) is a constant of the start, which no controller changes
            traj_cost = traj_cost - state_costs.shape[-1] * state_costs[:, 0]
        n_demo = sum(len(i) for i in demo_idx)
        demo_end = np.cumsum([len(i) for i in demo_idx])
        samp_end = n_demo + np.cumsum([len(i) for i in sample_idx])
        w_c = 1.0 / len(labels)
        ioc = torch.zeros((), dtype=DTYPE)
        per: dict[str, list[float]] = {"log_partition": [], "ess": [], "ioc": []}
        for k, c in enumerate(labels):
            demo_cost = traj_cost[demo_end[k] - len(demo_idx[k]):demo_end[k]]
            samp_cost = traj_cost[samp_end[k] - len(sample_idx[k]):samp_end[k]]
            background = torch.cat([demo_cost, samp_cost]) if s.demos_in_background else samp_cost
            log_w = torch.from_numpy(self._background_log_weights(demo_idx[k], sample_idx[k], c))
            terms: ObjectiveTerms = ioc_objective(demo_cost, background, log_w)
            ioc = w_c * terms.ioc if k == 0 else ioc + w_c * terms.ioc
            for key, v in (("log_partition", terms.log_partition), ("ess", terms.ess),
                           ("ioc", float(terms.ioc.detach()))):
                per[key].append(v)
        loss = ioc
        parts = {"ioc": float(ioc.detach()), "log_partition": float(np.mean(per["log_partition"])),
                 "ess": float(np.mean(per["ess"])), "lcr": 0.0, "mono": 0.0}
        if len(self.stores) > 1:
            for key, values in per.items():
                parts.update({f"{key}.{c}": v for c, v in zip(labels, values)})
        if s.lcr_weight > 0:
            lcr = g_lcr(state_costs).mean()
            loss = loss + s.lcr_weight * lcr
            parts["lcr"] = float(lcr.detach())
        if s.mono_weight > 0:
            mono = g_mono(state_costs[:n_demo], s.mono_margin).mean()
            loss = loss + s.mono_weight * mono
            parts["mono"] = float(mono.detach())
        parts["loss"] = float(loss.detach())
        return loss, parts

    def _draw_batch(self) -> Batches:
        """Per condition with samples (label order): a demo batch, then a sample batch (Algorithm 2, lines 2–3)."""
        s = self.settings
        batches: Batches = {}
        for c in self.conditions:
            N, M = int(self.stores[c].demo_X.shape[0]), self.stores[c].num_samples
            if M == 0:
                continue
            bd = N if s.demo_batch_size == 0 else min(s.demo_batch_size, N)
            bs = M if s.sample_batch_size == 0 else min(s.sample_batch_size, M)
            batches[c] = (self.rng.choice(N, size=bd, replace=False), self.rng.choice(M, size=bs, replace=False))
        return batches

    def _check_bounded(self, parts: dict[str, float]) -> None:
        ioc = parts["ioc"]
        if not np.isfinite(ioc) or ioc < -self.unbounded_threshold:
            hint = (" (demos_in_background is off: without the demos in the background batch the "
                    "sample-based objective is unbounded, paper §4.3; turn it on)"
                    if not self.settings.demos_in_background else
                    " (lower the learning rate or add samples from broader sampling distributions)")
            raise UnboundedObjectiveError(
                f"ioc: step {self.steps_done}: loss: the IOC objective diverged to −∞ "
                f"(L = {ioc:.4g} < −{self.unbounded_threshold:.4g}){hint}")

    def update(self, steps: int) -> dict[str, float]:
        """``steps`` Adam steps of Algorithm 2; returns mean loss parts over the steps and the last loss."""
        if self.num_samples == 0:
            raise UserError("ioc: samples: no background samples; call add_samples before update")
        if steps < 1:
            raise UserError(f"ioc: steps: must be >= 1, got {steps}")
        totals: dict[str, float] = {}
        parts: dict[str, float] = {}
        bar = tqdm(range(steps), desc="cost", file=sys.stderr, leave=False, mininterval=1.0,
                   disable=not self.progress or steps < 200)
        for _ in bar:
            loss, parts = self.objective(self._draw_batch())
            self._check_bounded(parts)
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if not all(bool(torch.isfinite(p.grad).all()) for p in self.cost.parameters() if p.grad is not None):
                raise UnboundedObjectiveError(f"ioc: step {self.steps_done}: gradient: not finite "
                                              f"(L = {parts['ioc']:.4g}); lower the learning rate")
            self.optimizer.step()
            self.steps_done += 1
            for k, v in parts.items():
                totals[k] = totals.get(k, 0.0) + v
        out = {k: v / steps for k, v in totals.items()}
        out.update(final_loss=parts["loss"], steps=float(self.steps_done), samples=float(self.num_samples),
                   samplers=float(len(self.samplers)))
        return out

    # -- state --------------------------------------------------------------------------------------
    def state_arrays(self) -> dict[str, torch.Tensor]:
        """Cost weights, Adam state, stored samples, samplers and log q caches, as tensors (safetensors)."""
        out = {f"cost.{k}": v for k, v in cost_state_arrays(self.cost).items()}
        params = list(self.cost.parameters())
        for i, p in enumerate(params):
            for k, v in self.optimizer.state.get(p, {}).items():
                out[f"adam.{i}.{k}"] = v.detach().clone().contiguous()
        out.update({k: torch.from_numpy(np.ascontiguousarray(v)).clone()
                    for k, v in stores_to_arrays(self.stores).items()})
        return out

    def state_json(self) -> dict[str, Any]:
        """JSON-able metadata: settings, cost architecture, rng state, step count, condition labels
        and each condition's number of samplers."""
        return {"version": _STATE_VERSION, "gcl_version": gcl.__version__, "settings": config.to_dict(self.settings),
                "cost": self.cost.spec(), "rng": self.rng.bit_generator.state, "steps_done": self.steps_done,
                "conditions": self.conditions, "num_samplers": [len(self.stores[c].samplers) for c in self.conditions]}

    @classmethod
    def restore(cls, arrays: dict[str, torch.Tensor], meta: dict[str, Any]) -> "CostLearner":
        """Inverse of (:meth:`state_arrays`, :meth:`state_json`); continues bit for bit."""
        if meta.get("version") != _STATE_VERSION:
            raise UserError(f"learner state: version: expected {_STATE_VERSION}, got {meta.get('version')}")
        try:
            settings = config.build(IOCSettings, meta["settings"], "learner state: settings")
            cost = restore_cost({k[5:]: v for k, v in arrays.items() if k.startswith("cost.")}, meta["cost"])
            conditions, counts = list(meta["conditions"]), list(meta["num_samplers"])
            if len(conditions) != len(counts):
                raise UserError(f"learner state: num_samplers: {len(counts)} counts for {len(conditions)} conditions")
            num_samplers = {int(c): int(n) for c, n in zip(conditions, counts)}
            stores = stores_from_arrays({k: v.numpy() for k, v in arrays.items()
                                         if not k.startswith(("cost.", "adam."))}, num_samplers)
            rng = np.random.default_rng()
            rng.bit_generator.state = meta["rng"]
            steps_done = int(meta["steps_done"])
        except KeyError as e:
            raise UserError(f"learner state: {e.args[0]}: missing") from None
        learner = cls.__new__(cls)
        learner._setup(cost, stores, settings, rng, steps_done)
        state: dict[int, dict[str, torch.Tensor]] = {}
        for key, v in arrays.items():
            if key.startswith("adam."):
                _, i, name = key.split(".", 2)
                state.setdefault(int(i), {})[name] = v.clone()
        if state:
            opt_state = learner.optimizer.state_dict()
            opt_state["state"] = {i: {k: (v.to(DTYPE) if k != "step" else v) for k, v in d.items()}
                                  for i, d in state.items()}
            try:
                learner.optimizer.load_state_dict(opt_state)
            except (ValueError, KeyError) as e:
                raise UserError(f"learner state: adam: {e}") from None
        return learner
