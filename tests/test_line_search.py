"""The exact line search (`Config.line_search="exact"`): the minimum of the solver's cost along
a search direction, and the same physics as MJX's own line search run to convergence."""

import dataclasses

import jax
import numpy as np
import pytest

from mjx_quad import Config, ConfigError, ga, line_search, rollout, solver_loop

from conftest import TINY, crashing_states
from test_rollout import _distances


def _cost(alpha, jaref, jv, efc_d, always, lin, quad):
    x = jaref + alpha[..., None] * jv
    on = (x < 0) | always
    return lin * alpha + quad * alpha ** 2 + 0.5 * np.sum(np.where(on, efc_d * x * x, 0.0), -1)


def test_minimise_finds_the_minimum_of_a_piecewise_quadratic():
    """Against a dense scan of the cost, on random problems with always-active rows, rows with
    no kink (Jv = 0), and minima left or right of every kink."""
    rng = np.random.default_rng(0)
    n, rows = 200, 24
    jaref = rng.normal(0, 1, (n, rows)) * rng.choice([0.01, 1.0, 100.0], (n, 1))
    jv = rng.normal(0, 1, (n, rows)) * (rng.random((n, rows)) > 0.2)
    efc_d = rng.uniform(0.1, 10, (n, rows))
    always = rng.random((n, rows)) < 0.1
    lin = rng.normal(0, 3, n)
    quad = rng.uniform(1e-3, 2, n)
    args = [a.astype(np.float32) if a.dtype != bool else a
            for a in (jaref, jv, efc_d, always, lin, quad)]
    alpha = np.asarray(jax.jit(jax.vmap(line_search.minimise))(*args), np.float64)
    assert alpha.shape == (n,) and np.all(np.isfinite(alpha))
    best = _cost(alpha, jaref, jv, efc_d, always, lin, quad)
    span = np.abs(alpha)[:, None] + 1.0
    grid = alpha[:, None] + span * np.linspace(-1, 1, 4001)[None, :]
    scan = _cost(grid.T, jaref, jv, efc_d, always, lin, quad).T.min(1)
    scale = 1.0 + np.abs(best)
    assert np.all(best <= scan + 1e-4 * scale)     # no grid point does better
    h = 1e-3 * span[:, 0]                          # and it is a minimum, not just low
    left = _cost(alpha - h, jaref, jv, efc_d, always, lin, quad)
    right = _cost(alpha + h, jaref, jv, efc_d, always, lin, quad)
    assert np.all(best <= np.minimum(left, right) + 1e-5 * scale)
    # bracketed a block of kinks at a time (the fused kernel's option): the same minimum
    for block in (8, 16):
        blocked = jax.jit(jax.vmap(lambda *a: line_search.minimise(*a, block=block)))(*args)
        np.testing.assert_allclose(np.asarray(blocked, np.float64), alpha, rtol=1e-5, atol=1e-6)
    # each row's terms materialised before the pairs' sum (the XLA path's default): to the bit
    kept = jax.jit(jax.vmap(lambda *a: line_search.minimise(*a, materialise=True)))(*args)
    np.testing.assert_array_equal(np.asarray(kept, np.float64), alpha)
    # by sorting the kinks (O(n log n), not every pair): the same bracket, so the same minimum,
    # also where rows share a kink (the second half repeats the first half's rows)
    tied = [np.concatenate([a, a[:, : rows // 2]], 1) if a.ndim == 2 else a for a in args]
    for problem in (args, tied):
        pairs = np.asarray(jax.jit(jax.vmap(line_search.minimise))(*problem), np.float64)
        got = {}
        for form in ("terms", "index", "signed"):
            by_sort = jax.jit(jax.vmap(lambda *a: line_search.minimise_sorted(*a, form=form)))
            got[form] = np.asarray(by_sort(*problem), np.float64)
            np.testing.assert_allclose(got[form], pairs, rtol=1e-6, atol=1e-7)
        if problem is args:              # no tied kinks: the same sorted terms, to the bit
            np.testing.assert_array_equal(got["signed"], got["terms"])
    # and where it is hard: no Gauss term, every Jv > 0 and 76 rows weighted up to 1e4 (a total
    # less a prefix would carry every row's rounding into each slope), and a NaN row (never
    # active, as in the pairs' search)
    g = np.random.default_rng(1)
    hard = [g.normal(size=(2000, 76)).astype(np.float32),
            np.abs(g.normal(size=(2000, 76))).astype(np.float32),
            (10 ** g.uniform(0, 4, (2000, 76))).astype(np.float32), np.zeros((2000, 76), bool),
            (10 * g.normal(size=2000)).astype(np.float32), np.zeros(2000, np.float32)]
    nan = [a.copy() for a in args]
    nan[0][:, 3] = np.nan
    for problem in (hard, nan):
        pairs = np.asarray(jax.jit(jax.vmap(line_search.minimise))(*problem), np.float64)
        for form in ("terms", "signed"):
            by_sort = jax.jit(jax.vmap(lambda *a: line_search.minimise_sorted(*a, form=form)))
            np.testing.assert_allclose(np.asarray(by_sort(*problem), np.float64), pairs,
                                       rtol=1e-6, atol=1e-7)
    with pytest.raises(ValueError, match="terms, index or signed"):
        line_search.minimise_sorted(*[a[0] for a in args], form="keys")


@pytest.fixture(scope="module")
def vigorous():
    return np.asarray(ga.init_population(TINY, jax.random.PRNGKey(0))) * 6.0


def test_exact_line_search_is_mjx_line_search_converged(vigorous):
    """One step from contact-rich states: the exact line search lands where MJX's zoom search
    does when it is given iterations and tolerance to converge; whole short trials agree."""
    short = dataclasses.replace(TINY, trial_seconds=0.3)
    mx = rollout.make_mjx_model(short)
    exact_cfg = dataclasses.replace(short, line_search="exact")
    zoom, exact = _distances(short, vigorous, mx), _distances(exact_cfg, vigorous, mx)
    assert np.abs(zoom).max() > 1e-3
    np.testing.assert_allclose(exact, zoom, atol=2e-4)
    # the GPU's form: the solver's trips traced with no loop
    straight = _distances(dataclasses.replace(exact_cfg, unroll_solver=True), vigorous, mx)
    np.testing.assert_allclose(straight, exact, atol=1e-5)
    conv = mx.replace(opt=mx.opt.replace(iterations=60, ls_iterations=50, tolerance=1e-10,
                                         ls_tolerance=1e-5))
    states = crashing_states(mx, 8, seed=1)
    solve = lambda m, ls: np.asarray(jax.jit(jax.vmap(
        lambda s: solver_loop.step(m, s, False, ls).qacc))(states))
    rel = lambda a, b: (np.abs(a - b).max(-1) / np.abs(b).max(-1)).max()
    ref = solve(conv, "zoom")
    assert np.abs(ref).max() > 1.0 and rel(solve(conv, "exact"), ref) < 1e-4
    # the sorted kinks' search (the GPU's default, read at trace time) in a whole step
    with pytest.MonkeyPatch.context() as mp:
        mp.delenv(line_search.SEARCH_ENV, raising=False)
        assert line_search.search_setting() == "pairs"                # this CPU
    for how in ("sorted", "argsort", "signed"):
        with pytest.MonkeyPatch.context() as mp:
            mp.setenv(line_search.SEARCH_ENV, how)
            assert rel(solve(conv, "exact"), ref) < 1e-4
    # At the default 4 iterations neither has converged (up to 1.7x off in session 8), and still
    # the two agree: the 6 zoom trips had already found the line's minimum. The whole trials
    # above check that at the default iterations.


def test_default_line_search_is_exact_on_a_gpu_and_zoom_on_a_cpu(monkeypatch):
    """`line_search=None` (the Config default): MJX's zoom search on a CPU, the exact one on a
    GPU (there 1.35x faster), zoom where the exact one does not apply."""
    from mujoco import mjx
    assert Config().line_search is None
    mx = rollout.make_mjx_model(TINY)
    elliptic = mx.replace(opt=mx.opt.replace(cone=mjx.ConeType.ELLIPTIC))
    assert solver_loop.line_search_for(mx, None) == "zoom"          # this CPU
    assert solver_loop.line_search_for(mx, "exact") == "exact"
    states = crashing_states(mx, 4, seed=2)
    solve = lambda ls: np.asarray(jax.jit(jax.vmap(
        lambda s: solver_loop.step(mx, s, False, ls).qacc))(states))
    np.testing.assert_array_equal(solve(None), solve("zoom"))
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert solver_loop.line_search_for(mx, None) == "exact"
    assert solver_loop.line_search_for(elliptic, None) == "zoom"
    assert solver_loop.line_search_for(mx, "zoom") == "zoom"


def test_exact_line_search_refuses_what_it_does_not_handle():
    from mujoco import mjx
    with pytest.raises(ConfigError, match="line_search"):
        Config(line_search="exact", impl="warp")
    mx = rollout.make_mjx_model(TINY)
    elliptic = mx.replace(opt=mx.opt.replace(cone=mjx.ConeType.ELLIPTIC))
    with pytest.raises(ValueError, match="pyramidal"):
        solver_loop.step(elliptic, mjx.make_data(mx), False, "exact")
    with pytest.raises(ValueError, match="line_search"):
        solver_loop.step(mx, mjx.make_data(mx), False, "bisect")
