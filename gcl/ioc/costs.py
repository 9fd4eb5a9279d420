"""Learned costs c_θ(x, u) (paper Eq. 2, §5, §6.1): neural, affine and quadratic.

Every cost is a ``torch.nn.Module`` in float64 whose ``forward(X, U)`` gives per-step costs (N, T),
``state_cost(X)`` the state part c_θ(x_t) used by the regularisers (Eq. 5, 6), and
``derivatives(X, U)`` the per-sample l, l_x, l_u, l_xx, l_uu, l_ux in closed form (Gauss-Newton for
‖A y + b‖², exact for ReLU networks almost everywhere since their second derivative vanishes).

A cost may see only some state dimensions, or differences of two (``inputs``), as the paper's
dish cost sees "the pose and velocity of the gripper relative to the target" (§6.2); its
derivatives in the dimensions it does not see are zero. The normaliser works on those inputs, so a
difference is normalised as one quantity and the cost of a relative input is the same wherever the
pair sits.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from gcl.arrays import check_trajectories
from gcl.errors import UserError
from gcl.ioc.expansion import average_expansion
from gcl.ioc.normaliser import InputNormaliser
from gcl.ioc.settings import COST_KINDS, IOCSettings
from gcl.policy.expansion import CostExpansion

DTYPE = torch.float64
# what a cost sees: per input, a state index i (x_i) or a pair (i, j) (x_i − x_j)
CostInputs = tuple[int | tuple[int, int], ...]


def _index(i: Any) -> int | None:
    return int(i) if isinstance(i, (int, np.integer)) and not isinstance(i, bool) else None


def _entry(entry: Any) -> int | tuple[int, int] | None:
    """A state index, a pair of two different ones, or None for anything else."""
    if isinstance(entry, (tuple, list)):
        pair = tuple(_index(i) for i in entry)
        return pair if len(pair) == 2 and None not in pair and pair[0] != pair[1] else None
    return _index(entry)


def check_inputs(inputs: Any, dX: int) -> CostInputs:
    """``inputs`` as a tuple of distinct indices in 0..dX−1 and pairs of two different ones."""
    out = [_entry(e) for e in inputs]
    flat = [i for e in out if e is not None for i in ((e,) if isinstance(e, int) else e)]
    if not out or None in out or len(set(out)) != len(out) or not all(0 <= i < dX for i in flat):
        raise UserError(f"ioc settings: inputs: need distinct state indices in 0..{dX - 1} or pairs (i, j) of two of "
                        f"them, got {list(inputs)}")
    return tuple(out)


@dataclass(frozen=True)
class Derivatives:
    """Per-sample per-step cost and derivatives, shapes (N,T), (N,T,dX), (N,T,dU), (N,T,dX,dX),
    (N,T,dU,dU), (N,T,dU,dX)."""

    l: torch.Tensor
    lx: torch.Tensor
    lu: torch.Tensor
    lxx: torch.Tensor
    luu: torch.Tensor
    lux: torch.Tensor


class Cost(nn.Module, abc.ABC):
    """Base of the learned costs: c_θ(x, u) = state part(x̃) + action part(u) (+ cross terms)."""

    kind: str = ""

    def __init__(self, dX: int, dU: int, w_u: float, inputs: CostInputs | None = None) -> None:
        super().__init__()
        self.dX, self.dU = int(dX), int(dU)
        self.w_u = float(w_u)
        self.inputs = tuple(range(self.dX)) if inputs is None else check_inputs(inputs, self.dX)
        self.dIn = len(self.inputs)
        self.normaliser = InputNormaliser(self.dIn)
        self._identity = self.inputs == tuple(range(self.dX))
        self._indices_only = all(isinstance(i, int) for i in self.inputs)
        self._index = torch.tensor(self.inputs if self._indices_only else (), dtype=torch.long)
        # x_in = x Pᵀ: a row per input, +1 on its dimension (and −1 on the one it is taken from)
        self._P = torch.zeros(self.dIn, self.dX, dtype=DTYPE)
        for row, entry in enumerate(self.inputs):
            if isinstance(entry, int):
                self._P[row, entry] = 1.0
            else:
                self._P[row, entry[0]], self._P[row, entry[1]] = 1.0, -1.0

    def project(self, X: torch.Tensor) -> torch.Tensor:
        """The cost's raw inputs x_in of states X, (..., dIn)."""
        if self._identity:
            return X
        return X.index_select(-1, self._index) if self._indices_only else X @ self._P.T

    def fit_normaliser(self, X: np.ndarray, std_floor: float) -> None:
        """Fit x̃'s mean and std on the inputs of states X (N, T, dX) (the demos)."""
        with torch.no_grad():
            self.normaliser.fit(self.project(torch.as_tensor(np.asarray(X, dtype=np.float64))).numpy(), std_floor)

    def normalised_inputs(self, X: torch.Tensor) -> torch.Tensor:
        """x̃ = the normalised inputs of X, (..., dIn)."""
        return self.normaliser(self.project(X))

    def to_state(self, J: torch.Tensor, axes: int = 1) -> torch.Tensor:
        """Chain rule from x̃ to x on the last ``axes`` axes (each of size dIn, becoming dX):
        d x̃ / d x = diag(1/std) P, so a dimension the cost does not see gets zeros."""
        scale = self.normaliser.scale
        for axis in range(J.ndim - axes, J.ndim):
            J = (J.movedim(axis, -1) * scale).movedim(-1, axis)
        if self._identity:
            return J
        for axis in range(J.ndim - axes, J.ndim):
            if self._indices_only:
                shape = list(J.shape)
                shape[axis] = self.dX
                J = torch.zeros(shape, dtype=J.dtype).index_copy(axis, self._index, J)
            else:
                J = (J.movedim(axis, -1) @ self._P).movedim(-1, axis)
        return J

    # -- to be provided by subclasses -------------------------------------------------------------
    @abc.abstractmethod
    def state_cost(self, X: torch.Tensor) -> torch.Tensor:
        """c_θ(x_t) of every step, (N, T) (the term the lcr/mono regularisers see)."""

    @abc.abstractmethod
    def derivatives(self, X: torch.Tensor, U: torch.Tensor) -> Derivatives:
        """Closed-form per-sample derivatives of c_θ(x_t, u_t) with respect to the raw x and u."""

    def extra_spec(self) -> dict[str, Any]:
        return {}

    # -- shared -----------------------------------------------------------------------------------
    def forward(self, X: torch.Tensor, U: torch.Tensor) -> torch.Tensor:
        """Per-step cost c_θ(x_t, u_t), (N, T); X (N,T,dX), U (N,T,dU) float64 tensors."""
        return self.step_and_state_costs(X, U)[0]

    def step_and_state_costs(self, X: torch.Tensor, U: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(c_θ(x_t, u_t), c_θ(x_t)), both (N, T), from one pass through the network."""
        state = self.state_cost(X)
        return state + self.w_u * (U * U).sum(-1), state

    def evaluate(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Per-step costs (N, T) for numpy trajectories, without gradients."""
        with torch.no_grad():
            return self(torch.as_tensor(np.asarray(X, dtype=np.float64)),
                        torch.as_tensor(np.asarray(U, dtype=np.float64))).numpy()

    def expand(self, X: np.ndarray, U: np.ndarray) -> CostExpansion:
        """Quadratic expansion about the per-t sample mean (x̄_t, ū_t) for the policy step (§4.2).

        X (N,T,dX), U (N,T,dU) (or (T,dX), (T,dU)). The local quadratic models about each sample are
        averaged and re-expressed about the mean, so for a quadratic cost the expansion is exact.
        """
        X, U = np.asarray(X), np.asarray(U)
        if X.ndim == 2:
            X, U = X[None], U[None]
        X, U = check_trajectories(X, U, "cost expansion", self.dX, self.dU)
        with torch.no_grad():
            d = self.derivatives(torch.from_numpy(X), torch.from_numpy(U))
        return average_expansion(X, U, *(t.numpy() for t in (d.l, d.lx, d.lu, d.lxx, d.luu, d.lux)))

    def spec(self) -> dict[str, Any]:
        """JSON-able description from which :func:`build_cost` rebuilds the same architecture."""
        inputs = {} if self._identity else {"inputs": [e if isinstance(e, int) else list(e) for e in self.inputs]}
        return {"kind": self.kind, "dX": self.dX, "dU": self.dU, "w_u": self.w_u,
                **inputs, **self.extra_spec()}

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def _action_derivatives(self, U: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        N, T, dU = U.shape
        lu = 2.0 * self.w_u * U
        luu = (2.0 * self.w_u * torch.eye(dU, dtype=DTYPE)).expand(N, T, dU, dU)
        return lu, luu, torch.zeros(N, T, dU, self.dX, dtype=DTYPE)


class SquaredResidualCost(Cost):
    """c_θ(x, u) = ‖r(x̃)‖² + w_u ‖u‖² with r(x̃) = A y(x̃) + b (Eq. 2)."""

    @abc.abstractmethod
    def residual(self, Xn: torch.Tensor) -> torch.Tensor:
        """r = A y + b, (..., dA) on normalised states."""

    @abc.abstractmethod
    def residual_jacobian(self, Xn: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(r, dr/dx̃) with shapes (..., dA), (..., dA, dX)."""

    def state_cost(self, X: torch.Tensor) -> torch.Tensor:
        r = self.residual(self.normalised_inputs(X))
        return (r * r).sum(-1)

    def derivatives(self, X: torch.Tensor, U: torch.Tensor) -> Derivatives:
        r, J = self.residual_jacobian(self.normalised_inputs(X))
        J = self.to_state(J)  # chain rule through x̃ = (P x − mean) / std
        lx = 2.0 * torch.einsum("...a,...ax->...x", r, J)
        lxx = 2.0 * torch.einsum("...ax,...ay->...xy", J, J)
        lu, luu, lux = self._action_derivatives(U)
        l = (r * r).sum(-1) + self.w_u * (U * U).sum(-1)
        return Derivatives(l, lx, lu, lxx, luu, lux)


class NeuralCost(SquaredResidualCost):
    """Eq. 2 with y = MLP(x̃): two ReLU hidden layers, then linear features y, then r = A y + b."""

    kind = "nn"

    def __init__(self, dX: int, dU: int, hidden: tuple[int, int], features: int, w_u: float,
                 inputs: CostInputs | None = None) -> None:
        super().__init__(dX, dU, w_u, inputs)
        self.hidden = (int(hidden[0]), int(hidden[1]))
        self.features = int(features)
        self.layers = nn.ModuleList([nn.Linear(self.dIn, self.hidden[0], dtype=DTYPE),
                                     nn.Linear(self.hidden[0], self.hidden[1], dtype=DTYPE),
                                     nn.Linear(self.hidden[1], self.features, dtype=DTYPE)])
        self.A = nn.Linear(self.features, self.features, dtype=DTYPE)  # A and b of Eq. 2

    def residual(self, Xn: torch.Tensor) -> torch.Tensor:
        h = torch.relu(self.layers[0](Xn))
        h = torch.relu(self.layers[1](h))
        return self.A(self.layers[2](h))

    def residual_jacobian(self, Xn: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        l1, l2, l3 = self.layers
        p1 = l1(Xn)
        h1 = torch.relu(p1)
        p2 = l2(h1)
        h2 = torch.relu(p2)
        r = self.A(l3(h2))
        # dr/dx̃ = A W3 diag(m2) W2 diag(m1) W1 with ReLU masks m = 1[pre-activation > 0]
        AW3 = self.A.weight @ l3.weight                                   # (dA, h2)
        J2 = torch.einsum("ak,...k,kj->...aj", AW3, (p2 > 0).to(DTYPE), l2.weight)  # (..., dA, h1)
        J = torch.einsum("...aj,...j,jx->...ax", J2, (p1 > 0).to(DTYPE), l1.weight)  # (..., dA, dIn)
        return r, J

    def extra_spec(self) -> dict[str, Any]:
        return {"hidden": list(self.hidden), "features": self.features}


class AffineCost(SquaredResidualCost):
    """Eq. 2 with y = x̃ (paper §6.2): c = ‖A x̃ + b‖² + w_u ‖u‖²."""

    kind = "affine"

    def __init__(self, dX: int, dU: int, w_u: float, inputs: CostInputs | None = None) -> None:
        super().__init__(dX, dU, w_u, inputs)
        self.A = nn.Linear(self.dIn, self.dIn, dtype=DTYPE)

    def residual(self, Xn: torch.Tensor) -> torch.Tensor:
        return self.A(Xn)

    def residual_jacobian(self, Xn: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.A(Xn), self.A.weight.expand(*Xn.shape[:-1], *self.A.weight.shape)


class QuadraticCost(Cost):
    """c = ½ z̃ᵀ P z̃ + pᵀ z̃ + w_u ‖u‖², z̃ = [x̃; u], P = L Lᵀ (L lower triangular): a convex
    quadratic in (x, u) with learned cross terms."""

    kind = "quadratic"

    def __init__(self, dX: int, dU: int, w_u: float, inputs: CostInputs | None = None) -> None:
        super().__init__(dX, dU, w_u, inputs)
        n = self.dIn + dU
        self.L = nn.Parameter(torch.eye(n, dtype=DTYPE) + 0.1 * torch.randn(n, n, dtype=DTYPE).tril(-1))
        self.p = nn.Parameter(torch.zeros(n, dtype=DTYPE))

    def _quadratic(self) -> torch.Tensor:
        L = self.L.tril()
        return L @ L.T

    def step_and_state_costs(self, X: torch.Tensor, U: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        z = torch.cat([self.normalised_inputs(X), U], dim=-1)
        quad = 0.5 * torch.einsum("...i,ij,...j->...", z, self._quadratic(), z)
        return quad + z @ self.p + self.w_u * (U * U).sum(-1), self.state_cost(X)

    def state_cost(self, X: torch.Tensor) -> torch.Tensor:
        xn = self.normalised_inputs(X)
        Pxx = self._quadratic()[: self.dIn, : self.dIn]
        return 0.5 * torch.einsum("...i,ij,...j->...", xn, Pxx, xn) + xn @ self.p[: self.dIn]

    def derivatives(self, X: torch.Tensor, U: torch.Tensor) -> Derivatives:
        d = self.dIn
        z = torch.cat([self.normalised_inputs(X), U], dim=-1)
        P = self._quadratic()
        g = z @ P + self.p                             # ∇ of the quadratic part in (x̃, u)
        H = P.expand(*z.shape[:-1], *P.shape)
        lu_a, luu_a, _ = self._action_derivatives(U)
        l = self.forward(X, U)
        return Derivatives(l, self.to_state(g[..., :d]), g[..., d:] + lu_a, self.to_state(H[..., :d, :d], axes=2),
                           H[..., d:, d:] + luu_a, self.to_state(H[..., d:, :d]))


def build_cost(kind: str, dX: int, dU: int, settings: IOCSettings, *, seed: int = 0,
               inputs: CostInputs | None = None) -> Cost:
    """The cost of ``kind`` ("nn" | "affine" | "quadratic") seeing ``inputs`` (state indices i and
    differences (i, j) = x_i − x_j; None: all of x; §6.2 "the input to the cost function"), its
    weights initialised from ``seed``."""
    if kind not in COST_KINDS:
        raise UserError(f"ioc settings: cost: must be one of {', '.join(COST_KINDS)}, got {kind!r}")
    if dX < 1 or dU < 1:
        raise UserError(f"ioc settings: dX/dU: must be positive, got {dX}, {dU}")
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        if kind == "nn":
            return NeuralCost(dX, dU, settings.hidden, settings.features, settings.w_u, inputs)
        if kind == "affine":
            return AffineCost(dX, dU, settings.w_u, inputs)
        return QuadraticCost(dX, dU, settings.w_u, inputs)


def cost_from_spec(spec: dict[str, Any]) -> Cost:
    """Rebuild the architecture described by :meth:`Cost.spec` (weights to be loaded after)."""
    try:
        settings = IOCSettings(hidden=tuple(spec.get("hidden", (42, 42))), features=spec.get("features", 20),
                               w_u=spec["w_u"])
        inputs = spec.get("inputs")
        return build_cost(spec["kind"], spec["dX"], spec["dU"], settings,
                          inputs=None if inputs is None else tuple(e if isinstance(e, int) else tuple(e) for e in inputs))
    except KeyError as e:
        raise UserError(f"cost metadata: {e.args[0]}: missing") from None


def cost_state_arrays(cost: Cost) -> dict[str, torch.Tensor]:
    """The cost's weights and normaliser as a dict of tensors (for safetensors)."""
    return {name: t.detach().clone().contiguous() for name, t in cost.state_dict().items()}


def restore_cost(arrays: dict[str, torch.Tensor], spec: dict[str, Any]) -> Cost:
    """Inverse of (:func:`cost_state_arrays`, :meth:`Cost.spec`)."""
    cost = cost_from_spec(spec)
    arrays = {k: v.to(DTYPE) for k, v in arrays.items()}
    if cost._indices_only and not cost._identity:
        # weights written when the normaliser spanned all of x: its entries of the cost's inputs
        for key in ("normaliser.mean", "normaliser.std"):
            if key in arrays and arrays[key].shape == (cost.dX,):
                arrays[key] = arrays[key][cost._index]
    try:
        cost.load_state_dict(arrays, strict=True)
    except RuntimeError as e:
        raise UserError(f"cost weights: {str(e).splitlines()[0]}") from None
    return cost
