"""The Newton solver's small dense algebra as straight elementwise code (`mjx_quad.lanes`):
each part against MJX's own step and against float64 solves."""

import jax
import numpy as np
import pytest

from mjx_quad import lanes, rollout, solver_loop

from conftest import TINY, crashing_states


def _spd(seed, b=6, nv=14):
    a = np.random.default_rng(seed).normal(size=(b, nv, nv))
    return (a @ a.transpose(0, 2, 1) * 0.01 + 0.02 * np.eye(nv)).astype(np.float32)


def test_solves_match_float64():
    """The Hessian's solve and the mass matrix's factor-then-solve (a vector and columns)."""
    rng = np.random.default_rng(0)
    mass = _spd(1)
    jac = rng.normal(size=(6, 76, 14)).astype(np.float32)
    weight = (rng.uniform(0, 10, (6, 76)) * (rng.random((6, 76)) > 0.5)).astype(np.float32)
    grad = rng.normal(size=(6, 14)).astype(np.float32)
    got = np.asarray(jax.jit(jax.vmap(
        lambda m, j, w, g: lanes.cho_solve(lanes.hessian(m, j, w), g)))(mass, jac, weight, grad))
    h = mass.astype(np.float64) + np.einsum("bri,br,brj->bij", jac, weight, jac)
    want = np.linalg.solve(h, grad.astype(np.float64)[..., None])[..., 0]
    np.testing.assert_allclose(got, want, rtol=1e-3, atol=1e-4 * np.abs(want).max())
    x = rng.normal(size=(6, 14, 3)).astype(np.float32)
    upper = jax.jit(jax.vmap(lanes.factor))(mass)
    np.testing.assert_allclose(np.asarray(upper), np.asarray(jax.vmap(
        lambda a: jax.scipy.linalg.cho_factor(a)[0])(mass)) * np.triu(np.ones((14, 14))),
        rtol=1e-4, atol=1e-5)
    cols = np.asarray(jax.jit(jax.vmap(lanes.solve_factored))(upper, x))
    vec = np.asarray(jax.jit(jax.vmap(lanes.solve_factored))(upper, x[..., 0]))
    want = np.linalg.solve(mass.astype(np.float64), x.astype(np.float64))
    np.testing.assert_allclose(cols, want, rtol=2e-3, atol=2e-3 * np.abs(want).max())
    np.testing.assert_allclose(vec, cols[..., 0], rtol=1e-6, atol=1e-6 * np.abs(want).max())


@pytest.fixture(scope="module")
def crashing():
    mx = rollout.make_mjx_model(TINY)
    states = crashing_states(mx, 8, seed=1, warmstart=True)
    return mx, states


def _step(mx, states, monkeypatch, parts):
    monkeypatch.setenv(lanes.ENV, parts)
    return np.asarray(jax.jit(jax.vmap(
        lambda s: solver_loop.step(mx, s, False, "exact", False).qacc))(states))


def test_each_part_is_mjx_step(crashing, monkeypatch):
    """One step from contact-rich states with each part, all of them, and none (MJX's own)."""
    mx, states = crashing
    plain = _step(mx, states, monkeypatch, "")
    assert np.abs(plain).max() > 1.0
    for parts in ("cholesky", "hessian", "mass", "matvec", "cholesky,hessian,mass,matvec"):
        got = _step(mx, states, monkeypatch, parts)
        err = (np.abs(got - plain).max(-1) / np.abs(plain).max(-1)).max()
        assert err < 1e-4, (parts, err)
    monkeypatch.setenv(lanes.ENV, "cholesky,bracket")
    with pytest.raises(ValueError, match="bracket"):
        lanes.parts()
