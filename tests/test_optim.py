"""gcl.optim.Adam against torch.optim.Adam: the same weights and moments bit for bit, step for step, also
across a save and restore of the optimiser state, without importing torch._dynamo."""

from __future__ import annotations

import subprocess
import sys

import pytest
import torch

from gcl.optim import Adam

SHAPES = [(4, 3), (3,), (2, 5, 2), ()]


def _params(dtype: torch.dtype) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    return [torch.randn(s, generator=g, dtype=dtype).requires_grad_() for s in SHAPES]


def _backward(params: list[torch.Tensor], t: int, dtype: torch.dtype) -> None:
    """A non-convex loss of step ``t``'s data; the last parameter only takes part in even steps, so
    it has no gradient (and no update) in the others."""
    g = torch.Generator().manual_seed(1000 + t)
    a, b, c, d = params
    x = torch.randn(8, 4, generator=g, dtype=dtype)
    h = torch.tanh(x @ a + b)
    loss = (h.sum(1) - torch.randn(8, generator=g, dtype=dtype)).pow(2).mean() + (c ** 2).sum().sin()
    if t % 2 == 0:
        loss = loss + d * h.mean()
    loss.backward()


def _run(opt: torch.optim.Optimizer | Adam, params: list[torch.Tensor], steps: range, dtype: torch.dtype) -> None:
    for t in steps:
        opt.zero_grad(set_to_none=True)
        _backward(params, t, dtype)
        opt.step()


def _assert_same(ours: Adam, params: list[torch.Tensor], ref: torch.optim.Adam, ref_params: list[torch.Tensor]) -> None:
    for p, q in zip(params, ref_params):
        assert torch.equal(p, q)
        mine, theirs = ours.state.get(p, {}), ref.state.get(q, {})
        assert list(mine) == list(theirs)
        for k in theirs:
            assert mine[k].dtype == theirs[k].dtype and torch.equal(mine[k], theirs[k]), k


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("weight_decay", [0.0, 0.01])
def test_adam_matches_torch_bit_for_bit(dtype: torch.dtype, weight_decay: float) -> None:
    params, ref_params = _params(dtype), _params(dtype)
    ours = Adam(params, lr=3e-3, weight_decay=weight_decay)
    ref = torch.optim.Adam(ref_params, lr=3e-3, weight_decay=weight_decay)
    for t in range(300):
        _run(ours, params, range(t, t + 1), dtype)
        _run(ref, ref_params, range(t, t + 1), dtype)
        _assert_same(ours, params, ref, ref_params)
    assert float(ours.state[params[0]]["step"]) == 300.0 and float(ours.state[params[3]]["step"]) == 150.0


@pytest.mark.parametrize("weight_decay", [0.0, 0.01])
def test_a_restored_state_continues_as_torch_does(weight_decay: float) -> None:
    dtype = torch.float64
    ref_params = _params(dtype)
    ref = torch.optim.Adam(ref_params, lr=1e-2, weight_decay=weight_decay)
    _run(ref, ref_params, range(400), dtype)

    first = _params(dtype)
    opt = Adam(first, lr=1e-2, weight_decay=weight_decay)
    _run(opt, first, range(200), dtype)
    saved = opt.state_dict()
    assert sorted(saved["state"]) == [0, 1, 2, 3] and saved["param_groups"][0]["params"] == [0, 1, 2, 3]

    def copied() -> dict[int, dict[str, torch.Tensor]]:
        """The saved state as a checkpoint holds it: copies, which the restored optimiser steps in place."""
        return {i: {k: v.clone() for k, v in st.items()} for i, st in saved["state"].items()}

    # as CostLearner.restore: a fresh optimiser's state_dict with the saved state put in
    resumed = [p.detach().clone().requires_grad_() for p in first]
    restored = Adam(resumed, lr=1e-2, weight_decay=weight_decay)
    state = restored.state_dict()
    state["state"] = copied()
    restored.load_state_dict(state)
    _run(restored, resumed, range(200, 400), dtype)
    _assert_same(restored, resumed, ref, ref_params)

    # as GlobalPolicy.restore: state assigned per parameter, step rebuilt from a float
    again = [p.detach().clone().requires_grad_() for p in first]
    assigned = Adam(again, lr=1e-2, weight_decay=weight_decay)
    for i, p in enumerate(again):
        st = copied()[i]
        assigned.state[p] = {"step": torch.tensor(float(st["step"])), "exp_avg": st["exp_avg"], "exp_avg_sq": st["exp_avg_sq"]}
    _run(assigned, again, range(200, 400), dtype)
    _assert_same(assigned, again, ref, ref_params)


def test_load_state_dict_refuses_a_state_of_other_parameters() -> None:
    opt = Adam(_params(torch.float64))
    state = opt.state_dict()
    state["state"] = {7: {"step": torch.tensor(1.0)}}
    with pytest.raises(ValueError, match="7"):
        opt.load_state_dict(state)
    state = Adam(_params(torch.float64)[:2]).state_dict()
    with pytest.raises(ValueError, match="size"):
        opt.load_state_dict(state)


def test_zero_grad_in_place_keeps_the_gradient_tensor() -> None:
    params = _params(torch.float64)
    opt = Adam(params)
    _backward(params, 0, torch.float64)
    grad = params[0].grad
    opt.zero_grad(set_to_none=False)
    assert params[0].grad is grad and not grad.any()
    opt.zero_grad()
    assert all(p.grad is None for p in params)


def test_adam_does_not_import_dynamo() -> None:
    code = """
import sys
import torch
from gcl.optim import Adam
p = torch.zeros(3, dtype=torch.float64, requires_grad=True)
opt = Adam([p], lr=0.1, weight_decay=0.01)
for _ in range(3):
    opt.zero_grad(set_to_none=True)
    ((p - 1) ** 2).sum().backward()
    opt.step()
opt.load_state_dict(opt.state_dict())
print("torch._dynamo" in sys.modules)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300)
    assert out.stdout.strip() == "False"
