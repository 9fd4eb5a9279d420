"""Regularisers of paper §5: g_lcr (Eq. 5) and g_mono (Eq. 6) — values, and their effect in learning."""

from __future__ import annotations

import numpy as np
import torch

from gcl.ioc import CostLearner, IOCSettings, build_cost, g_lcr, g_mono
from gcl.policy import LinearGaussianController


def test_values() -> None:
    c = torch.tensor([[0.0, 1.0, 2.0, 3.0], [0.0, 1.0, 0.0, 1.0], [3.0, 2.0, 4.5, 4.0]], dtype=torch.float64)
    np.testing.assert_allclose(g_lcr(c).numpy(), [0.0, 4.0 + 4.0, 3.5 ** 2 + 3.0 ** 2])
    np.testing.assert_allclose(g_mono(c).numpy(), [0.0, 0.0, 1.5 ** 2])
    np.testing.assert_allclose(g_mono(c, margin=-1.0).numpy(), [3 * 4.0, 4.0 + 0.0 + 4.0, 0.0 + 3.5 ** 2 + 0.5 ** 2])


def _trained_state_costs(lcr: float, mono: float, margin: float = 0.0) -> torch.Tensor:
    T, rng = 10, np.random.default_rng(0)
    demo_X = np.cumsum(rng.normal(0.3, 0.2, size=(12, T, 2)), axis=1)
    demo_U = rng.normal(size=(12, T, 1))
    s = IOCSettings(hidden=(10, 10), features=5, learning_rate=1e-2, demo_batch_size=6, sample_batch_size=6,
                    lcr_weight=lcr, mono_weight=mono, mono_margin=margin)
    learner = CostLearner(build_cost("nn", 2, 1, s, seed=0), demo_X, demo_U, s, seed=0, progress=False)
    q = LinearGaussianController(np.zeros((T, 1, 2)), np.zeros((T, 1)), np.ones((T, 1, 1)))
    learner.add_samples(rng.normal(size=(12, T, 2)).cumsum(axis=1), rng.normal(size=(12, T, 1)), q)
    learner.update(150)
    with torch.no_grad():
        return learner.cost.state_cost(torch.from_numpy(demo_X))


def test_regularisers_shape_the_learned_cost() -> None:
    free = _trained_state_costs(0.0, 0.0)
    smooth = _trained_state_costs(10.0, 0.0)
    mono = _trained_state_costs(0.0, 100.0)
    assert g_lcr(smooth).mean() < 0.5 * g_lcr(free).mean()
    # margin 0: demo costs must not increase along the demo
    assert g_mono(free, margin=0.0).mean() > 0.1
    assert g_mono(mono, margin=0.0).mean() < 0.5 * g_mono(free, margin=0.0).mean()
