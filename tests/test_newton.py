"""The fused Newton solver (`Config.fused_newton`): the whole solver, or each linear solve (the
Hessian, its Cholesky factorisation and both substitutions), and the smooth stage's mass-matrix
solve, as one kernel a robot (here, on the CPU, in Pallas' interpret mode), against MJX's."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad import Config, ConfigError, newton, rollout, solver_loop

from conftest import TINY, crashing_states


def _mjx_solve(mass, jac, weight, grad):
    h = mass + (jac.T * weight) @ jac
    h = (h + h.T) * 0.5
    return jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(h), grad)


@pytest.mark.xla_opt   # float32 error against MJX's, as the users' compiled code rounds
def test_solve_is_the_cholesky_solve():
    """Random SPD problems, with inactive rows (weight 0), sizes off and on the padding (one
    test, not three: each `xla_opt` test starts a process)."""
    for nv, rows in ((14, 76), (5, 3), (16, 16)):
        rng = np.random.default_rng(nv)
        b = 6
        a = rng.normal(size=(b, nv, nv))
        mass = (a @ a.transpose(0, 2, 1) * 0.01 + 0.02 * np.eye(nv)).astype(np.float32)
        jac = rng.normal(size=(b, rows, nv)).astype(np.float32)
        weight = (rng.uniform(0, 10, (b, rows)) * (rng.random((b, rows)) > 0.5)).astype(np.float32)
        grad = rng.normal(size=(b, nv)).astype(np.float32)
        got = np.asarray(jax.jit(jax.vmap(newton.solve))(mass, jac, weight, grad))
        mjx_f32 = np.asarray(jax.jit(jax.vmap(_mjx_solve))(mass, jac, weight, grad))
        assert got.shape == (b, nv) and np.all(np.isfinite(got))
        h = mass.astype(np.float64) + np.einsum("bri,br,brj->bij", jac, weight, jac)
        exact = np.linalg.solve(h, grad.astype(np.float64)[..., None])[..., 0]
        # as close to the float64 answer as MJX's own float32 solve is (to a small factor)
        err = lambda x: np.abs(x - exact).max(-1) / np.abs(exact).max(-1)
        assert np.all(err(got) <= 4 * err(mjx_f32) + 1e-6), (nv, rows, err(got), err(mjx_f32))


@pytest.fixture(scope="module")
def crashing():
    """Contact-rich states (the robot dropped into the floor) and MJX's own step from them."""
    mx = rollout.make_mjx_model(TINY)
    states = crashing_states(mx, 8, seed=1, warmstart=True)
    return mx, states, _step(mx, states, False)


def _step(mx, states, fused):
    return np.asarray(jax.jit(jax.vmap(
        lambda s: solver_loop.step(mx, s, False, "exact", fused).qacc))(states))


@pytest.mark.parametrize("fused", [True, "gradient"])
def test_fused_step_is_mjx_step(crashing, fused):
    """One step (the whole solver, or only its linear solves, fused), and a repeat that is
    exact."""
    mx, states, plain = crashing
    got = _step(mx, states, fused)
    assert np.abs(plain).max() > 1.0
    assert (np.abs(got - plain).max(-1) / np.abs(plain).max(-1)).max() < 1e-4
    np.testing.assert_array_equal(_step(mx, states, fused), got)


def test_fused_step_lowers_to_triton_kernels(crashing, monkeypatch):
    """Lowered for CUDA from this CPU: what the GPU compiles, checked where no GPU is."""
    mx, states, _ = crashing
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    lower = lambda fused: jax.jit(jax.vmap(
        lambda s: solver_loop.step(mx, s, True, "exact", fused).qacc)).trace(states).lower(
            lowering_platforms=("cuda",)).as_text()
    fused, plain = lower(True), lower(False)
    # the solver and the smooth stage's mass-matrix solve: no library factorisation left
    assert fused.count("__gpu$xla.gpu.triton") == 2 and "xla.gpu.triton" not in plain
    chol = lambda text: text.count("call @_cholesky(")
    assert chol(fused) == 0 < chol(plain)


def test_kernel_knobs_lower_and_refuse_bad_values(crashing, monkeypatch):
    """The benchmark knobs (`newton.WARPS_ENV`, `newton.BLOCK_ENV`): a one-warp kernel whose line
    search brackets 16 kinks at a time still lowers to the two Triton kernels, and other values
    are refused by name."""
    mx, states, _ = crashing
    monkeypatch.setenv(newton.WARPS_ENV, "1")
    monkeypatch.setenv(newton.BLOCK_ENV, "16")
    assert (newton.warps(), newton.search_block()) == (1, 16)
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    text = jax.jit(jax.vmap(lambda s: solver_loop.step(mx, s, True, "exact", True).qacc)).trace(
        states).lower(lowering_platforms=("cuda",)).as_text()
    assert text.count("__gpu$xla.gpu.triton") == 2
    for env, bad in ((newton.WARPS_ENV, "3"), (newton.BLOCK_ENV, "10")):
        monkeypatch.setenv(env, bad)
        with pytest.raises(ValueError, match=env):
            newton.warps() if env == newton.WARPS_ENV else newton.search_block()


