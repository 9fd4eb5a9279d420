"""The cost learner: nonlinear IOC with stochastic gradients (paper Algorithm 2, §4.3, §5, §6.1).

One objective for three methods: GCL (fusion importance weights over every sampler), RelEnt IRL
(importance weights, one fixed sampler) and PI-IRL (no importance weights, one fixed sampler).
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

import gcl
from gcl.errors import UserError
from gcl.ioc.costs import DTYPE, Cost, cost_state_arrays, restore_cost
from gcl.ioc.demo_density import fit_demo_density
from gcl.ioc.errors import UnboundedObjectiveError
from gcl.ioc.objective import ObjectiveTerms, ioc_objective, log_fusion_weights
from gcl.ioc.regularisers import g_lcr, g_mono
from gcl.ioc.sample_store import SampleStore
from gcl.ioc.settings import IOCSettings
from gcl.ioc.validation import check_trajectories
from gcl.policy import LinearGaussianController

_STATE_VERSION = 1


class CostLearner:
    """Learns c_θ from demos (N, T, dX)/(N, T, dU) and background samples added with their sampler."""

    def __init__(self, cost: Cost, demo_X: np.ndarray, demo_U: np.ndarray, settings: IOCSettings) -> None:
        demo_X, demo_U = check_trajectories(demo_X, demo_U, "demos", cost.dX, cost.dU)
        if settings.normalise_inputs and not cost.normaliser.is_fitted:
            cost.normaliser.fit(demo_X, settings.std_floor)
        store = SampleStore(demo_X, demo_U, fit_demo_density(demo_X, demo_U, settings.demo_density_ridge))
        self._setup(cost, store, settings, np.random.default_rng(settings.seed), steps_done=0)

    def _setup(self, cost: Cost, store: SampleStore, settings: IOCSettings, rng: np.random.Generator,
               steps_done: int) -> None:
        self.cost, self.store, self.settings, self.rng = cost, store, settings, rng
        self.steps_done = steps_done
        self.optimizer = torch.optim.Adam(cost.parameters(), lr=settings.learning_rate)
        self._demo_X = torch.from_numpy(store.demo_X)
        self._demo_U = torch.from_numpy(store.demo_U)
        self._refresh_sample_tensors()
        T, dX, dU = store.demo_X.shape[1], cost.dX, cost.dU
        self.unbounded_threshold = (settings.unbounded_threshold if settings.unbounded_threshold is not None
                                    else 20.0 * T * (dX + dU))

    def _refresh_sample_tensors(self) -> None:
        self._samp_X = torch.from_numpy(self.store.X)
        self._samp_U = torch.from_numpy(self.store.U)

    # -- data ---------------------------------------------------------------------------------------
    @property
    def num_samples(self) -> int:
        return self.store.num_samples

    @property
    def num_demos(self) -> int:
        return int(self.store.demo_X.shape[0])

    @property
    def samplers(self) -> list[LinearGaussianController]:
        return list(self.store.samplers)

    def add_samples(self, X: np.ndarray, U: np.ndarray, controller: LinearGaussianController) -> None:
        """Append trajectories drawn from ``controller`` to D_samp (Algorithm 1, line 4).

        RelEnt and PI-IRL accept samples only from their first sampling controller (a fixed
        sampling distribution, paper §6.1).
        """
        T, dX, dU = self.store.demo_X.shape[1], self.cost.dX, self.cost.dU
        X, U = check_trajectories(X, U, "samples", dX, dU, T)
        if (controller.horizon, controller.dX, controller.dU) != (T, dX, dU):
            raise UserError(f"samples: controller: shape (T={controller.horizon}, dX={controller.dX}, "
                            f"dU={controller.dU}) does not match the demos (T={T}, dX={dX}, dU={dU})")
        if self.settings.fixed_sampler and self.store.samplers and self.store.sampler_index(controller) is None:
            raise UserError(f"samples: controller: method {self.settings.method!r} uses one fixed sampling "
                            f"distribution and accepts samples only from its first controller")
        self.store.add(X, U, controller)
        self._refresh_sample_tensors()

    # -- objective ----------------------------------------------------------------------------------
    def _background_log_weights(self, demo_idx: np.ndarray, sample_idx: np.ndarray) -> np.ndarray:
        s, store = self.settings, self.store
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
        """Regularised IOC loss on a demo batch and a sample batch (Algorithm 2, lines 2–5).

        Returns the scalar loss (with graph) and its parts: ioc, lcr, mono, log_partition, ess.
        """
        s = self.settings
        X = torch.cat([self._demo_X[demo_idx], self._samp_X[sample_idx]])
        U = torch.cat([self._demo_U[demo_idx], self._samp_U[sample_idx]])
        step_costs, state_costs = self.cost.step_and_state_costs(X, U)
        traj_cost = step_costs.sum(-1)
        n_demo = len(demo_idx)
        demo_cost = traj_cost[:n_demo]
        background = traj_cost if s.demos_in_background else traj_cost[n_demo:]
        log_w = torch.from_numpy(self._background_log_weights(demo_idx, sample_idx))
        terms: ObjectiveTerms = ioc_objective(demo_cost, background, log_w)
        loss = terms.ioc
        parts = {"ioc": float(terms.ioc.detach()), "log_partition": terms.log_partition, "ess": terms.ess,
                 "lcr": 0.0, "mono": 0.0}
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

    def _draw_batch(self) -> tuple[np.ndarray, np.ndarray]:
        s = self.settings
        N, M = self.num_demos, self.num_samples
        bd = N if s.demo_batch_size == 0 else min(s.demo_batch_size, N)
        bs = M if s.sample_batch_size == 0 else min(s.sample_batch_size, M)
        return self.rng.choice(N, size=bd, replace=False), self.rng.choice(M, size=bs, replace=False)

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
                   disable=not self.settings.progress or steps < 200)
        for _ in bar:
            demo_idx, sample_idx = self._draw_batch()
            loss, parts = self.batch_objective(demo_idx, sample_idx)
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
                   samplers=float(len(self.store.samplers)))
        return out

    # -- state --------------------------------------------------------------------------------------
    def state_arrays(self) -> dict[str, torch.Tensor]:
        """Cost weights, Adam state, stored samples, samplers and log q caches, as tensors (safetensors)."""
        out = {f"cost.{k}": v for k, v in cost_state_arrays(self.cost).items()}
        params = list(self.cost.parameters())
        for i, p in enumerate(params):
            for k, v in self.optimizer.state.get(p, {}).items():
                out[f"adam.{i}.{k}"] = v.detach().clone().contiguous()
        out.update({k: torch.from_numpy(np.ascontiguousarray(v)).clone() for k, v in self.store.to_arrays().items()})
        return out

    def state_json(self) -> dict[str, Any]:
        """JSON-able metadata: settings, cost architecture, rng state, step count."""
        return {"version": _STATE_VERSION, "gcl_version": gcl.__version__, "settings": self.settings.to_json(),
                "cost": self.cost.spec(), "rng": self.rng.bit_generator.state, "steps_done": self.steps_done,
                "num_samplers": len(self.store.samplers)}

    @classmethod
    def restore(cls, arrays: dict[str, torch.Tensor], meta: dict[str, Any]) -> "CostLearner":
        """Inverse of (:meth:`state_arrays`, :meth:`state_json`); continues bit for bit."""
        if meta.get("version") != _STATE_VERSION:
            raise UserError(f"learner state: version: expected {_STATE_VERSION}, got {meta.get('version')}")
        try:
            settings = IOCSettings.from_json(meta["settings"])
            cost = restore_cost({k[5:]: v for k, v in arrays.items() if k.startswith("cost.")}, meta["cost"])
            store = SampleStore.from_arrays({k: v.numpy() for k, v in arrays.items()
                                             if not k.startswith(("cost.", "adam."))}, int(meta["num_samplers"]))
            rng = np.random.default_rng()
            rng.bit_generator.state = meta["rng"]
            steps_done = int(meta["steps_done"])
        except KeyError as e:
            raise UserError(f"learner state: {e.args[0]}: missing") from None
        learner = cls.__new__(cls)
        learner._setup(cost, store, settings, rng, steps_done)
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
