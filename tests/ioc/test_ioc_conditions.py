"""One shared cost c_θ learned from several conditions (initial states), each with its own log Z_c.

p(τ|c) = exp(−c_θ(τ))/Z_c, L(θ) = Σ_c w_c [1/N_c Σ_{demos(c)} c_θ(τ_i) + log Z_c]. The consistency
experiment of Appendix B (ioc_lq_problem) on two conditions x_1 = −1 and x_1 = +1 with one true
cost c* = ½(x − 1)² + u²: p*_c ∝ exp(−c*) from x_1 of condition c. Metric: KL(p*_c ‖ p_θ,c) in closed
form per condition. Pooling both conditions under one label models p(x_1 = c) ∝ Z_c, so the learned
cost is pushed towards Z_{−1} = Z_{+1} (equal demo counts) instead of towards c*. Measured (seeded,
quadratic cost): shared 0.0031 / 0.0029 nats, pooled 0.197 / 0.171 (seed 1: 0.008 / 0.013 vs 0.247 /
0.176; affine cost: 0.0003 / 0.0002 vs 0.479 / 0.209; RelEnt with one fixed broad sampler per
condition: 0.0042 / 0.0036 vs 0.264 / 0.219). The test demands < 0.1 on both conditions shared,
and pooled above 0.1 on at least one condition with a total at least 5× the shared one.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

import ioc_lq_problem as lq
from gcl.errors import UserError
from gcl.ioc import CostLearner, IOCSettings, build_cost, fit_demo_density
from gcl.policy import LinearGaussianController

RECOVERED_KL = 0.1
POOLED_WORSE_FACTOR = 5.0
X0S = (-1.0, 1.0)


def _broad() -> LinearGaussianController:
    return LinearGaussianController(np.zeros((lq.T, 1, 1)), np.zeros((lq.T, 1)), np.ones((lq.T, 1, 1)))


def _learn_two_conditions(pooled: bool) -> list[float]:
    """Algorithm 1 on both conditions with one learner; the MaxEnt policy step is solved exactly
    (soft LQR) and sampled from each condition's x_1. Returns KL(p*_c ‖ p_θ,c) per condition."""
    p_star = lq.maxent_controller(*lq.true_cost_quadratic())
    rng = np.random.default_rng(1)
    demos = [lq.sample(p_star, 200, rng, x0) for x0 in X0S]
    X, U = np.concatenate([d[0] for d in demos]), np.concatenate([d[1] for d in demos])
    labels = np.zeros(len(X), dtype=np.int64) if pooled else np.repeat([0, 1], 200)
    settings = IOCSettings(method="gcl", learning_rate=0.05, demo_batch_size=50, sample_batch_size=100,
                           lcr_weight=0.0, mono_weight=0.0, w_u=1e-3)
    cost = build_cost("quadratic", 1, 1, settings, seed=0)
    learner = CostLearner(cost, X, U, settings, demo_conditions=labels, seed=0, progress=False)
    sample_rng = np.random.default_rng(2)
    q = _broad()
    for _ in range(5):
        for c, x0 in enumerate(X0S):
            learner.add_samples(*lq.sample(q, 50, sample_rng, x0), q, condition=0 if pooled else c)
        learner.update(300)
        p_theta = lq.maxent_controller(*lq.learned_quadratic(cost))
        if p_theta is None:
            return [np.inf, np.inf]
        q = p_theta
    return [lq.kl(p_star, q, x0) for x0 in X0S]


def test_shared_cost_recovers_p_star_on_both_conditions_and_pooling_does_not() -> None:
    shared = _learn_two_conditions(pooled=False)
    pooled = _learn_two_conditions(pooled=True)
    assert max(shared) < RECOVERED_KL, shared
    assert max(pooled) > RECOVERED_KL, pooled
    assert sum(pooled) > POOLED_WORSE_FACTOR * sum(shared), (shared, pooled)


# -- the learner with conditions -----------------------------------------------------------------
T, DX, DU = 6, 3, 2
LABELS = np.array([5, 2, 5, 2, 2, 5, 5])  # condition labels need not be 0..C−1