def test_solve_mass_is_mjx_factor_and_solve():
    """`solve_mass`, the drop-in for MJX's dense `factor_m` + `solve_m`, against a float64 solve
    (one vector, and columns)."""
    rng = np.random.default_rng(3)
    a = rng.normal(size=(4, 14, 14))
    mass = (a @ a.transpose(0, 2, 1) * 0.01 + 0.02 * np.eye(14)).astype(np.float32)
    x = rng.normal(size=(4, 14, 3)).astype(np.float32)
    want = np.linalg.solve(mass.astype(np.float64), x.astype(np.float64))
    got = np.asarray(jax.jit(jax.vmap(newton.solve_mass))(mass, x))
    vec = np.asarray(jax.jit(jax.vmap(newton.solve_mass))(mass, x[..., 0]))
    assert got.shape == x.shape
    np.testing.assert_allclose(got, want, rtol=2e-3, atol=2e-3 * np.abs(want).max())
    np.testing.assert_array_equal(vec, got[..., 0])


@pytest.mark.slow
def test_fused_step_with_euler_damping(crashing):
    """With MJX's implicit Euler damping on, the integrator factorises M + dt diag(damping)
    itself: the fused step's `solve_m` must solve with that matrix, not the plain one."""
    from mujoco import mjx
    mx, states, _ = crashing
    damped = mx.replace(opt=mx.opt.replace(disableflags=int(mx.opt.disableflags)
                                           & ~int(mjx.DisableBit.EULERDAMP)),
                        dof_damping=mx.dof_damping * 0 + 5.0)
    step = lambda fused: np.asarray(jax.jit(jax.vmap(
        lambda s: solver_loop.step(damped, s, False, "exact", fused).qvel))(states))
    plain, got = step(False), step(True)
    undamped = np.asarray(jax.jit(jax.vmap(
        lambda s: solver_loop.step(mx, s, False, "exact", False).qvel))(states))
    assert np.abs(plain - undamped).max() > 1e-3   # the damping term matters here
    assert (np.abs(got - plain).max(-1) / np.abs(plain).max(-1)).max() < 1e-4


def test_fused_newton_refuses_what_it_does_not_handle():
    from mujoco import mjx
    with pytest.raises(ConfigError, match="fused_newton"):
        Config(fused_newton=True, impl="warp")
    with pytest.raises(ConfigError, match="fused_newton"):
        Config(fused_newton="yes")
    mx = rollout.make_mjx_model(TINY)
    d = mjx.make_data(mx)
    elliptic = mx.replace(opt=mx.opt.replace(cone=mjx.ConeType.ELLIPTIC))
    cg = mx.replace(opt=mx.opt.replace(solver=mjx.SolverType.CG))
    for model, why in ((elliptic, "pyramidal"), (cg, "Newton")):
        with pytest.raises(ValueError, match=why):
            solver_loop.step(model, d, False, "zoom", True)
        assert not solver_loop.fused_newton_for(model, None)
    assert solver_loop.fused_newton_for(mx, True)


def test_default_fuses_on_a_gpu_for_small_programs(monkeypatch):
    """`fused_newton=None` (the default): off on a CPU; on a GPU, on for up to
    `FUSED_MAX_ROBOTS` robots a program (a sweep's runs counted), where the model allows it."""
    from mujoco import mjx
    assert Config().fused_newton is None
    mx = rollout.make_mjx_model(TINY)
    cfg = dataclasses.replace(TINY, fused_newton=None)
    assert rollout.resolved(cfg, mx, 30).fused_newton is False          # this CPU
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    cap = solver_loop.FUSED_MAX_ROBOTS
    assert rollout.resolved(cfg, mx, 30).fused_newton is True
    assert rollout.resolved(cfg, mx, cap + 1).fused_newton is False
    assert rollout.resolved(dataclasses.replace(cfg, fused_newton=False), mx, 30).fused_newton \
        is False
    elliptic = mx.replace(opt=mx.opt.replace(cone=mjx.ConeType.ELLIPTIC))
    assert rollout.resolved(cfg, elliptic, 30).fused_newton is False
    # inside a sweep's vmap over runs, every run's robots count
    runs = jax.vmap(lambda x: jnp.float32(rollout.resolved(cfg, mx, 30).fused_newton) + x,
                    axis_name=rollout.RUNS_AXIS)
    assert runs(jnp.zeros(2)).tolist() == [1.0, 1.0]
    assert runs(jnp.zeros(cap // 30 + 1)).tolist() == [0.0] * (cap // 30 + 1)
