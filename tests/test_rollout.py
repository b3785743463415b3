import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad import body, evaluate, ga, rollout
from mjx_quad.body import AssetError

from conftest import TINY, TINY_TRIALS


@pytest.fixture(scope="module")
def genomes():
    return np.array(ga.init_population(TINY, jax.random.PRNGKey(0)))


def test_real_rollout_is_finite_and_moves(genomes):
    mx = rollout.make_mjx_model(TINY)
    big = genomes.copy()
    big[:, :TINY.num_weights] *= 8.0      # vigorous controllers
    out = jax.jit(lambda g: rollout.simulate(TINY, mx, body.physics_from_config(TINY), g,
                                             rollout.no_perturbation(g.shape[0])))(jnp.asarray(big))
    d = np.asarray(out.distance)
    assert d.shape == (6,) and np.all(np.isfinite(d)) and not np.any(np.asarray(out.unstable))
    assert np.abs(d).max() > 1e-3          # the robots do move


def _distances(c, genomes, mx=None):
    """Unperturbed trial distances of `genomes` under config `c` (freshly traced)."""
    mx = rollout.make_mjx_model(c) if mx is None else mx
    return np.asarray(jax.jit(lambda g: rollout.simulate(
        c, mx, body.physics_from_config(c), g, rollout.no_perturbation(g.shape[0])).distance)(
        jnp.asarray(genomes)))


@pytest.mark.slow   # 60-90 s: a step compiled twice over; `unroll` stays 1 unless a user sets it
def test_unrolled_scan_simulates_the_same_trials(genomes):
    """`unroll` is a speed knob: the same trials to float32 rounding, not another physics."""
    run = lambda c: _distances(c, genomes)
    short = dataclasses.replace(TINY, trial_seconds=0.2)
    np.testing.assert_allclose(run(dataclasses.replace(short, unroll=2)), run(short), atol=1e-5)


def test_fixed_trip_solver_loop_is_mjx_while_loop(genomes, monkeypatch):
    """`solver_loop.step` traces MJX-JAX's data-dependent solver loop as a fixed-trip scan (no
    host sync a step on a GPU) and simulates the same trials bit for bit; `unroll_solver` traces
    the trips with no loop at all (its trials, with the GPU's exact line search, are checked in
    test_line_search)."""
    from mujoco import mjx
    from mjx_quad import solver_loop
    mx = rollout.make_mjx_model(TINY)
    d = mjx.make_data(mx)
    loops = lambda step: [str(jax.make_jaxpr(lambda d: step(mx, d))(d)).count(f" {p}[")
                          for p in ("while", "scan")]
    assert solver_loop.INSTALLED
    assert loops(mjx.step) == [1, 1] and loops(solver_loop.step) == [0, 2]
    lowered = jax.jit(lambda d: solver_loop.step(mx, d, straight=True)).lower(d).as_text()
    assert "stablehlo.while" not in lowered
    big = jnp.asarray(genomes.copy() * 6.0)       # vigorous: contacts and saturated servos
    short = dataclasses.replace(TINY, trial_seconds=0.2)
    assert short.unroll_solver is None and jax.default_backend() == "cpu"   # so: the loop
    run = lambda c: _distances(c, big, mx)
    fixed = run(short)
    monkeypatch.setattr(solver_loop, "step", lambda m, d, *a: mjx.step(m, d))
    np.testing.assert_array_equal(run(short), fixed)
    assert np.abs(fixed).max() > 1e-4
    with pytest.raises(ValueError, match="n >= 1"):
        with solver_loop.fixed_trips(0):
            pass


def test_evaluate_matches_fitness_definition(genomes):
    f = evaluate(TINY, genomes)
    assert f.shape == (6,) and np.all(f >= 0) and np.all(np.isfinite(f))


def test_backward_motion_scores_zero():
    # up a steep, slippery slope with the networks silent, the robot slides back down
    cfg = dataclasses.replace(TINY, pitch=0.45, friction=0.05)
    g = np.array(ga.init_population(cfg, jax.random.PRNGKey(0)))
    g[:, :cfg.num_weights] = 0.0
    mx = rollout.make_mjx_model(cfg)
    fit, out = rollout.score(cfg, mx, body.physics_from_config(cfg), jnp.asarray(g[:2]), None)
    assert np.all(np.asarray(out.distance) < -1e-3)
    np.testing.assert_array_equal(np.asarray(fit), 0.0)


def test_physical_parameters_act_as_arrays():
    mx = rollout.make_mjx_model(TINY)
    phys = body.Physics(friction=jnp.float32(0.7), pitch=jnp.float32(0.2),
                        strength=jnp.float32(2.5), carpet_friction=jnp.float32(0.6),
                        rough_height=jnp.float32(0.02))
    m = body.apply_physics(mx, phys)
    np.testing.assert_allclose(np.asarray(m.pair_friction[:, :2]), 0.7)
    np.testing.assert_allclose(np.asarray(m.actuator_forcerange), [[-2.5, 2.5]] * 8)
    g = np.asarray(m.opt.gravity)
    np.testing.assert_allclose(np.linalg.norm(g), 9.81, rtol=1e-6)
    np.testing.assert_allclose(g[0] / g[2], 0.2, rtol=1e-5)   # up hill: gravity pulls back


