"""The sample-based IOC objective: gradient vs finite differences, fusion importance weights,
numerical safety and the unbounded objective without demos in the background (paper §4.1, §4.3)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from gcl.errors import UserError
from gcl.ioc import (CostLearner, IOCSettings, UnboundedObjectiveError, build_cost, ioc_objective,
                     log_fusion_weights)
from gcl.policy import LinearGaussianController

T, DX, DU = 5, 2, 1


def _controller(mean: float, var: float) -> LinearGaussianController:
    return LinearGaussianController(np.zeros((T, DU, DX)), np.full((T, DU), mean), np.full((T, DU, DU), var))


def _rollouts(controller: LinearGaussianController, n: int, rng: np.random.Generator):
    """Point mass in 2-D state (position, velocity): p' = p + 0.1 v, v' = v + 0.1 u."""
    X, U = np.zeros((n, T, DX)), np.zeros((n, T, DU))
    x = np.zeros((n, DX))
    for t in range(T):
        X[:, t] = x
        U[:, t] = x @ controller.K[t].T + controller.k[t] + rng.standard_normal((n, DU)) @ controller.chol[t].T
        x = np.stack([x[:, 0] + 0.1 * x[:, 1], x[:, 1] + 0.1 * U[:, t, 0]], axis=1)
    return X, U


def _learner(seed: int = 1, **kw) -> CostLearner:
    rng = np.random.default_rng(0)
    demo_X, demo_U = _rollouts(_controller(1.0, 0.05), 10, rng)
    base = dict(hidden=(6, 5), features=4, learning_rate=1e-2, demo_batch_size=4, sample_batch_size=6,
                lcr_weight=0.1, mono_weight=0.5)
    base.update(kw)
    s = IOCSettings(**base)
    learner = CostLearner(build_cost("nn", DX, DU, s, seed=seed), demo_X, demo_U, s, seed=seed, progress=False)
    samplers = (_controller(0.0, 1.0), _controller(0.5, 0.5))
    for q in samplers if s.method == "gcl" else samplers[:1] * 2:
        learner.add_samples(*_rollouts(q, 8, rng), q)
    return learner


@pytest.mark.parametrize("demos_in_background", [True, False])
def test_objective_gradient_matches_finite_differences(demos_in_background: bool) -> None:
    learner = _learner(demos_in_background=demos_in_background)
    demo_idx, sample_idx = np.array([0, 3, 5, 7]), np.array([1, 2, 9, 11, 14, 15])
    params = list(learner.cost.parameters())

    def loss_of(*flat: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            for p, v in zip(params, flat):
                p.copy_(v)
        return learner.batch_objective(demo_idx, sample_idx)[0]

    loss, _ = learner.batch_objective(demo_idx, sample_idx)
    grads = torch.autograd.grad(loss, params)
    base = [p.detach().clone() for p in params]
    eps = 1e-6
    rng = np.random.default_rng(3)
    for p_i, (p, g) in enumerate(zip(params, grads)):
        for j in rng.choice(p.numel(), size=min(4, p.numel()), replace=False):
            plus = [b.clone() for b in base]
            minus = [b.clone() for b in base]
            plus[p_i].view(-1)[j] += eps
            minus[p_i].view(-1)[j] -= eps
            fd = (float(loss_of(*plus).detach()) - float(loss_of(*minus).detach())) / (2 * eps)
            assert abs(fd - float(g.view(-1)[j])) <= 1e-5 * max(1.0, abs(fd)), (p_i, j, fd, float(g.view(-1)[j]))
    loss_of(*base)


def test_fusion_weights_are_the_paper_estimator() -> None:
    """Equal counts per sampler: z_j = [1/k Σ_κ q_κ(τ_j)]⁻¹, normalised (paper §4.3)."""
    rng = np.random.default_rng(0)
    log_q = rng.normal(scale=30.0, size=(7, 3))
    got = log_fusion_weights(log_q, np.log(np.full(3, 1.0 / 3.0)))
    z = 1.0 / np.mean(np.exp(log_q.astype(np.longdouble)), axis=1)
    np.testing.assert_allclose(np.exp(got), (z / z.sum()).astype(np.float64), rtol=1e-9)


def test_learner_weights_mix_the_batch_by_counts() -> None:
    learner = _learner()
    store = learner.store
    log_mix = store.mixture_log_weights(4, 6, True)
    np.testing.assert_allclose(np.exp(log_mix), [0.4, 0.3, 0.3])
    log_w = learner._background_log_weights(np.arange(4), np.arange(6))
    log_q = np.concatenate([store.demo_log_q[:4], store.sample_log_q[:6]])
    q_fusion = np.exp(log_q.astype(np.longdouble)) @ np.exp(log_mix)
    np.testing.assert_allclose(np.exp(log_w), ((1 / q_fusion) / (1 / q_fusion).sum()).astype(np.float64), rtol=1e-9)
    assert np.allclose(_learner(method="piirl")._background_log_weights(np.arange(4), np.arange(6)), -np.log(10))


def test_fixed_sampler_methods_accept_only_their_first_controller() -> None:
    for method in ("relent", "piirl"):
        learner = _learner(method=method)
        assert len(learner.samplers) == 1 and learner.num_samples == 16
        with pytest.raises(UserError, match="fixed sampling distribution"):
            learner.add_samples(*_rollouts(_controller(0.5, 0.5), 3, np.random.default_rng(1)), _controller(0.5, 0.5))


def test_numerical_safety_of_the_objective() -> None:
    """Costs of 1e4 and more, a weight of 1e-300 and a single dominating sample stay finite."""
    cases = [
        (torch.tensor([1e4, 2e4]), torch.tensor([1e4, 3e4, 5e4, 1e5]), np.log([0.25, 0.25, 0.25, 0.25])),
        (torch.tensor([0.0, 1.0]), torch.tensor([0.0, 1.0, 2.0, 3.0]), np.log([1e-300, 1.0, 1.0, 1.0])),
        (torch.tensor([5.0]), torch.tensor([-1e4, 1e4, 1e4]), np.log([1.0 / 3] * 3)),
        (torch.tensor([5.0]), torch.tensor([3.0, 4.0, 5.0]), np.array([0.0, -800.0, -800.0])),
    ]
    for demo, bg, log_w in cases:
        demo = demo.double().requires_grad_(True)
        bg = bg.double().requires_grad_(True)
        log_w = torch.from_numpy(log_w - np.logaddexp.reduce(log_w))
        terms = ioc_objective(demo, bg, log_w)
        g_demo, g_bg = torch.autograd.grad(terms.ioc, [demo, bg])
        assert torch.isfinite(terms.ioc) and torch.isfinite(g_demo).all() and torch.isfinite(g_bg).all()
        # dL/dc_demo = 1/N, dL/dc_bg = −softmax(log ẑ − c): the gradient of the paper's §4.1
        np.testing.assert_allclose(g_demo.numpy(), 1.0 / len(demo))
        np.testing.assert_allclose(g_bg.numpy(), -torch.softmax(log_w - bg.detach(), 0).numpy(), atol=1e-12)
        assert 0.0 < terms.ess <= 1.0
    huge = np.array([[-1e5, 3.0], [-2e5, -1e5], [0.0, -np.inf]])
    w = log_fusion_weights(huge, np.log([0.5, 0.5]))
    assert np.all(np.isfinite(w)) and np.isclose(np.logaddexp.reduce(w), 0.0)


def test_learner_with_extreme_costs_stays_finite() -> None:
    learner = _learner(learning_rate=1e-3)
    with torch.no_grad():
        learner.cost.A.weight.mul_(3000.0)  # per-step costs of 1e5 and more
    costs = learner.cost.evaluate(learner.store.X, learner.store.U)
    assert costs.min() > 1e4
    out = learner.update(5)
    assert all(np.isfinite(v) for v in out.values())
    assert all(torch.isfinite(p).all() for p in learner.cost.parameters())


def test_objective_without_demos_in_background_is_unbounded() -> None:
    """Paper §4.3: without the demos in the background batch the objective becomes unbounded."""
    kw = dict(learning_rate=3e-2, demo_batch_size=10, sample_batch_size=16, lcr_weight=0.0, mono_weight=0.0,
              unbounded_threshold=200.0)
    bounded = _learner(demos_in_background=True, **kw)
    out = bounded.update(400)
    assert out["final_loss"] > -200.0
    unbounded = _learner(demos_in_background=False, **kw)
    losses = []
    with pytest.raises(UnboundedObjectiveError, match="demos_in_background"):
        for _ in range(400):
            losses.append(unbounded.update(1)["final_loss"])
    assert len(losses) < 400 and losses[-1] < losses[0] - 50.0


@pytest.mark.parametrize("kind", ["nn", "quadratic"])
def test_start_relative_cannot_tell_demos_from_samples_by_their_start(kind: str) -> None:
    # demos and samples that rest at their start, apart only in where they start (the context: a
    # target, a cube): scored relative to the start each trajectory costs 0, so the objective is
    # log Σ ẑ_j = 0 whatever θ; scored absolutely the cost tells them apart by the start alone
    rng = np.random.default_rng(3)
    s = IOCSettings(hidden=(6, 5), features=4, demo_batch_size=0, sample_batch_size=0, lcr_weight=0.1,
                    mono_weight=0.5, start_relative=True)
    demo_X = np.repeat(rng.normal(0.0, 1.0, (6, 1, DX)), T, axis=1)
    samp_X = np.repeat(rng.normal(2.0, 1.0, (8, 1, DX)), T, axis=1)
    zeros = lambda X: np.zeros((*X.shape[:2], DU))
    q = _controller(0.0, 1.0)
    for seed in (0, 1):
        losses = {}
        for relative in (True, False):
            settings = dataclasses.replace(s, start_relative=relative)
            learner = CostLearner(build_cost(kind, DX, DU, settings, seed=seed), demo_X, zeros(demo_X), settings,
                                  seed=seed)
            learner.add_samples(samp_X, zeros(samp_X), q)
            losses[relative] = learner.objective({0: (np.arange(6), np.arange(8))})[1]
        assert losses[True]["ioc"] == pytest.approx(0.0, abs=1e-9)
        assert losses[True]["loss"] == pytest.approx(0.0, abs=1e-9)
        assert abs(losses[False]["ioc"]) > 1e-3
