"""The Newton solver's small dense solves as straight elementwise code (`Config.lanes`,
`mjx_quad.lanes`): against float64 solves, against MJX's own step, and the setting's checks."""

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjx_quad import Config, ConfigError, lanes, rollout, solver_loop

from conftest import TINY, crashing_states, tumbled_states


def _spd(seed, b=6, nv=14):
    a = np.random.default_rng(seed).normal(size=(b, nv, nv))
    return (a @ a.transpose(0, 2, 1) * 0.01 + 0.02 * np.eye(nv)).astype(np.float32)


def test_solves_match_float64():
    """The Hessian's solve, the mass matrix's factor (MJX's upper qLD) then solve (a vector
    and columns), and the two products."""
    rng = np.random.default_rng(0)
    mass = _spd(1)
    jac = rng.normal(size=(6, 76, 14)).astype(np.float32)
    weight = (rng.uniform(0, 10, (6, 76)) * (rng.random((6, 76)) > 0.5)).astype(np.float32)
    grad = rng.normal(size=(6, 14)).astype(np.float32)
    h = mass.astype(np.float64) + np.einsum("bri,br,brj->bij", jac, weight, jac)
    got = np.asarray(jax.jit(jax.vmap(lanes.cho_solve))(h.astype(np.float32), grad))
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
    v, f = grad[0], weight[0]
    np.testing.assert_allclose(np.asarray(lanes.mul_j(jac[0], v)), jac[0] @ v, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(lanes.mul_jt(jac[0], f)), jac[0].T @ f, rtol=1e-5,
                               atol=1e-4)


@pytest.fixture(scope="module")
def crashing():
    mx = rollout.make_mjx_model(TINY)
    return mx, crashing_states(mx, 8, seed=1, warmstart=True)


def _step(mx, states, on, fused=False):
    return np.asarray(jax.jit(jax.vmap(
        lambda s: solver_loop.step(mx, s, False, "exact", fused, lanes_on=on).qacc))(states))


def test_step_is_mjx_step(crashing, monkeypatch):
    """One step from contact-rich states, with MJX's dense Hessian (`HESSIAN_ENV=mjx`; the
    default's is checked below): MJX's own to rounding (not to the bit: it is other code), and a
    repeat that is exact; off where the solver is fused."""
    mx, states = crashing
    monkeypatch.setenv(lanes.HESSIAN_ENV, "mjx")
    plain = _step(mx, states, False)
    got = _step(mx, states, True)
    assert np.abs(plain).max() > 1.0
    err = (np.abs(got - plain).max(-1) / np.abs(plain).max(-1)).max()
    assert 0 < err < 1e-4, err
    np.testing.assert_array_equal(_step(mx, states, True), got)
    assert not solver_loop.lanes_for(mx, True, "gradient")
    assert not solver_loop.lanes_for(mx, None, True, 10**6)


