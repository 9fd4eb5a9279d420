"""Adam (Kingma & Ba 2015, Algorithm 1), the optimiser of the cost θ (Algorithm 2), of the global policy's
S-step (§4.2) and of the feature encoder (§5).

The arithmetic is that of ``torch.optim.Adam`` on CPU tensors (its single-tensor path, no amsgrad, no
maximize), op for op, so weights and moments are bit-identical to torch's at the same seeds, and the
state (``step`` a scalar tensor, ``exp_avg``, ``exp_avg_sq``) and ``state_dict`` layout are torch's too.
Torch's optimiser imports ``torch._dynamo`` (about 1.5 s of CPU) on its construction and first step to
keep ``torch.compile`` out of optimiser code; nothing here compiles, so this one does without.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import torch


def _scalar_dtype() -> torch.dtype:
    """The dtype of ``step``: float64 under a float64 default dtype, else float32 (torch's choice)."""
    return torch.float64 if torch.get_default_dtype() == torch.float64 else torch.float32


class Adam:
    """Adam over one group of parameters: for each parameter p with gradient g at step t,

        g ← g + λ p                                  (L2 weight decay ``weight_decay`` = λ)
        m ← m + (1 − β₁)(g − m),   v ← β₂ v + (1 − β₂) g²
        p ← p − lr / (1 − β₁ᵗ) · m / (√v / √(1 − β₂ᵗ) + ε)

    ``state[p]`` holds ``step`` (t, a scalar tensor), ``exp_avg`` (m) and ``exp_avg_sq`` (v), created
    at the first step in which p has a gradient; a parameter without a gradient is left as it is.
    """

    def __init__(self, params: Iterable[torch.Tensor], lr: float = 1e-3, betas: tuple[float, float] = (0.9, 0.999),
                 eps: float = 1e-8, weight_decay: float = 0.0) -> None:
        params = list(params)
        if not params:
            raise ValueError("Adam: no parameters to optimise")
        if len({id(p) for p in params}) != len(params):
            raise ValueError("Adam: a parameter appears more than once")
        if not all(isinstance(p, torch.Tensor) and p.is_leaf for p in params):
            raise ValueError("Adam: every parameter must be a leaf tensor")
        if any(torch.is_complex(p) for p in params):
            raise ValueError("Adam: complex parameters are not supported")
        if not 0.0 <= lr:
            raise ValueError(f"Adam: invalid learning rate {lr}")
        if not 0.0 <= eps:
            raise ValueError(f"Adam: invalid epsilon {eps}")
        if not (0.0 <= betas[0] < 1.0 and 0.0 <= betas[1] < 1.0):
            raise ValueError(f"Adam: invalid betas {betas}")
        if not 0.0 <= weight_decay:
            raise ValueError(f"Adam: invalid weight_decay {weight_decay}")
        self.defaults = {"lr": lr, "betas": tuple(betas), "eps": eps, "weight_decay": weight_decay}
        self.param_groups: list[dict[str, Any]] = [{"params": params, **self.defaults}]
        self.state: dict[torch.Tensor, dict[str, torch.Tensor]] = {}

    def zero_grad(self, set_to_none: bool = True) -> None:
        """Clear every parameter's gradient: drop it (``set_to_none``) or zero it in place."""
        for group in self.param_groups:
            for p in group["params"]:
                if p.grad is None:
                    continue
                if set_to_none:
                    p.grad = None
                else:
                    if p.grad.grad_fn is not None:
                        p.grad.detach_()
                    else:
                        p.grad.requires_grad_(False)
                    p.grad.zero_()

    @torch.no_grad()
    def step(self) -> None:
        """One Adam step on every parameter that has a gradient (Algorithm 1 of Kingma & Ba)."""
        for group in self.param_groups:
            beta1, beta2 = group["betas"]
            lr, eps, weight_decay = group["lr"], group["eps"], group["weight_decay"]
            for param in group["params"]:
                if param.grad is None:
                    continue
                if param.grad.is_sparse:
                    raise RuntimeError("Adam: sparse gradients are not supported")
                state = self.state.get(param)
                if not state:
                    state = self.state[param] = {
                        "step": torch.tensor(0.0, dtype=_scalar_dtype()),
                        "exp_avg": torch.zeros_like(param, memory_format=torch.preserve_format),
                        "exp_avg_sq": torch.zeros_like(param, memory_format=torch.preserve_format)}
                _update(param, state, lr, beta1, beta2, eps, weight_decay)

    def state_dict(self) -> dict[str, Any]:
        """``{"state": {index: state}, "param_groups": [options with "params": [indices]]}``, parameters
        numbered in order; the state tensors are this optimiser's own (not copies)."""
        index = {id(p): i for i, p in enumerate(p for g in self.param_groups for p in g["params"])}
        groups = [{**{k: v for k, v in g.items() if k != "params"}, "params": [index[id(p)] for p in g["params"]]}
                  for g in self.param_groups]
        return {"state": {index[id(p)]: st for p, st in self.state.items()}, "param_groups": groups}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Inverse of :meth:`state_dict`: the saved options and state, moments cast to each parameter's
        dtype and device, ``step`` kept as saved. A ValueError if the groups or indices do not match."""
        saved = state_dict["param_groups"]
        if len(saved) != len(self.param_groups):
            raise ValueError("Adam: the saved state has a different number of parameter groups")
        if any(len(s["params"]) != len(g["params"]) for s, g in zip(saved, self.param_groups)):
            raise ValueError("Adam: a saved parameter group differs in size from the optimiser's")
        by_index = {i: p for s, g in zip(saved, self.param_groups) for i, p in zip(s["params"], g["params"])}
        unknown = sorted(set(state_dict["state"]) - set(by_index), key=str)
        if unknown:
            raise ValueError(f"Adam: saved state for parameters {unknown} that no group holds")
        state = {}
        for i, st in state_dict["state"].items():
            p = by_index[i]
            state[p] = {k: v if k == "step" or not isinstance(v, torch.Tensor) else
                        v.to(dtype=p.dtype, device=p.device) if p.is_floating_point() else v.to(device=p.device)
                        for k, v in st.items()}
        self.param_groups = [{**{k: v for k, v in s.items() if k != "params"}, "params": g["params"]}
                             for s, g in zip(saved, self.param_groups)]
        self.state = state


def _update(param: torch.Tensor, state: dict[str, torch.Tensor], lr: float, beta1: float, beta2: float,
            eps: float, weight_decay: float) -> None:
    """Adam's update of one parameter in place, in torch's order of operations (its single-tensor path):
    the bias corrections are Python floats of t, √(1 − β₂ᵗ) divides √v before ε is added."""
    grad = param.grad
    exp_avg, exp_avg_sq, step_t = state["exp_avg"], state["exp_avg_sq"], state["step"]
    step_t += 1
    if weight_decay != 0:
        grad = grad.add(param, alpha=weight_decay)
    exp_avg.lerp_(grad, 1 - beta1)
    exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
    step = step_t.item()
    bias_correction1 = 1 - beta1 ** step
    bias_correction2 = 1 - beta2 ** step
    step_size = lr / bias_correction1
    bias_correction2_sqrt = bias_correction2 ** 0.5
    denom = (exp_avg_sq.sqrt() / bias_correction2_sqrt).add_(eps)
    param.addcdiv_(exp_avg, denom, value=-step_size)
