"""Costs of Eq. 2 (neural, affine) and the quadratic cost: values, derivatives vs finite differences,
the expansion about the sample mean, seeding and weight round trips."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gcl.errors import UserError
from gcl.ioc import IOCSettings, build_cost, cost_state_arrays, restore_cost

KINDS = ("nn", "affine", "quadratic")
SETTINGS = IOCSettings(hidden=(9, 7), features=6, w_u=0.3)
SEED = 3


def _data(seed: int = 0, N: int = 3, T: int = 4, dX: int = 3, dU: int = 2):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(N, T, dX)), rng.normal(size=(N, T, dU))


def _fitted_cost(kind: str, inputs: tuple | None = None):
    cost = build_cost(kind, 3, 2, SETTINGS, seed=SEED, inputs=inputs)
    X, _ = _data(9, N=20)
    cost.fit_normaliser(2.0 * X + 0.5, SETTINGS.std_floor)
    return cost


def _derivs(cost, X: np.ndarray, U: np.ndarray):
    with torch.no_grad():
        return cost.derivatives(torch.from_numpy(X), torch.from_numpy(U))


def _step_cost(cost, x: np.ndarray, u: np.ndarray) -> float:
    return float(cost.evaluate(x[None, None], u[None, None])[0, 0])


@pytest.mark.parametrize("inputs", [None, (0, 2), ((0, 2), 1)])
@pytest.mark.parametrize("kind", KINDS)
def test_derivatives_match_finite_differences(kind: str, inputs: tuple | None) -> None:
    cost = _fitted_cost(kind, inputs)
    X, U = _data()
    d = _derivs(cost, X, U)
    np.testing.assert_allclose(d.l.numpy(), cost.evaluate(X, U), rtol=1e-12, atol=1e-12)
    eps = 1e-6
    for n, t in ((0, 0), (1, 2), (2, 3)):
        x, u = X[n, t], U[n, t]
        z = np.concatenate([x, u])
        grad = np.concatenate([d.lx[n, t].numpy(), d.lu[n, t].numpy()])
        hess = np.block([[d.lxx[n, t].numpy(), d.lux[n, t].numpy().T], [d.lux[n, t].numpy(), d.luu[n, t].numpy()]])
        fd_grad = np.zeros(5)
        fd_hess = np.zeros((5, 5))
        for i in range(5):
            e = np.zeros(5)
            e[i] = eps
            zp, zm = z + e, z - e
            fd_grad[i] = (_step_cost(cost, zp[:3], zp[3:]) - _step_cost(cost, zm[:3], zm[3:])) / (2 * eps)
            gp = _derivs(cost, zp[None, None, :3], zp[None, None, 3:])
            gm = _derivs(cost, zm[None, None, :3], zm[None, None, 3:])
            gpv = np.concatenate([gp.lx[0, 0].numpy(), gp.lu[0, 0].numpy()])
            gmv = np.concatenate([gm.lx[0, 0].numpy(), gm.lu[0, 0].numpy()])
            fd_hess[:, i] = (gpv - gmv) / (2 * eps)
        np.testing.assert_allclose(grad, fd_grad, rtol=1e-5, atol=1e-6)
        # ‖A y + b‖² with ReLU y: Gauss-Newton is the exact Hessian almost everywhere
        np.testing.assert_allclose(hess, fd_hess, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("kind", KINDS)
def test_expansion_about_the_sample_mean(kind: str) -> None:
    cost = _fitted_cost(kind)
    X, U = _data(1, N=5, T=6)
    e = cost.expand(X, U)
    assert e.horizon == 6 and e.lxx.shape == (6, 3, 3) and e.lux.shape == (6, 2, 3)
    for a in (e.l, e.lx, e.lu, e.lxx, e.luu, e.lux):
        assert a.dtype == np.float64 and np.all(np.isfinite(a))
    np.testing.assert_allclose(e.x_ref, X.mean(0))
    np.testing.assert_allclose(e.u_ref, U.mean(0))
    np.testing.assert_allclose(e.lxx, np.swapaxes(e.lxx, 1, 2), atol=1e-12)
    if kind != "nn":
        # exact for costs that are quadratic in (x, u): the model reproduces the cost anywhere
        rng = np.random.default_rng(5)
        Xq, Uq = rng.normal(size=(1, 6, 3)), rng.normal(size=(1, 6, 2))
        dx, du = Xq[0] - e.x_ref, Uq[0] - e.u_ref
        model = (e.l + np.einsum("ti,ti->t", e.lx, dx) + np.einsum("ti,ti->t", e.lu, du)
                 + 0.5 * np.einsum("ti,tij,tj->t", dx, e.lxx, dx) + np.einsum("tu,tux,tx->t", du, e.lux, dx)
                 + 0.5 * np.einsum("ti,tij,tj->t", du, e.luu, du))
        np.testing.assert_allclose(model, cost.evaluate(Xq, Uq)[0], rtol=1e-10, atol=1e-10)
    else:
        # one sample: the expansion is the cost and derivatives at that sample
        e1 = cost.expand(X[:1], U[:1])
        d = _derivs(cost, X[:1], U[:1])
        np.testing.assert_allclose(e1.l, d.l[0].numpy())
        np.testing.assert_allclose(e1.lx, d.lx[0].numpy())
        np.testing.assert_allclose(e1.luu, d.luu[0].numpy())


@pytest.mark.parametrize("kind", KINDS)
def test_a_cost_of_some_inputs_ignores_the_others(kind: str) -> None:
    """§6.2: the cost sees chosen state dimensions only; its value and derivatives ignore the rest."""
    cost = _fitted_cost(kind, (0, 2))
    X, U = _data()
    moved = X.copy()
    moved[..., 1] += 3.0
    np.testing.assert_array_equal(cost.evaluate(moved, U), cost.evaluate(X, U))
    d = _derivs(cost, X, U)
    assert not d.lx[..., 1].any() and not d.lxx[..., 1, :].any() and not d.lxx[..., :, 1].any()
    assert not d.lux[..., 1].any() and d.lx[..., 0].abs().sum() > 0
    assert cost.spec()["inputs"] == [0, 2]
    back = restore_cost(cost_state_arrays(cost), cost.spec())
    np.testing.assert_array_equal(back.evaluate(X, U), cost.evaluate(X, U))
    for bad in ((), (0, 0), (3,)):
        with pytest.raises(UserError, match="inputs"):
            build_cost(kind, 3, 2, SETTINGS, seed=SEED, inputs=bad)


@pytest.mark.parametrize("kind", KINDS)
def test_a_cost_of_a_difference_is_the_same_wherever_the_pair_sits(kind: str) -> None:
    """§6.2's dish cost sees the gripper relative to the target: with input x_0 − x_2 (and x_1), a
    shift of both x_0 and x_2 changes neither the cost nor its derivatives, and they have no slope
    along that shift."""
    cost = _fitted_cost(kind, ((0, 2), 1))
    X, U = _data()
    shifted = X.copy()
    shifted[..., [0, 2]] += 1.7
    np.testing.assert_allclose(cost.evaluate(shifted, U), cost.evaluate(X, U), rtol=1e-12, atol=1e-12)
    d, e = _derivs(cost, X, U), _derivs(cost, shifted, U)
    np.testing.assert_allclose(e.lx.numpy(), d.lx.numpy(), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose((d.lx[..., 0] + d.lx[..., 2]).numpy(), 0.0, atol=1e-12)
    assert d.lx[..., 0].abs().sum() > 0
    assert cost.spec()["inputs"] == [[0, 2], 1]
    back = restore_cost(cost_state_arrays(cost), cost.spec())
    np.testing.assert_array_equal(back.evaluate(X, U), cost.evaluate(X, U))
    for bad in (((0, 0),), ((0, 3),), ((0, 2), (0, 2)), ((0, 1, 2),)):
        with pytest.raises(UserError, match="inputs"):
            build_cost(kind, 3, 2, SETTINGS, seed=SEED, inputs=bad)


def test_unbatched_expand_and_bad_shapes() -> None:
    cost = _fitted_cost("nn")
    X, U = _data()
    e = cost.expand(X[0], U[0])
    assert e.l.shape == (4,)
    with pytest.raises(UserError, match="cost expansion"):
        cost.expand(X[..., :2], U)


def test_seeded_build_and_weight_round_trip() -> None:
    a = build_cost("nn", 4, 2, IOCSettings(), seed=7)
    b = build_cost("nn", 4, 2, IOCSettings(), seed=7)
    c = build_cost("nn", 4, 2, IOCSettings(), seed=8)
    sa, sb, sc = cost_state_arrays(a), cost_state_arrays(b), cost_state_arrays(c)
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert not all(torch.equal(sa[k], sc[k]) for k in sa)
    X, U = _data(dX=4)
    back = restore_cost(sa, a.spec())
    np.testing.assert_array_equal(back.evaluate(X, U), a.evaluate(X, U))
    with pytest.raises(UserError, match="cost"):
        build_cost("deep", 4, 2, IOCSettings())


def test_paper_network_sizes() -> None:
    """Paper §6.1: from about 3,000 parameters (2D navigation) to 16,000 (peg insertion)."""
    small = build_cost("nn", 4, 2, IOCSettings(hidden=(42, 42), features=20)).num_parameters()
    large = build_cost("nn", 26, 7, IOCSettings(hidden=(42, 42), features=100)).num_parameters()
    assert 2500 < small < 3500 and 15000 < large < 18000