def test_hessian_by_rows_is_mjx_hessian(crashing, monkeypatch):
    """`row_dofs` maps every row MJX makes, on flat and on rough ground with `rough_contact`'s
    collisions (no nonzero of J outside it; MJX's own on rough ground were checked too, slow);
    `hessian` over it, one by one and grouped, is MJX's dense product to rounding, and a step
    with it (the default, `HESSIAN_ENV=groups`; `rows` was checked too, slow) is MJX's step to
    rounding; a model with an equality constraint has no map (its rows are not mapped: the dense
    product stays)."""
    from mujoco import mjx
    from mujoco.mjx._src import support
    from mjx_quad import rough_contact
    for cfg in (TINY, dataclasses.replace(TINY, terrain="rough", box_contact="points",
                                          limb_contact="points")):
        mx = rollout.make_mjx_model(cfg)
        flat = cfg.terrain == "flat"
        with rough_contact.colliding_as(cfg):
            rows = lanes.row_dofs(mx)
            states = tumbled_states(mx, 64, seed=1)

            def both(s):
                d = mjx.forward(mx, s)
                jac, mass = d._impl.efc_J, support.full_m(mx, d)
                if not flat:                       # the map alone (a second compile is slow)
                    return jac, mass, mass, mass
                w = d._impl.efc_D * (jnp.arange(jac.shape[0]) % 3 > 0)
                return jac, mass + (jac.T * w) @ jac, *(jnp.stack(
                    [jnp.stack(r) for r in lanes.hessian(mass, jac, w, rows, grouped)])
                    for grouped in (False, True))

            jac, dense, *by_rows = (np.asarray(a) for a in jax.jit(jax.vmap(both))(states))
        assert len(rows) == jac.shape[1]
        mask = np.zeros(jac.shape[1:], bool)
        for r, dofs in enumerate(rows):
            mask[r, list(dofs)] = True
        live = (jac != 0).any((0, 2))                 # rows some state made nonzero
        assert live.sum() >= 0.7 * live.size and not np.any(jac[:, ~mask]), live.sum()
        assert live[:8].all()                          # the joint limits' rows among them
        assert mask.sum() < 0.7 * mask.size        # the map leaves columns out
        for h in by_rows:                              # one by one, and grouped
            err = np.abs(h - dense).max((1, 2)) / np.abs(dense).max((1, 2))
            assert err.max() < 1e-6, (cfg.terrain, err.max())
    mx, states = crashing
    plain = _step(mx, states, False)
    monkeypatch.delenv(lanes.HESSIAN_ENV, raising=False)
    assert lanes.hessian_setting() == "groups"
    got = _step(mx, states, True)
    err = (np.abs(got - plain).max(-1) / np.abs(plain).max(-1)).max()
    assert 0 < err < 1e-4, err
    monkeypatch.setenv(lanes.HESSIAN_ENV, "dense")
    with pytest.raises(ValueError, match="mjx, rows or groups"):
        lanes.hessian_setting()
    assert lanes.row_dofs(mjx.put_model(mujoco.MjModel.from_xml_string(_LINKED))) is None


def test_hessian_groups_skip_rows_without_dofs():
    """Rows of no dofs (a contact between bodies without joints) add nothing, grouped or not."""
    rng = np.random.default_rng(0)
    rows = [(), (), (0, 2), (0, 2), (1,), (0, 1, 2)]
    jac = rng.normal(size=(len(rows), 3)) * np.asarray(
        [[c in dofs for c in range(3)] for dofs in rows])
    mass, w = _spd(1, b=1, nv=3)[0], rng.uniform(0.5, 2, len(rows))
    dense = mass + (jac.T * w) @ jac
    for grouped in (False, True):
        got = np.asarray([[float(x) for x in r] for r in lanes.hessian(
            jnp.asarray(mass), jnp.asarray(jac), jnp.asarray(w), rows, grouped)])
        np.testing.assert_allclose(got, dense, rtol=1e-5)


_LINKED = """
<mujoco>
  <option cone="pyramidal" solver="Newton"/>
  <worldbody>
    <geom type="plane" size="2 2 0.1"/>
    <body name="a" pos="0 0 0.09"><freejoint/><geom type="box" size="0.1 0.05 0.1"/></body>
    <body name="b" pos="0.25 0 0.12"><freejoint/><geom type="sphere" size="0.08"/></body>
  </worldbody>
  <equality><connect body1="a" body2="b" anchor="0.12 0 0"/></equality>
</mujoco>"""


def test_updates_are_mjx_updates_field_by_field():
    """`update_constraint` and `update_gradient` against MJX's own on a model with an equality
    constraint (rows always active, which the robot lacks) and floor contacts: every Context
    field, its dtype and shape (a loop carry's), to rounding."""
    import mujoco
    from mujoco import mjx
    from mujoco.mjx._src import solver
    mx = mjx.put_model(mujoco.MjModel.from_xml_string(_LINKED))
    d = jax.jit(mjx.forward)(mx, mjx.make_data(mx))
    ctx = solver.Context.create(mx, d)
    assert int(d._impl.ne) == 3 and bool((ctx.Jaref[3:] < 0).any())
    for ours, theirs in ((lanes.update_constraint, solver_loop._CONSTRAINT),
                         (lanes.update_gradient, solver_loop._GRADIENT)):
        ctx = solver_loop._CONSTRAINT(mx, d, ctx)   # the gradient update reads ctx.active
        got, want = ours(mx, d, ctx), theirs(mx, d, ctx)
        for name in want.__dataclass_fields__:
            a, b = np.asarray(getattr(got, name)), np.asarray(getattr(want, name))
            assert a.dtype == b.dtype and a.shape == b.shape, name
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5 * (1 + np.abs(b).max()),
                                       err_msg=name)


