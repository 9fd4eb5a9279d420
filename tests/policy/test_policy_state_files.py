"""Per-condition state through real files: safetensors for arrays, JSON for metadata; exact resume."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from safetensors.numpy import load_file, save_file

from gcl.policy import (DynamicsPrior, DynamicsPriorSettings, LinearGaussianController, TrajectoryOptimizer,
                        TrajOptSettings, fit_dynamics, init_random_controller, initial_state_distribution)
from policy_linear_system import LinearQuadratic


def _iteration(sys: LinearQuadratic, ctrl: LinearGaussianController, prior: DynamicsPrior,
               opt: TrajectoryOptimizer, seed: int) -> LinearGaussianController:
    X, U = sys.sample(ctrl, 5, np.random.default_rng(seed))
    prior.update(X, U)
    return opt.update(ctrl, fit_dynamics(X, U, prior), *initial_state_distribution(X), sys.expansion()).controller


def test_state_through_safetensors_and_json_resumes_exactly(tmp_path: Path) -> None:
    sys = LinearQuadratic()
    ctrl = init_random_controller(sys.x0, sys.dU, sys.T, variance=1.0)
    prior = DynamicsPrior(DynamicsPriorSettings(), seed=7)
    opt = TrajectoryOptimizer(TrajOptSettings(kl_step=0.5, max_ent=True, min_step_mult=0.01, max_step_mult=10.0))
    for seed in range(3):
        ctrl = _iteration(sys, ctrl, prior, opt, seed)

    arrays = ctrl.to_arrays() | prior.state_arrays() | opt.state_arrays()
    save_file(arrays, str(tmp_path / "state.safetensors"))
    (tmp_path / "state.json").write_text(json.dumps({"prior": prior.state_json(), "optimizer": opt.state_json()}))

    loaded = load_file(str(tmp_path / "state.safetensors"))
    meta = json.loads((tmp_path / "state.json").read_text())
    ctrl2 = LinearGaussianController.from_arrays(loaded)
    prior2 = DynamicsPrior.restore(loaded, meta["prior"])
    opt2 = TrajectoryOptimizer.restore(loaded, meta["optimizer"])

    for seed in (3, 4):
        ctrl = _iteration(sys, ctrl, prior, opt, seed)
        ctrl2 = _iteration(sys, ctrl2, prior2, opt2, seed)
    for name in ("K", "k", "cov"):
        np.testing.assert_array_equal(getattr(ctrl2, name), getattr(ctrl, name))
    assert (opt2.eta, opt2.step_mult) == (opt.eta, opt.step_mult)