def _controller(seed: int) -> LinearGaussianController:
    rng = np.random.default_rng(seed)
    return LinearGaussianController(0.1 * rng.normal(size=(T, DU, DX)), rng.normal(size=(T, DU)),
                                    np.broadcast_to(0.5 * np.eye(DU), (T, DU, DU)).copy())


def _trajectories(seed: int, n: int):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, T, DX)).cumsum(axis=1), rng.normal(size=(n, T, DU))


SEED = 4  # of the cost's weights and of the learner's batches


def _settings(**kw) -> IOCSettings:
    return IOCSettings(**{"hidden": (8, 8), "features": 5, "learning_rate": 1e-2, "demo_batch_size": 2,
                          "sample_batch_size": 3, **kw})


def _learner(kind: str = "nn", **kw) -> CostLearner:
    s = _settings(**kw)
    learner = CostLearner(build_cost(kind, DX, DU, s, seed=SEED), *_trajectories(0, len(LABELS)), s,
                          demo_conditions=LABELS, seed=SEED, progress=False)
    learner.add_samples(*_trajectories(1, 5), _controller(1), condition=2)
    learner.add_samples(*_trajectories(2, 4), _controller(2), condition=5)
    if s.method == "gcl":
        learner.add_samples(*_trajectories(3, 4), _controller(3), condition=2)
    return learner


def test_shared_objective_is_the_mean_of_the_conditions_objectives() -> None:
    """Σ_c w_c L_c with w_c = ½ equals the mean of two single-condition learners on the same cost,
    each condition's demos, samples and fusion weights, loss and gradient alike."""
    s = _settings(lcr_weight=0.0, mono_weight=0.0)
    X, U = _trajectories(0, len(LABELS))
    shared = _learner(lcr_weight=0.0, mono_weight=0.0)
    singles = {c: CostLearner(shared.cost, X[LABELS == c], U[LABELS == c], s, seed=SEED, progress=False)
               for c in (2, 5)}
    singles[2].add_samples(*_trajectories(1, 5), _controller(1))
    singles[5].add_samples(*_trajectories(2, 4), _controller(2))
    singles[2].add_samples(*_trajectories(3, 4), _controller(3))
    batches = {2: (np.array([2, 0]), np.array([1, 4, 8])), 5: (np.array([3, 1]), np.array([0, 2, 3]))}
    params = list(shared.cost.parameters())
    loss, parts = shared.objective(batches)
    grads = torch.autograd.grad(loss, params)
    single_losses = [singles[c].batch_objective(*batches[c])[0] for c in (2, 5)]
    mean = 0.5 * (single_losses[0] + single_losses[1])
    mean_grads = torch.autograd.grad(mean, params)
    assert float(loss.detach()) == pytest.approx(float(mean.detach()), rel=1e-12)
    for g, h in zip(grads, mean_grads, strict=True):
        torch.testing.assert_close(g, h, rtol=1e-10, atol=1e-12)
    assert parts["ioc.2"] == pytest.approx(float(single_losses[0].detach()), rel=1e-12)
    assert parts["ioc.5"] == pytest.approx(float(single_losses[1].detach()), rel=1e-12)


def test_each_condition_has_its_own_demo_density_and_log_q_table() -> None:
    """A sample is scored only under its own condition's demo density and samplers."""
    learner = _learner()
    X, U = _trajectories(0, len(LABELS))
    assert learner.conditions == [2, 5] and learner.num_demos == 7 and learner.num_samples == 13
    for c, n_samplers in ((2, 2), (5, 1)):
        store = learner.stores[c]
        density = fit_demo_density(X[LABELS == c], U[LABELS == c], learner.settings.demo_density_ridge)
        for f in ("K", "k", "cov"):
            np.testing.assert_array_equal(getattr(store.demo_density, f), getattr(density, f))
        assert len(store.samplers) == n_samplers
        columns = [store.demo_density] + store.samplers
        np.testing.assert_allclose(store.sample_log_q, np.stack([q.log_prob(store.X, store.U) for q in columns], 1),
                                   rtol=1e-12)
        np.testing.assert_allclose(store.demo_log_q,
                                   np.stack([q.log_prob(store.demo_X, store.demo_U) for q in columns], 1), rtol=1e-12)
    assert len(learner.samplers) == 3


