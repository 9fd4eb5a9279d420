"""The global policy π_θ(u_t | o_t) of guided policy search, trained by mirror-descent GPS
(Montgomery & Levine 2016; the paper's §4.2 and §7; cbfinn/gps ``algorithm_mdgps`` and ``policy_opt``).

π_θ(u|o) = N(μ_θ(o), Σ_π): a small MLP mean on the observation o_t = z_t (the task state and, with
vision, the feature points and their velocities) and, optionally, the phase t/T; a covariance shared
by all states, the inverse of the mean precision of the controllers it is fitted to (gps's
``policy_opt`` keeps the same). Each GPS iteration has two steps:

- **C-step**: each condition's q_k is improved under the cost with KL(q ‖ π̄_θ) ≤ ε, where π̄_θ is
  π_θ linearised about that condition's samples (:meth:`GlobalPolicy.linearize`);
- **S-step** (:meth:`GlobalPolicy.fit`): π_θ is regressed onto the improved controllers' action
  distributions at the sampled states, each residual weighted by the controller's precision
  Σ_t⁻¹ (the KL of the policy's mean to q's, up to constants):
  ℓ(θ) = 1/N Σ_{i,t} (μ_θ(o_{i,t}) − μ_q(z_{i,t}))ᵀ Σ_{q,t}⁻¹ (μ_θ(o_{i,t}) − μ_q(z_{i,t})).

With ``demo_weight`` λ > 0 the S-step also regresses μ_θ onto the demos' actions at their states, each
pair weighted by λ times the samples' mean precision Λ̄, a behaviour-cloning term beside the MDGPS one:
ℓ(θ) + λ/N · Σ_{d,t} (μ_θ(o_{d,t}) − u_{d,t})ᵀ Λ̄ (μ_θ(o_{d,t}) − u_{d,t}), the sum over every pair, samples'
and demos', divided by their total count N.

The S-step uses only the samples the controllers were improved from: π_θ costs no rollouts of its own.
Everything is deterministic given the seed: weights from a seeded torch generator, minibatches from
a numpy generator seeded by (seed, update count).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from gcl import config
from gcl.errors import UserError
from gcl.optim import Adam
from gcl.policy.controller import LinearGaussianController
from gcl.policy.gps_settings import GlobalPolicySettings


def _init_linear(layer: torch.nn.Linear, generator: torch.Generator) -> None:
    bound = 1.0 / math.sqrt(layer.in_features)
    with torch.no_grad():
        layer.weight.uniform_(-bound, bound, generator=generator)
        layer.bias.uniform_(-bound, bound, generator=generator)


class GlobalPolicy:
    """π_θ(u|o) on observations of size ``dZ`` with ``dU`` actions over horizon ``T``."""

    def __init__(self, dZ: int, dU: int, T: int, settings: GlobalPolicySettings | None = None,
                 seed: int = 0, action_low: np.ndarray | None = None, action_high: np.ndarray | None = None) -> None:
        self.settings = settings if settings is not None else GlobalPolicySettings()
        self.dZ, self.dU, self.T, self.seed = int(dZ), int(dU), int(T), int(seed)
        # the S-step's targets are the actions the simulator applies: clipped to the action bounds
        self.action_low = None if action_low is None else np.asarray(action_low, dtype=np.float64).reshape(self.dU)
        self.action_high = None if action_high is None else np.asarray(action_high, dtype=np.float64).reshape(self.dU)
        s = self.settings
        generator = torch.Generator().manual_seed(self.seed)
        widths = [self.dZ + int(s.time_input), *s.hidden, self.dU]
        self.layers = [torch.nn.Linear(a, b, dtype=torch.float64) for a, b in zip(widths[:-1], widths[1:])]
        for layer in self.layers:
            _init_linear(layer, generator)
        self.params = [p for layer in self.layers for p in layer.parameters()]
        self.optimizer = Adam(self.params, lr=s.learning_rate, weight_decay=s.weight_decay)
        # input and output scaling, fixed at the first S-step (gps's policy_opt fixes its scale and bias
        # there too), so later steps keep optimising one function
        self.z_mean = np.zeros(self.dZ)
        self.z_scale = np.ones(self.dZ)
        self.u_mean = np.zeros(self.dU)
        self.u_scale = np.ones(self.dU)
        self.cov = np.eye(self.dU)
        self.updates = 0

    @property
    def fitted(self) -> bool:
        """Whether an S-step has run (before it, π_θ is its random initialisation)."""
        return self.updates > 0

    # ---- the network ------------------------------------------------------------------------------

    def _inputs(self, Z: np.ndarray, t: np.ndarray) -> torch.Tensor:
        z = (np.asarray(Z, dtype=np.float64) - self.z_mean) / self.z_scale
        if self.settings.time_input:
            z = np.concatenate([z, (np.asarray(t, dtype=np.float64) / max(1, self.T - 1))[:, None]], axis=1)
        return torch.from_numpy(np.ascontiguousarray(z))

    def _forward(self, h: torch.Tensor) -> torch.Tensor:
        for layer in self.layers[:-1]:
            h = torch.tanh(layer(h))
        return self.layers[-1](h)

    def mean(self, Z: np.ndarray, t: np.ndarray | int) -> np.ndarray:
        """μ_θ(o, t) for observations Z (N, dZ) at steps t ((N,) or one int): (N, dU)."""
        Z = np.atleast_2d(np.asarray(Z, dtype=np.float64))
        t = np.broadcast_to(np.asarray(t, dtype=np.float64), (Z.shape[0],))
        with torch.no_grad():
            out = self._forward(self._inputs(Z, t)).numpy()
        return out * self.u_scale + self.u_mean

    def act(self, t: int, z: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        """u_t = μ_θ(z_t, t) (+ chol(Σ_π) ε with ε ~ N(0, I) given as ``noise``)."""
        u = self.mean(np.asarray(z, dtype=np.float64)[None], int(t))[0]
        if noise is not None:
            u = u + np.linalg.cholesky(self.cov) @ np.asarray(noise, dtype=np.float64)
        return u

    def jacobian(self, Z: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """μ_θ and ∂μ_θ/∂z at each (z, t): (N, dU) and (N, dU, dZ), by the chain rule through the tanh layers."""
        Z = np.atleast_2d(np.asarray(Z, dtype=np.float64))
        with torch.no_grad():
            h = self._inputs(Z, t)
            n = h.shape[0]
            J = torch.zeros(n, h.shape[1], self.dZ, dtype=torch.float64)
            J[:, : self.dZ, :] = torch.diag(torch.from_numpy(1.0 / self.z_scale))  # d(normalised z)/dz
            for layer in self.layers[:-1]:
                h = torch.tanh(layer(h))
                J = (1.0 - h * h)[:, :, None] * torch.einsum("oi,nid->nod", layer.weight, J)
            out = self.layers[-1](h)
            J = torch.einsum("oi,nid->nod", self.layers[-1].weight, J)
        scale = self.u_scale
        return out.numpy() * scale + self.u_mean, J.numpy() * scale[None, :, None]

    # ---- MDGPS ------------------------------------------------------------------------------------

    def linearize(self, Z: np.ndarray) -> LinearGaussianController:
        """π̄_θ about samples Z (M, T, dZ): per step t, K_t = the mean Jacobian ∂μ_θ/∂z over the samples,
        k_t = mean μ_θ − K_t mean z, Σ_t = Σ_π (the reference of the C-step's KL constraint)."""
        Z = np.asarray(Z, dtype=np.float64)
        if Z.ndim != 3 or Z.shape[1:] != (self.T, self.dZ):
            raise UserError(f"global policy: samples: expected shape (M, {self.T}, {self.dZ}), got {Z.shape}")
        M, T, dZ = Z.shape
        t = np.tile(np.arange(T), M)
        mu, J = self.jacobian(Z.reshape(M * T, dZ), t)
        mu, J = mu.reshape(M, T, self.dU), J.reshape(M, T, self.dU, dZ)
        K = J.mean(axis=0)
        k = mu.mean(axis=0) - np.einsum("tud,td->tu", K, Z.mean(axis=0))
        return LinearGaussianController(K, k, np.broadcast_to(self.cov, (T, self.dU, self.dU)).copy())

    def fit(self, Z: np.ndarray, controllers: list[LinearGaussianController],
            samples_of: list[int], demos: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, float]:
        """The S-step: regress μ_θ onto each controller's mean at its samples, precision-weighted.

        ``Z`` (N, T, dZ) holds every sample; ``samples_of[i]`` is the index into ``controllers`` of the
        controller whose action distribution sample i's states are regressed on. ``demos`` (Z_d, U_d):
        the demos' states and actions, regressed on too when ``demo_weight`` > 0. Returns the loss
        before and after."""
        Z = np.asarray(Z, dtype=np.float64)
        N, T, dZ = Z.shape
        if (T, dZ) != (self.T, self.dZ) or len(samples_of) != N:
            raise UserError(f"global policy: samples: expected (N, {self.T}, {self.dZ}) with one controller "
                            f"index each, got {Z.shape} and {len(samples_of)}")
        targets = np.stack([controllers[c].k + np.einsum("tux,tx->tu", controllers[c].K, Z[i])
                            for i, c in enumerate(samples_of)])  # (N, T, dU)
        precision = np.stack([controllers[c].inv_cov for c in samples_of])  # (N, T, dU, dU)
        mean_precision = precision.reshape(-1, self.dU, self.dU).mean(axis=0)
        weight = float(self.settings.demo_weight)
        if demos is not None and weight > 0:
            Zd, Ud = (np.asarray(a, dtype=np.float64) for a in demos)
            if Zd.ndim != 3 or Zd.shape[1:] != (self.T, self.dZ) or Ud.shape != Zd.shape[:2] + (self.dU,):
                raise UserError(f"global policy: demos: expected Z (N, {self.T}, {self.dZ}) and U (N, {self.T}, "
                                f"{self.dU}), got {Zd.shape} and {Ud.shape}")
            Z = np.concatenate([Z, Zd])
            targets = np.concatenate([targets, Ud])
            precision = np.concatenate([precision, np.broadcast_to(weight * mean_precision, Ud.shape[:2] +
                                                                   (self.dU, self.dU))])
        return self.regress(Z, targets, precision, policy_precision=mean_precision)

    def fit_actions(self, Z: np.ndarray, U: np.ndarray) -> dict[str, float]:
        """Behaviour cloning with the same network and optimiser: μ_θ regressed onto actions U (N, T, dU)
        taken at states Z (N, T, dZ), unweighted (the demos carry no precision)."""
        Z, U = np.asarray(Z, dtype=np.float64), np.asarray(U, dtype=np.float64)
        if Z.ndim != 3 or Z.shape[1:] != (self.T, self.dZ) or U.shape != Z.shape[:2] + (self.dU,):
            raise UserError(f"behaviour cloning: demos: expected Z (N, {self.T}, {self.dZ}) and U (N, {self.T}, "
                            f"{self.dU}), got {Z.shape} and {U.shape}")
        return self.regress(Z, U, np.broadcast_to(np.eye(self.dU), Z.shape[:2] + (self.dU, self.dU)))

    def regress(self, Z: np.ndarray, targets: np.ndarray, precision: np.ndarray,
                policy_precision: np.ndarray | None = None) -> dict[str, float]:
        """``steps`` Adam steps on ℓ(θ) = mean (μ_θ(z,t) − u*)ᵀ Λ (μ_θ(z,t) − u*) over every (sample, t);
        Σ_π becomes the inverse of ``policy_precision`` (default: the mean Λ). Returns the full-batch
        loss before and after."""
        N, T, dZ = Z.shape
        Zf, Uf = Z.reshape(N * T, dZ), np.asarray(targets, dtype=np.float64).reshape(N * T, self.dU)
        if self.action_low is not None and self.action_high is not None:
            Uf = np.clip(Uf, self.action_low, self.action_high)
        Pf = np.asarray(precision, dtype=np.float64).reshape(N * T, self.dU, self.dU)
        tf = np.tile(np.arange(T), N)
        if not self.fitted:
            # a state dimension that q_0's samples barely vary (a velocity at rest) is scaled as if it
            # spread over 1e-3 of the largest one, so later states do not blow up its input
            spread = Zf.std(axis=0)
            self.z_mean, self.z_scale = Zf.mean(axis=0), np.maximum(spread, 1e-3 * max(float(spread.max()), 1e-6))
            # q_0's actions can be nearly constant: their spread is floored at 5 % of the action range
            floor = 1e-6 if self.action_low is None or self.action_high is None else \
                0.05 * (self.action_high - self.action_low)
            self.u_mean, self.u_scale = Uf.mean(axis=0), np.maximum(Uf.std(axis=0), np.maximum(floor, 1e-6))
        # the residual is taken in output units, so the precision is rescaled to them; its overall
        # size is normalised (mean trace dU) so the learning rate means the same on every task
        Pn = Pf * self.u_scale[None, :, None] * self.u_scale[None, None, :]
        Pn = Pn / max(float(np.mean(np.trace(Pn, axis1=1, axis2=2))) / self.dU, 1e-12)
        X = self._inputs(Zf, tf)
        Y = torch.from_numpy((Uf - self.u_mean) / self.u_scale)
        P = torch.from_numpy(np.ascontiguousarray(Pn))

        def loss_of(idx: torch.Tensor | slice) -> torch.Tensor:
            r = self._forward(X[idx]) - Y[idx]
            return torch.einsum("ni,nij,nj->n", r, P[idx], r).mean()

        with torch.no_grad():
            before = float(loss_of(slice(None)))
        rng = np.random.default_rng([self.seed, self.updates])
        s = self.settings
        batch = min(s.batch_size, N * T)
        for _ in range(s.steps):
            idx = torch.from_numpy(rng.choice(N * T, size=batch, replace=False))
            self.optimizer.zero_grad(set_to_none=True)
            loss = loss_of(idx)
            loss.backward()
            self.optimizer.step()
        with torch.no_grad():
            after = float(loss_of(slice(None)))
        # Σ_π = (mean controller precision)⁻¹ over the samples' steps (gps: 1 / mean precision)
        self.cov = np.linalg.inv(Pf.mean(axis=0) if policy_precision is None else policy_precision)
        self.cov = 0.5 * (self.cov + self.cov.T)
        self.updates += 1
        return {"loss_before": before, "loss": after}

    # ---- exact state -------------------------------------------------------------------------------

    def state_arrays(self) -> dict[str, np.ndarray]:
        """Weights, Adam moments, scaling and Σ_π (safetensors), from which :meth:`restore` continues exactly."""
        out: dict[str, np.ndarray] = {}
        for i, layer in enumerate(self.layers):
            out[f"layer{i}.weight"] = layer.weight.detach().numpy().copy()
            out[f"layer{i}.bias"] = layer.bias.detach().numpy().copy()
        for j, p in enumerate(self.params):
            st = self.optimizer.state.get(p)
            if st:
                out[f"adam{j}.exp_avg"] = st["exp_avg"].numpy().copy()
                out[f"adam{j}.exp_avg_sq"] = st["exp_avg_sq"].numpy().copy()
                out[f"adam{j}.step"] = np.array([float(st["step"])])
        out |= {"z_mean": self.z_mean, "z_scale": self.z_scale, "u_mean": self.u_mean, "u_scale": self.u_scale,
                "cov": self.cov}
        return out

    def state_json(self) -> dict[str, Any]:
        """The architecture and counters: what :meth:`restore` needs besides the arrays."""
        return {"dZ": self.dZ, "dU": self.dU, "T": self.T, "seed": self.seed, "updates": self.updates,
                "settings": config.to_dict(self.settings),
                "action_low": None if self.action_low is None else [float(v) for v in self.action_low],
                "action_high": None if self.action_high is None else [float(v) for v in self.action_high]}

    @classmethod
    def restore(cls, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> "GlobalPolicy":
        """Inverse of :meth:`state_arrays` / :meth:`state_json`."""
        try:
            settings = config.build(GlobalPolicySettings, meta["settings"], "global policy: settings")
            pol = cls(int(meta["dZ"]), int(meta["dU"]), int(meta["T"]), settings, int(meta["seed"]),
                      meta.get("action_low"), meta.get("action_high"))
            pol.updates = int(meta["updates"])
            with torch.no_grad():
                for i, layer in enumerate(pol.layers):
                    for name in ("weight", "bias"):
                        value = torch.from_numpy(np.array(arrays[f"layer{i}.{name}"], dtype=np.float64))
                        if value.shape != getattr(layer, name).shape:
                            raise UserError(f"global policy: layer{i}.{name}: shape {tuple(value.shape)}, the "
                                            f"settings give {tuple(getattr(layer, name).shape)}")
                        getattr(layer, name).copy_(value)
            for j, p in enumerate(pol.params):
                if f"adam{j}.step" in arrays:
                    pol.optimizer.state[p] = {
                        "step": torch.tensor(float(arrays[f"adam{j}.step"][0])),
                        "exp_avg": torch.from_numpy(np.array(arrays[f"adam{j}.exp_avg"], dtype=np.float64)),
                        "exp_avg_sq": torch.from_numpy(np.array(arrays[f"adam{j}.exp_avg_sq"], dtype=np.float64))}
            for name in ("z_mean", "z_scale", "u_mean", "u_scale", "cov"):
                setattr(pol, name, np.array(arrays[name], dtype=np.float64))
        except KeyError as e:
            raise UserError(f"global policy: {e.args[0]}: missing from the saved state") from None
        return pol