def test_trials_fitness_is_mean_of_perturbed_trials():
    cfg = TINY_TRIALS
    g = jnp.asarray(ga.init_population(cfg, jax.random.PRNGKey(4)))
    g = g.at[:, :cfg.num_weights].multiply(6.0)
    mx = rollout.make_mjx_model(cfg)
    phys = body.physics_from_config(cfg)
    key = jax.random.PRNGKey(9)
    fit, out = jax.jit(lambda g, k: rollout.score(cfg, mx, phys, g, k))(g, key)
    per_trial = np.asarray(out.fitness)
    assert per_trial.shape == (6, 2)
    np.testing.assert_allclose(np.asarray(fit), per_trial.mean(axis=1), rtol=1e-6)
    assert np.abs(per_trial[:, 0] - per_trial[:, 1]).max() > 0     # the trials really differ


def test_missing_asset_and_names(tmp_path):
    with pytest.raises(AssetError, match="not found"):
        body.load_mj_model(tmp_path / "nope.xml")
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body")
    with pytest.raises(AssetError, match="cannot load"):
        body.load_mj_model(bad)
    lacking = tmp_path / "lacking.xml"
    lacking.write_text(body.ASSET.read_text().replace('name="rr_knee"', 'name="rr_elbow"'))
    with pytest.raises(AssetError, match="rr_knee"):
        body.load_mj_model(lacking)
    other_dt = body.load_mj_model()
    other_dt.opt.timestep = 0.01
    with pytest.raises(AssetError, match="time step is 0.01"):
        rollout.make_mjx_model(TINY, other_dt)


def test_joint_speeds_above_the_assets_range_are_not_clipped():
    """Targets reach +-max_joint_speed: the actuators' range follows the config (the asset's
    own range, 6 rad/s, would clip a faster target without a word)."""
    import mujoco
    fast = dataclasses.replace(TINY, max_joint_speed=12.0)
    mx = rollout.make_mjx_model(fast)
    np.testing.assert_array_equal(np.asarray(mx.actuator_ctrlrange), [[-12.0, 12.0]] * 8)

    def force(m, target):       # velocity servo at rest, strong enough to show its target
        m.actuator_forcerange[:] = (-1000.0, 1000.0)
        d = mujoco.MjData(m)
        d.ctrl[:] = target
        mujoco.mj_forward(m, d)
        return d.actuator_force.copy()

    asset = body.load_mj_model()
    np.testing.assert_allclose(force(asset, 12.0), 4 * 6.0)       # kv 4, clipped at 6 rad/s
    np.testing.assert_allclose(force(body.configure(asset, fast), 12.0), 4 * 12.0)


def test_a_flung_robot_is_unstable_though_it_ends_in_range(genomes, monkeypatch):
    """A solver glitch can fling the robot and leave it within the 50 m box: the peak torso speed
    over the trial (not the final state alone) marks it unstable, scored 0, in MJX and natively."""
    from mjx_quad import replay
    pose = body.start_pose
    fling = lambda task, legs=None: (pose(task, legs)[0],
                                     np.r_[rollout.MAX_SPEED + 5.0, np.zeros(13)])
    monkeypatch.setattr(body, "start_pose", fling)
    c = dataclasses.replace(TINY, trial_seconds=0.15)
    out = jax.jit(lambda g: rollout.simulate(c, rollout.make_mjx_model(c),
                                             body.physics_from_config(c), g,
                                             rollout.no_perturbation(g.shape[0])))(
        jnp.asarray(genomes[:2]))
    assert np.all(np.asarray(out.unstable)) and np.all(np.asarray(out.distance) == 0)
    traj = replay.replay(c, genomes[0], "native")
    assert 1.0 < traj.final_qpos[0] < 50                     # it ends in range ...
    assert traj.peak_speed_sq > rollout.MAX_SPEED ** 2 and traj.unstable and traj.distance == 0
    monkeypatch.setattr(body, "start_pose", pose)
    calm = replay.replay(c, genomes[0], "native")
    assert 0 < calm.peak_speed_sq < 4 and not calm.unstable


def test_instability_test_is_the_same_in_numpy_and_jax():
    q = np.zeros((4, 15), np.float32); q[:, 2] = 0.3
    v = np.zeros((4, 14), np.float32)
    peak = np.array([0.0, rollout.MAX_SPEED ** 2 * 1.01, np.nan, 1.0], np.float32)
    q[3, 0] = 60.0
    want = [False, True, True, True]
    np.testing.assert_array_equal(rollout.is_unstable(q, v, peak, xp=np), want)
    np.testing.assert_array_equal(np.asarray(rollout.is_unstable(q, v, peak)), want)
