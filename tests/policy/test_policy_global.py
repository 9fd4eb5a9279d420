"""The global policy of mirror-descent GPS: the S-step recovers LQR gains, the C-step's KL toward it
holds, and its state restores exactly."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gcl.errors import UserError
from gcl.policy import LinearGaussianController, TrajectoryOptimizer, TrajOptSettings, forward, kl_divergence
from gcl.policy.global_policy import GlobalPolicy
from gcl.policy.gps_settings import GlobalPolicySettings

from policy_linear_system import LinearQuadratic

STARTS = ([1.0, -1.0, 0.0, 0.0], [-1.0, 0.5, 0.0, 0.0], [0.3, 1.0, 0.0, 0.0], [-0.5, -1.0, 0.0, 0.0])


@pytest.fixture(autouse=True)
def _one_thread():
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


def _lqr_samples(lq: LinearQuadratic, seed: int = 0) -> tuple[LinearGaussianController, np.ndarray, np.ndarray]:
    """The LQR controller of the system (cov = Q_uu⁻¹, as the max-ent LQR gives) and 5 of its rollouts from
    each of four starts (one 'condition' each)."""
    K, Quu = lq.riccati()
    ctrl = LinearGaussianController(K, np.zeros((lq.T, lq.dU)), np.linalg.inv(Quu))
    rng = np.random.default_rng(seed)
    Zs = []
    for x0 in STARTS:
        lq.x0 = np.array(x0)
        Zs.append(lq.sample(ctrl, 5, rng)[0])
    return ctrl, np.concatenate(Zs), K


def test_the_s_step_recovers_the_lqr_gains_of_the_controllers() -> None:
    """On a linear system with a quadratic cost, π_θ regressed onto the LQR controllers at their samples
    has the LQR gains as its local linearisation (away from the last steps, where they change fast)."""
    lq = LinearQuadratic(T=60, x0_std=0.5)
    ctrl, Z, K = _lqr_samples(lq)
    settings = GlobalPolicySettings(steps=300)
    policy = GlobalPolicy(lq.dX, lq.dU, lq.T, settings, seed=0)
    losses = [policy.fit(Z, [ctrl], [0] * len(Z)) for _ in range(2)]
    assert losses[-1]["loss"] < 0.05 * losses[0]["loss_before"]
    lin = policy.linearize(Z)
    inner = slice(0, lq.T - 20)
    err = np.linalg.norm(lin.K[inner] - K[inner], axis=(1, 2)) / np.linalg.norm(K[inner], axis=(1, 2))
    assert float(err.mean()) < 0.1, err
    # the untrained network is far from it: the fit did the work
    fresh = GlobalPolicy(lq.dX, lq.dU, lq.T, settings, seed=0)
    fresh.z_scale, fresh.u_scale = policy.z_scale, policy.u_scale
    err0 = np.linalg.norm(fresh.linearize(Z).K[inner] - K[inner], axis=(1, 2)) / np.linalg.norm(K[inner], axis=(1, 2))
    assert float(err0.mean()) > 0.5
    # Σ_π is the inverse mean precision of the controllers
    assert np.allclose(policy.cov, np.linalg.inv(ctrl.inv_cov.mean(axis=0)))


def test_the_c_step_keeps_the_kl_to_the_global_policy_within_epsilon() -> None:
    """The trajectory update with the policy's linearisation as q̄: KL(q_new ‖ π̄_θ) ≤ ε(1 + tol) under the
    dynamics, the constraint active (the unconstrained optimum is further away)."""
    lq = LinearQuadratic(x0_std=0.5)
    ctrl, Z, _ = _lqr_samples(lq)
    policy = GlobalPolicy(lq.dX, lq.dU, lq.T, GlobalPolicySettings(steps=50), seed=1)
    policy.fit(Z, [ctrl], [0] * len(Z))  # a rough fit: π̄ differs from the LQR optimum
    reference = policy.linearize(Z[:5])
    lq.x0 = np.array(STARTS[0])
    x0_mean, x0_cov = lq.x0, 0.25 * np.eye(lq.dX)
    dynamics = lq.true_dynamics()
    eps = 0.05
    opt = TrajectoryOptimizer(TrajOptSettings(kl_step=eps, adapt_step=False, max_ent=True))
    start = LinearGaussianController(np.zeros_like(ctrl.K), np.zeros_like(ctrl.k), ctrl.cov * 4.0)
    result = opt.update(start, dynamics, x0_mean, x0_cov, lq.expansion(), reference=reference)
    mu, sigma = forward(result.controller, dynamics, x0_mean, x0_cov)
    kl = float(kl_divergence(result.controller, reference, mu, sigma).sum())
    target = eps * lq.T
    assert kl <= target * (1 + opt.settings.kl_tolerance) + 1e-9
    assert kl == pytest.approx(result.kl, rel=1e-9)
    # without the constraint (tiny η) the optimum is further from π̄ than ε: the constraint was active
    loose = TrajectoryOptimizer(TrajOptSettings(kl_step=1e6, adapt_step=False, max_ent=True))
    free = loose.update(start, dynamics, x0_mean, x0_cov, lq.expansion(), reference=reference)
    mu_f, sigma_f = forward(free.controller, dynamics, x0_mean, x0_cov)
    assert float(kl_divergence(free.controller, reference, mu_f, sigma_f).sum()) > target * 1.5


def test_the_demo_term_pulls_the_policy_toward_the_demos_actions() -> None:
    """With demo_weight λ the S-step also regresses on the demos: where the demos' actions differ from
    the controller's, π_θ's mean at the demo states moves toward the demos with λ; λ = 0 ignores them.
    Σ_π stays the controllers' (the demos carry no precision of their own)."""
    lq = LinearQuadratic(T=30, x0_std=0.5)
    ctrl, Z, _ = _lqr_samples(lq)
    Zd = Z[:4] + 0.05
    Ud = np.einsum("tux,ntx->ntu", ctrl.K, Zd) + 1.0  # the expert pushes 1 harder than the controller
    gaps = {}
    for weight in (0.0, 1.0, 10.0):
        policy = GlobalPolicy(lq.dX, lq.dU, lq.T, GlobalPolicySettings(steps=300, demo_weight=weight), seed=0)
        for _ in range(2):
            policy.fit(Z, [ctrl], [0] * len(Z), demos=(Zd, Ud))
        t = np.tile(np.arange(lq.T), len(Zd))
        gaps[weight] = float(np.abs(policy.mean(Zd.reshape(-1, lq.dX), t) - Ud.reshape(-1, lq.dU)).mean())
        assert np.allclose(policy.cov, np.linalg.inv(ctrl.inv_cov.mean(axis=0)))
    assert gaps[0.0] > 0.8  # the controller's actions, 1 off the demos'
    assert gaps[0.0] > gaps[1.0] > gaps[10.0]
    assert gaps[10.0] < 0.3
    with pytest.raises(UserError, match="demos: expected"):
        policy.fit(Z, [ctrl], [0] * len(Z), demos=(Zd[:, :-1], Ud))


def test_state_restores_exactly_and_continues_identically() -> None:
    lq = LinearQuadratic()
    ctrl, Z, _ = _lqr_samples(lq)
    a = GlobalPolicy(lq.dX, lq.dU, lq.T, GlobalPolicySettings(steps=20), seed=2)
    a.fit(Z, [ctrl], [0] * len(Z))
    b = GlobalPolicy.restore(a.state_arrays(), a.state_json())
    assert np.array_equal(a.mean(Z[0], np.arange(lq.T)), b.mean(Z[0], np.arange(lq.T)))
    ra, rb = a.fit(Z, [ctrl], [0] * len(Z)), b.fit(Z, [ctrl], [0] * len(Z))
    assert ra == rb
    for key, value in a.state_arrays().items():
        assert np.array_equal(value, b.state_arrays()[key]), key


def test_bad_shapes_are_one_line_errors() -> None:
    policy = GlobalPolicy(4, 2, 10)
    with pytest.raises(UserError, match=r"expected shape \(M, 10, 4\)"):
        policy.linearize(np.zeros((3, 9, 4)))
    with pytest.raises(UserError, match="one controller"):
        policy.fit(np.zeros((3, 10, 4)), [], [0, 0])
