"""MJX's sums up the body tree as plain additions (`Config.static_sums`): the same sums as
`jax.ops.segment_sum`, the same step as MJX's to rounding, and no scatter-add left in it."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad import Config, ConfigError, rollout, solver_loop, static_sums

from conftest import TINY, crashing_states


def _scatters(fn, *args) -> int:
    """Scatter-adds in `fn`'s jaxpr, nested ones too."""
    return str(jax.make_jaxpr(fn)(*args)).count("scatter-add")


def test_segment_sum_matches_jax():
    """Static ids with an empty segment, repeated ids out of order, and ids that JAX drops (-1,
    as MJX's `scan._index` gives for a parent in another group, and past the last segment),
    under vmap too; no segments at all. Inside the context that is additions, no scatter-add;
    outside it, and for traced ids, JAX's own."""
    x = jnp.asarray(np.random.default_rng(0).normal(size=(4, 6, 3)), jnp.float32)
    ids = np.array([2, 0, 2, -1, 0, 5])
    want = np.asarray(jax.vmap(lambda v: jax.ops.segment_sum(v, ids, 5))(x))
    mine = jax.vmap(lambda v: static_sums.segment_sum(v, ids, 5))
    with static_sums.static_sums():
        got = np.asarray(mine(x))
        assert _scatters(mine, x) == 0
        traced = np.asarray(jax.jit(lambda i: static_sums.segment_sum(x[0], i, 5))(ids))
        assert static_sums.segment_sum(x[0], ids, 0).shape == (0, 3)
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6)
    assert got.shape == (4, 5, 3) and np.all(got[:, 1] == 0) and np.all(got[:, 3:] == 0)
    np.testing.assert_array_equal(traced, want[0])
    theirs = jax.vmap(lambda v: static_sums.segment_sum(v, ids, 5))   # a new trace, outside
    assert _scatters(theirs, x) == 1   # outside the context: JAX's segment_sum
    np.testing.assert_array_equal(np.asarray(theirs(x)), want)


@pytest.fixture(scope="module")
def states():
    mx = rollout.make_mjx_model(TINY)
    return mx, crashing_states(mx, 8, seed=2)


def _program(mx, sums):
    return jax.jit(jax.vmap(lambda s: solver_loop.step(mx, s, sums=sums)))


def _eqns(jaxpr):
    """Every equation of a jaxpr, those of its nested jaxprs too."""
    for e in jaxpr.eqns:
        for p in e.params.values():
            for q in p if isinstance(p, (list, tuple)) else [p]:
                if hasattr(q, "eqns"):
                    yield from _eqns(q)
                elif hasattr(q, "jaxpr") and hasattr(q.jaxpr, "eqns"):
                    yield from _eqns(q.jaxpr)
        yield e


def _scatter_adds(jaxpr) -> int:
    """Scatter-adds over more than one robot (a batch dimension) in a jaxpr, nested ones too."""
    return sum(e.primitive.name == "scatter-add" and e.outvars[0].aval.shape[:1] == (8,)
               for e in _eqns(jaxpr))


def test_step_is_mjx_step_without_scatter_adds(states):
    """Contact-rich states: the step's accelerations and positions agree with MJX's to float32
    rounding, and its program has none of the tree scans' batched scatter-adds (MJX 3.17's
    step has 9)."""
    mx, s = states
    plain, summed = _program(mx, False), _program(mx, True)
    a, b = plain(s), summed(s)
    scale = np.abs(np.asarray(a.qacc)).max()
    assert np.abs(np.asarray(a.qacc) - np.asarray(b.qacc)).max() <= 1e-4 * scale
    np.testing.assert_allclose(np.asarray(b.qpos), np.asarray(a.qpos), atol=1e-6)
    np.testing.assert_allclose(np.asarray(b.qfrc_bias), np.asarray(a.qfrc_bias),
                               rtol=1e-4, atol=1e-5)
    assert _scatter_adds(jax.make_jaxpr(plain)(s).jaxpr) >= 6
    assert _scatter_adds(jax.make_jaxpr(summed)(s).jaxpr) == 0
    np.testing.assert_array_equal(np.asarray(summed(s).qacc), np.asarray(b.qacc))   # repeats