def test_step_has_no_library_cholesky_and_search_terms_are_materialised(crashing):
    """With lanes, no Cholesky primitive is left in a step (the gradient's and the mass
    matrix's are unrolled); the exact search's barrier comes after its kinks' division."""
    mx, states = crashing
    text = lambda on: str(jax.make_jaxpr(
        lambda s: solver_loop.step(mx, s, False, "exact", False, lanes_on=on))(states[0]))
    assert "cholesky" in text(False) and "cholesky" not in text(True)
    from mjx_quad import line_search
    n = 8
    closed = jax.make_jaxpr(lambda *a: line_search.minimise(*a, materialise=True))(
        *[np.ones(n, np.float32)] * 3, np.zeros(n, bool), np.float32(0), np.float32(1))
    prims = [e.primitive.name for e in closed.jaxpr.eqns]
    barrier = closed.jaxpr.eqns[prims.index("optimization_barrier")]
    assert prims.index("div") < prims.index("optimization_barrier")
    assert len(barrier.invars) == 3    # the kinks and the slope's two terms, not the inputs
    assert not set(map(str, barrier.invars)) & set(map(str, closed.jaxpr.invars))


def test_setting_is_checked_and_defaults_on_a_gpu(monkeypatch):
    from mujoco import mjx
    with pytest.raises(ConfigError, match="lanes"):
        Config(lanes="yes")
    with pytest.raises(ConfigError, match="lanes"):
        Config(lanes=True, impl="warp")
    mx = rollout.make_mjx_model(TINY)
    elliptic = mx.replace(opt=mx.opt.replace(cone=mjx.ConeType.ELLIPTIC))
    with pytest.raises(ValueError, match="pyramidal"):
        solver_loop.step(elliptic, mjx.make_data(mx), False, "zoom", False, lanes_on=True)
    assert Config().lanes is None
    cfg = dataclasses.replace(TINY, fused_newton=None, lanes=None)
    wide = solver_loop.LANES_MIN_ROBOTS
    assert rollout.resolved(cfg, mx, wide).lanes is False               # this CPU
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    from mjx_quad import line_search
    monkeypatch.delenv(line_search.SEARCH_ENV, raising=False)
    assert line_search.search_setting() == "signed"                    # the GPU's search
    from mjx_quad import contact_jacobian
    monkeypatch.delenv(contact_jacobian.JACOBIAN_ENV, raising=False)
    assert contact_jacobian.setting() == "mjx"                         # no lanes step traced
    with solver_loop._state.set(lanes=True):
        assert contact_jacobian.setting() == "chains"                  # the GPU's lanes rows
    assert not solver_loop.lanes_for(mx, None, False)                  # one robot
    assert solver_loop.lanes_for(mx, None, False, wide)
    assert not solver_loop.lanes_for(elliptic, None, False, wide)
    # a wide program gets it; a small one is fused instead; one between gets neither
    big = rollout.resolved(cfg, mx, wide)
    assert big.lanes is True and big.fused_newton is False
    small = rollout.resolved(cfg, mx, 30)
    assert small.lanes is False and small.fused_newton is True
    between = rollout.resolved(cfg, mx, solver_loop.FUSED_MAX_ROBOTS + 1)
    assert between.lanes is False and between.fused_newton is False
    # asked for, it runs where the solver is not fused, and the resolved config says so
    assert rollout.resolved(dataclasses.replace(cfg, lanes=True), mx, 30).lanes is False
    unfused = dataclasses.replace(cfg, lanes=True, fused_newton=False)
    assert rollout.resolved(unfused, mx, 30).lanes is True
    # inside a sweep's vmap over runs, every run's robots count
    runs = jax.vmap(lambda x: jnp.float32(rollout.resolved(cfg, mx, wide // 2).lanes) + x,
                    axis_name=rollout.RUNS_AXIS)
    assert runs(jnp.zeros(2)).tolist() == [1.0, 1.0]
