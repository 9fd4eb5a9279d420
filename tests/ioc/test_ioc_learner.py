"""CostLearner: save/load/resume exactness through safetensors + JSON, cached log q, input checks."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from gcl.config import SettingError
from gcl.errors import UserError
from gcl.ioc import CostLearner, IOCSettings, build_cost, fit_demo_density
from gcl.policy import LinearGaussianController

T, DX, DU = 6, 3, 2


class CountingController(LinearGaussianController):
    """A real controller that counts the trajectories it evaluates (to check the log q cache)."""

    evaluated = 0

    def log_prob(self, X, U):
        CountingController.evaluated += int(np.asarray(X).shape[0])
        return super().log_prob(X, U)


def _controller(seed: int, cls=LinearGaussianController):
    rng = np.random.default_rng(seed)
    return cls(0.1 * rng.normal(size=(T, DU, DX)), rng.normal(size=(T, DU)), np.broadcast_to(0.5 * np.eye(DU), (T, DU, DU)))


def _trajectories(seed: int, n: int):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, T, DX)).cumsum(axis=1), rng.normal(size=(n, T, DU))


def _learner(kind: str = "nn", seed: int = 4, **kw) -> CostLearner:
    s = IOCSettings(**{"hidden": (8, 8), "features": 5, "learning_rate": 1e-2, "demo_batch_size": 3,
                       "sample_batch_size": 4, **kw})
    learner = CostLearner(build_cost(kind, DX, DU, s, seed=seed), *_trajectories(0, 7), s, seed=seed,
                          progress=False)
    learner.add_samples(*_trajectories(1, 5), _controller(1))
    learner.add_samples(*_trajectories(2, 5), _controller(2))
    return learner


def _round_trip(learner: CostLearner, tmp_path) -> CostLearner:
    save_file(learner.state_arrays(), str(tmp_path / "learner.safetensors"))
    (tmp_path / "learner.json").write_text(json.dumps(learner.state_json()))
    return CostLearner.restore(load_file(str(tmp_path / "learner.safetensors")),
                               json.loads((tmp_path / "learner.json").read_text()))


@pytest.mark.parametrize("kind", ["nn", "quadratic"])
def test_save_restore_resumes_bit_for_bit(kind: str, tmp_path) -> None:
    a = _learner(kind)
    a.update(15)
    b = _round_trip(a, tmp_path)
    for learner in (a, b):
        learner.add_samples(*_trajectories(3, 4), _controller(3))
    out_a, out_b = a.update(20), b.update(20)
    assert out_a == out_b
    sa, sb = a.state_arrays(), b.state_arrays()
    assert sa.keys() == sb.keys()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert a.state_json() == b.state_json()


def test_same_seed_same_result_and_seed_matters() -> None:
    a, b, c = _learner(), _learner(), _learner(seed=5)
    assert a.update(10) == b.update(10)
    assert a.update(3) != c.update(3)


def test_log_q_is_cached_when_samples_are_added() -> None:
    s = IOCSettings(hidden=(4, 4), features=3, learning_rate=1e-3)
    learner = CostLearner(build_cost("nn", DX, DU, s, seed=0), *_trajectories(0, 7), s, seed=0, progress=False)
    controllers = [_controller(i, CountingController) for i in range(1, 5)]
    CountingController.evaluated = 0
    for i, q in enumerate(controllers):
        learner.add_samples(*_trajectories(10 + i, 5), q)
    # each batch is scored under every controller so far; a new controller scores the stored data once
    new_batches = sum(5 * (i + 1) for i in range(4))
    new_controllers = sum(7 + 5 * i for i in range(4))
    assert CountingController.evaluated == new_batches + new_controllers
    store = learner.store
    fresh = np.stack([store.demo_density.log_prob(store.X, store.U)] +
                     [LinearGaussianController(q.K, q.k, q.cov).log_prob(store.X, store.U) for q in controllers], axis=1)
    np.testing.assert_allclose(store.sample_log_q, fresh, rtol=1e-12)
    # the same controller again adds no mixture component
    learner.add_samples(*_trajectories(20, 2), controllers[0])
    assert len(learner.samplers) == 4 and learner.num_samples == 22


def test_bad_input_names_episode_and_field() -> None:
    X, U = _trajectories(0, 4)
    X[2, 3, 1] = np.nan
    s = IOCSettings(learning_rate=1e-3)
    with pytest.raises(UserError, match="demos: episode 2: states"):
        CostLearner(build_cost("affine", DX, DU, s, seed=0), X, U, s, seed=0, progress=False)
    learner = _learner()
    Xs, Us = _trajectories(1, 3)
    Us[1, 0, 0] = np.inf
    with pytest.raises(UserError, match="samples: episode 1: actions"):
        learner.add_samples(Xs, Us, _controller(1))
    with pytest.raises(UserError, match="samples: states"):
        learner.add_samples(Xs[:, :4], Us[:, :4], _controller(1))
    fresh = CostLearner(build_cost("affine", DX, DU, s, seed=0), *_trajectories(0, 4), s, seed=0, progress=False)
    with pytest.raises(UserError, match="no background samples"):
        fresh.update(1)
    with pytest.raises(SettingError, match="^method: 'maxent' is not one of gcl, relent, piirl, bc$"):
        IOCSettings(method="maxent")


def test_update_reports_and_regularisers_act() -> None:
    learner = _learner(lcr_weight=1.0, mono_weight=1.0)
    out = learner.update(5)
    for key in ("loss", "ioc", "lcr", "mono", "log_partition", "ess", "final_loss", "steps", "samples", "samplers"):
        assert key in out and np.isfinite(out[key])
    assert out["steps"] == 5 and out["samples"] == 10 and out["samplers"] == 2
    assert out["lcr"] > 0 and out["loss"] >= out["ioc"]
    plain = _learner(lcr_weight=0.0, mono_weight=0.0).update(5)
    assert plain["lcr"] == 0 and plain["mono"] == 0 and plain["loss"] == plain["ioc"]


def test_single_demo_density_stays_broad() -> None:
    """One demo: residuals vanish, so the covariance floor (ridge × pooled action variance) must carry it."""
    X, U = _trajectories(0, 1)
    density = fit_demo_density(X, U, 0.1)
    floor = 0.1 * U.reshape(-1, DU).var(axis=0).mean()
    assert np.linalg.eigvalsh(density.cov).min() >= 0.999 * floor
    s = IOCSettings(hidden=(8, 8), features=5, learning_rate=1e-2)
    learner = CostLearner(build_cost("nn", DX, DU, s, seed=0), X, U, s, seed=0, progress=False)
    learner.add_samples(*_trajectories(1, 6), _controller(1))
    out = learner.update(100)
    assert np.isfinite(out["final_loss"]) and out["final_loss"] > -learner.unbounded_threshold


def test_restore_of_incomplete_state_is_a_user_error() -> None:
    learner = _learner()
    learner.update(2)
    arrays, meta = learner.state_arrays(), learner.state_json()
    with pytest.raises(UserError, match="samples.X: missing"):
        CostLearner.restore({k: v for k, v in arrays.items() if k != "samples.X"}, meta)
    with pytest.raises(UserError, match="version"):
        CostLearner.restore(arrays, {**meta, "version": 99})
    with pytest.raises(UserError, match="settings.temperature: unknown setting"):
        CostLearner.restore(arrays, {**meta, "settings": {**meta["settings"], "temperature": 1.0}})