def test_on_by_default_on_a_gpu_only(states, monkeypatch):
    """None: on where JAX's backend is a GPU, off on a CPU; True, False as given; True refused
    where it cannot apply; a non-bool refused."""
    mx, _ = states
    assert solver_loop.static_sums_for(mx, None) is False   # this CPU
    assert solver_loop.static_sums_for(mx, True) is True
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert solver_loop.static_sums_for(mx, None) is True
    assert solver_loop.static_sums_for(mx, False) is False
    with pytest.raises(ValueError, match="static_sums"):
        solver_loop.static_sums_for(mx, "no")
    monkeypatch.setattr(static_sums, "INSTALLED", False)
    assert solver_loop.static_sums_for(mx, None) is False
    with pytest.raises(ValueError, match="could not be patched"):
        solver_loop.static_sums_for(mx, True)


def test_config_field():
    assert Config().static_sums is None   # on a GPU, off on a CPU
    with pytest.raises(ConfigError, match="static_sums"):
        Config(static_sums="yes")
    # a config saved before the field existed ran with MJX's scatter-adds
    assert Config.from_dict({k: v for k, v in TINY.to_dict().items()
                             if k != "static_sums"}).static_sums is False
    with pytest.raises(ConfigError, match="static_sums"):
        Config(static_sums=True, impl="warp")
    assert static_sums.INSTALLED


def test_tracing_settings_are_per_thread_and_restored():
    """`tracing.Settings` (the patched functions' switches): a `with` block's values, restored
    after it even on an error, and unseen by another thread."""
    import threading
    from mjx_quad import tracing
    s = tracing.Settings(on=False, mode=None)
    seen = []
    with pytest.raises(RuntimeError):
        with s.set(on=True, mode="x"):
            assert (s.on, s.mode) == (True, "x")
            t = threading.Thread(target=lambda: seen.append((s.on, s.mode)))
            t.start()
            t.join()
            raise RuntimeError
    assert (s.on, s.mode) == (False, None) and seen == [(False, None)]


def _loose_scatters(jaxpr) -> list:
    """Output shapes of the scatters not marked unique (which deterministic GPU ops sort)."""
    return [e.outvars[0].aval.shape for e in _eqns(jaxpr)
            if e.primitive.name == "scatter" and not e.params["unique_indices"]]


@pytest.mark.xla_opt   # two programs' steps, the same to the bit
def test_quaternions_by_concatenation(states, monkeypatch):
    """Inside the context MJX's `axis_angle_to_quat` is the same quaternion to the bit with no
    scatter; the step is the same to the bit as with MJX's own, and its hinge and free-joint
    quaternion scatters (batched, rank 3) are gone."""
    from mujoco.mjx._src import math
    axis, angles = jnp.asarray([0.0, 0.6, 0.8]), jnp.linspace(-3.0, 3.0, 9)
    quats = jax.vmap(lambda a: math.axis_angle_to_quat(axis, a))
    want = np.asarray(jax.jit(quats)(angles))
    with static_sums.static_sums():   # new functions: a trace is cached by function
        got = np.asarray(jax.jit(jax.vmap(lambda a: math.axis_angle_to_quat(axis, a)))(angles))
        fresh = jax.vmap(lambda a: math.axis_angle_to_quat(axis, a))
        assert _loose_scatters(jax.make_jaxpr(fresh)(angles).jaxpr) == []
    assert len(_loose_scatters(jax.make_jaxpr(quats)(angles).jaxpr)) >= 1   # MJX's: a scatter
    np.testing.assert_array_equal(got, want)
    mx, s = states
    ours = _program(mx, True)
    batched = [x for x in _loose_scatters(jax.make_jaxpr(ours)(s).jaxpr) if len(x) == 3]
    a = ours(s)
    monkeypatch.setattr(math, "axis_angle_to_quat", static_sums._mjx_axis_angle_to_quat)
    theirs = _program(mx, True)
    assert len([x for x in _loose_scatters(jax.make_jaxpr(theirs)(s).jaxpr) if len(x) == 3]) >= 4
    assert batched == []
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(theirs(s))):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_transmission_from_static_indices(states):
    """Inside the context, MJX's transmission for joint actuators: the same lengths and moments
    to the bit (joints at random angles), with no scatter; other transmissions go to MJX's."""
    from mujoco.mjx._src.types import TrnType
    mx, s = states
    angles = np.random.default_rng(3).uniform(-1, 1, (s.qpos.shape[0], mx.nq - 7))
    s = s.replace(qpos=s.qpos.at[:, 7:].set(jnp.asarray(angles, jnp.float32)))
    out = lambda d: (d.actuator_length, d._impl.actuator_moment)
    want = jax.vmap(lambda d: out(static_sums._mjx_transmission(mx, d)))(s)
    with static_sums.static_sums():
        fresh = jax.vmap(lambda d: out(static_sums.transmission(mx, d)))
        got = jax.jit(fresh)(s)
        assert "scatter" not in str(jax.make_jaxpr(fresh)(s))
    assert np.abs(np.asarray(got[0])).max() > 0.1
    for x, y in zip(got, want):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert static_sums._joint_actuators(mx) is not None
    sites = mx.replace(actuator_trntype=np.full(mx.nu, TrnType.SITE))
    assert static_sums._joint_actuators(sites) is None