def test_update_skips_conditions_without_samples_and_reports_per_condition() -> None:
    s = _settings()
    learner = CostLearner(build_cost("nn", DX, DU, s, seed=SEED), *_trajectories(0, len(LABELS)), s,
                          demo_conditions=LABELS, seed=SEED, progress=False)
    learner.add_samples(*_trajectories(1, 5), _controller(1), condition=5)
    out = learner.update(3)
    assert "ioc.5" in out and "ioc.2" not in out and out["ioc"] == pytest.approx(out["ioc.5"])
    learner.add_samples(*_trajectories(2, 5), _controller(2), condition=2)
    out = learner.update(3)
    assert out["ioc"] == pytest.approx(0.5 * (out["ioc.2"] + out["ioc.5"]))
    assert all(np.isfinite(out[f"{k}.{c}"]) for k in ("ioc", "ess", "log_partition") for c in (2, 5))


def test_fixed_sampler_is_one_per_condition() -> None:
    for method in ("relent", "piirl"):
        learner = _learner(method=method)
        assert [len(learner.stores[c].samplers) for c in (2, 5)] == [1, 1]
        learner.add_samples(*_trajectories(4, 2), _controller(1), condition=2)
        with pytest.raises(UserError, match="condition 5 only"):
            learner.add_samples(*_trajectories(4, 2), _controller(1), condition=5)


def test_two_conditions_resume_bit_for_bit(tmp_path) -> None:
    a = _learner()
    a.update(12)
    save_file(a.state_arrays(), str(tmp_path / "learner.safetensors"))
    (tmp_path / "learner.json").write_text(json.dumps(a.state_json()))
    b = CostLearner.restore(load_file(str(tmp_path / "learner.safetensors")),
                            json.loads((tmp_path / "learner.json").read_text()))
    assert b.conditions == [2, 5] and a.state_json()["conditions"] == [2, 5]
    for c in (2, 5):
        for f in ("K", "k", "cov"):
            np.testing.assert_array_equal(getattr(a.stores[c].demo_density, f), getattr(b.stores[c].demo_density, f))
    for learner in (a, b):
        learner.add_samples(*_trajectories(5, 3), _controller(5), condition=5)
        learner.add_samples(*_trajectories(6, 3), _controller(1), condition=2)
    out_a, out_b = a.update(15), b.update(15)
    assert out_a == out_b
    sa, sb = a.state_arrays(), b.state_arrays()
    assert sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)
    assert a.state_json() == b.state_json()
    arrays, meta = a.state_arrays(), a.state_json()
    for key in ("demos.condition", "demo_density.5.cov", "log_q.2.samples"):
        with pytest.raises(UserError, match=f"{key}: missing"):
            CostLearner.restore({k: v for k, v in arrays.items() if k != key}, meta)
    with pytest.raises(UserError, match="demos.condition: labels"):
        CostLearner.restore(arrays, {**meta, "conditions": [2, 7]})
    with pytest.raises(UserError, match="num_samplers: 1 counts for 2 conditions"):
        CostLearner.restore(arrays, {**meta, "num_samplers": [2]})


def test_bad_conditions_are_user_errors() -> None:
    s = _settings()
    X, U = _trajectories(0, len(LABELS))
    with pytest.raises(UserError, match="demos: conditions"):
        CostLearner(build_cost("nn", DX, DU, s, seed=SEED), X, U, s, demo_conditions=LABELS[:5], seed=SEED)
    with pytest.raises(UserError, match="demos: conditions"):
        CostLearner(build_cost("nn", DX, DU, s, seed=SEED), X, U, s, demo_conditions=LABELS + 0.5, seed=SEED)
    learner = _learner()
    with pytest.raises(UserError, match="samples: condition 3: no demos"):
        learner.add_samples(*_trajectories(1, 2), _controller(1), condition=3)
    with pytest.raises(UserError, match="stores"):
        learner.batch_objective(np.arange(2), np.arange(3))
