"""The oracle study's true-cost expansion (benchmarks/studies/true_cost_oracle.py): on reacher3's
quadratic ground-truth cost, the finite-difference model about the samples is the cost itself."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from benchmarks.studies.true_cost_oracle import TrueCost  # noqa: E402
from gcl.envs import get_task  # noqa: E402


def test_the_true_cost_expansion_is_exact_on_a_quadratic_cost() -> None:
    task = get_task("reacher3")
    condition = task.conditions("val")[0]
    rng = np.random.default_rng(0)
    X, U = rng.normal(size=(3, task.horizon, task.dX)), rng.normal(size=(3, task.horizon, task.dU))
    e = TrueCost(task, condition).expand(X, U)
    # the model's value at other points equals the cost there: c is quadratic in (x_t, u_t)
    dx, du = rng.normal(size=(task.horizon, task.dX)), rng.normal(size=(task.horizon, task.dU))
    model = (e.l + np.einsum("ti,ti->t", e.lx, dx) + np.einsum("tu,tu->t", e.lu, du)
             + 0.5 * np.einsum("ti,tij,tj->t", dx, e.lxx, dx) + np.einsum("tu,tui,ti->t", du, e.lux, dx)
             + 0.5 * np.einsum("tu,tuv,tv->t", du, e.luu, du))
    truth = task.true_cost((e.x_ref + dx)[None], (e.u_ref + du)[None], condition)[0]
    np.testing.assert_allclose(model, truth, rtol=1e-4, atol=1e-4)