_ACTUATED = """
<mujoco>
  <worldbody>
    <body><freejoint/><geom size="0.1"/>
      <body pos="0 0 0.2"><joint name="h1" axis="0 1 0"/><geom size="0.05"/>
        <body pos="0 0 0.2"><joint name="s1" type="slide" axis="1 0 0"/><geom size="0.05"/>
          <site name="tip"/></body></body>
      <body pos="0 0.2 0"><joint name="h2" axis="1 0 0"/><geom size="0.05"/></body>
    </body>
  </worldbody>
  <actuator>
    <velocity joint="s1" gear="2.7 3 0 0 0 0" kv="1"/>
    <motor joint="h1" gear="-1.3"/>
    <general jointinparent="h2" gear="0.77"/>
    <motor joint="h1" gear="5.1"/>
    SITE
  </actuator>
</mujoco>
"""


@pytest.mark.parametrize("site", [False, True])
def test_transmission_of_other_joint_actuators(site):
    """Slide and hinge joints, a joint-in-parent actuator, gears other than 1 (and a second gear
    column), two actuators on one joint, joints out of order: MJX's lengths and moments to the
    bit. With a site actuator among them it is MJX's own transmission that runs."""
    import mujoco
    from mujoco import mjx
    xml = _ACTUATED.replace("SITE", '<motor site="tip" gear="0 0 1 0 0 0"/>' if site else "")
    mx = mjx.put_model(mujoco.MjModel.from_xml_string(xml))
    d0 = mjx.make_data(mx)
    qpos = np.tile(np.asarray(d0.qpos), (4, 1))
    qpos[:, 7:] = np.random.default_rng(5).uniform(-1, 1, (4, mx.nq - 7))
    ds = jax.vmap(lambda q: mjx.kinematics(mx, d0.replace(qpos=q)))(jnp.asarray(qpos, jnp.float32))
    out = lambda d: (d.actuator_length, d._impl.actuator_moment)
    want = jax.vmap(lambda d: out(static_sums._mjx_transmission(mx, d)))(ds)
    with static_sums.static_sums():
        fresh = jax.vmap(lambda d: out(static_sums.transmission(mx, d)))
        got = jax.jit(fresh)(ds)
        assert ("scatter" in str(jax.make_jaxpr(fresh)(ds))) == site   # MJX's: a scatter
    assert (static_sums._joint_actuators(mx) is None) == site
    assert np.abs(np.asarray(got[0])).max() > 0.1
    for x, y in zip(got, want):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_static_takes_are_mjx_takes(states):
    """`static_takes` (experimental, for a GPU A/B): MJX's `_take` for consecutive, scattered,
    wrapping, repeated, 2-D and empty indices, to the bit; the step then has fewer gathers and
    the same positions, velocities and accelerations (to rounding)."""
    x = {"a": jnp.arange(21.0).reshape(7, 3), "b": jnp.arange(7.0), "c": np.arange(7)}
    for idx in ([1, 2, 3], [0, 2, 3, 4, 6], [-1, 0, 5], [[1, 2], [4, 5], [6, 0]], [3, 3, 8], []):
        idx = np.asarray(idx, int)
        want = static_sums._mjx_take(x, idx)
        with static_sums.static_sums(), static_sums.static_takes():
            got = static_sums.take(x, idx)
        assert isinstance(got["c"], np.ndarray)   # a static leaf stays static
        for k in x:
            assert got[k].shape == want[k].shape, idx
            np.testing.assert_array_equal(np.asarray(got[k]), np.asarray(want[k]))
    mx, s = states
    gathers = lambda f: str(jax.make_jaxpr(f)(s)).count(" gather[")
    plain = jax.vmap(lambda d: solver_loop.step(mx, d, sums=True))
    a, n_plain = jax.jit(plain)(s), gathers(plain)
    with static_sums.static_takes():
        sliced = jax.vmap(lambda d: solver_loop.step(mx, d, sums=True))
        b, n_sliced = jax.jit(sliced)(s), gathers(sliced)
    assert n_sliced < n_plain - 30
    for k in ("qpos", "qvel", "qacc"):
        u, v = np.asarray(getattr(a, k)), np.asarray(getattr(b, k))
        np.testing.assert_allclose(v, u, rtol=1e-6, atol=1e-6 * np.abs(u).max())
