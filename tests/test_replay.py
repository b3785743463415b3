import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from mjx_quad import analysis, body, evolution, policy, replay
from mjx_quad.gait import classify

from conftest import TINY


def test_native_policy_is_rollouts_policy(tiny_result):
    g = tiny_result.best_genome
    rng = np.random.default_rng(0)
    qpos, _ = body.start_pose("walk")
    qpos = (qpos + np.r_[np.zeros(7), rng.normal(0, 0.3, 8)]).astype(np.float32)
    qvel = rng.normal(0, 1, 14).astype(np.float32)
    phys = body.physics_from_config(TINY)
    grav = body.gravity(phys.pitch)
    u, osc, x, out, y = replay._native_policy_fn(TINY)(g[None], np.int32(37), qpos[None],
                                                      qvel[None], grav, phys.friction,
                                                      phys.strength, np.ones(1, np.float32), None)
    assert y is None   # the square wave keeps no state
    c = policy.decode(TINY, jnp.asarray(g))
    want, _ = policy.control(TINY, c, 37 * 0.005, qpos, qvel, grav, phys.friction, phys.strength)
    # the same functions, compiled in another context (vmapped and jitted against op by op): the
    # network sums may round apart by an ulp
    np.testing.assert_allclose(np.asarray(u[0]), np.asarray(want), rtol=1e-6, atol=1e-6)
    assert x.shape == (1, 4, TINY.num_inputs) and out.shape == (1, 4, 2) and osc.shape == (1, 4)


def test_mjx_replay_reproduces_rollout(tiny_result):
    r = tiny_result
    _, outcome = evolution._cached_score(TINY)(body.physics_from_config(TINY),
                                               r.best_population, r.best_trial_key)
    want = float(np.asarray(outcome.distance)[r.best_index, 0])
    t = replay.replay(TINY, r.best_genome, engine="mjx")
    assert t.distance == pytest.approx(want, abs=1e-4)
    assert t.qpos.shape == (TINY.steps, 15) and t.contacts.shape == (TINY.steps, 4)
    assert t.inputs.shape == (TINY.steps, 4, TINY.num_inputs)
    # the oscillator record is the policy's square wave of the genome's period and offsets
    c = policy.decode(TINY, jnp.asarray(r.best_genome))
    np.testing.assert_array_equal(t.osc[17], np.asarray(policy.oscillator(17 * 0.005, c)))


def test_quiet_genome_stands_on_four_feet():
    g = np.zeros(TINY.genome_size, np.float32)
    g[TINY.num_weights] = 0.6
    for engine in replay.ENGINES:
        t = replay.replay(TINY, g, engine=engine)
        assert t.contacts[10:].all() and not t.shin_contacts.any(), engine
        assert abs(t.distance) < 5e-3 and classify(t.contacts, 0.005).name == "stand"


def _one_mjx_step(mx, qpos, qvel, ctrl):
    return mjx.step(mx, mjx.make_data(mx).replace(qpos=qpos, qvel=qvel, ctrl=ctrl)).qvel


def test_saturated_servos_move_alike_on_c_and_mjx():
    """The body integrates its velocity servos with explicit Euler, so a clamped servo's kv
    enters neither engine's step (MJX's implicitfast kept it, which slowed saturated joints about
    5x against C). One step with every servo at full command, in the air and standing on the
    floor (settled on C first), gives the same joint velocities on both engines."""
    m = body.configure(body.load_mj_model(), TINY)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    qpos, _ = body.start_pose("walk")
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    for _ in range(200):                                  # settle on four feet
        mujoco.mj_step(m, d)
    assert d.ncon == 4
    standing = (d.qpos.copy(), d.qvel.copy())
    air = (qpos + np.r_[0, 0, 0.3, np.zeros(12)], np.zeros(m.nv))
    full = m.actuator_ctrlrange[:, 1]
    starts = [(q, v, sign * full) for q, v in (air, standing) for sign in (1, -1)]
    v_c = []
    for q, v, u in starts:
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:], d.ctrl[:] = q, v, u
        mujoco.mj_step(m, d)
        assert np.all(np.abs(d.actuator_force) == m.actuator_forcerange[:, 1])   # saturated
        v_c.append(d.qvel[6:].copy())
    q, v, u = (jnp.asarray(np.stack(x), jnp.float32) for x in zip(*starts))
    step = jax.jit(jax.vmap(_one_mjx_step, in_axes=(None, 0, 0, 0)))
    v_mjx = np.asarray(step(mjx.put_model(m), q, v, u))[:, 6:]
    np.testing.assert_allclose(v_mjx, np.stack(v_c), rtol=1e-3, atol=1e-6)
    assert np.all(np.abs(v_mjx) > 0.1)


def test_engines_agree_over_perturbed_retrials(tiny_result):
    """C and MJX over the same 16 perturbed re-trials. Most trials track each other to a
    millimetre, but contacts (float64 against float32, 4 solver iterations) let some drift
    apart, so no per-trial bound holds: the means must agree within 3 standard errors of their
    difference (`analysis.agree`; a false alarm in ~0.3 % of comparisons of equal engines)."""
    g = tiny_result.best_genome.copy()
    g[:TINY.num_weights] *= 4.0                     # a vigorous controller, so trials spread
    pert = analysis.perturbations(jax.random.PRNGKey(5), replay.MJX_BATCH, 0.1)
    s = analysis.engine_summaries(TINY, g, pert)
    assert s["mjx"]["std"] > 1e-3 and s["native"]["std"] > 1e-3
    assert s["mjx"]["unstable"] == 0
    assert analysis.agree(s["native"], s["mjx"]), s
    # the perturbations matter: the same trials, unperturbed, give one distance
    none = analysis.perturbations(jax.random.PRNGKey(5), 4, 0.0)
    d, _ = replay.distances(TINY, g, none, engine="native")
    assert np.ptp(d) == 0


def test_one_genome_a_trial_is_each_genome_replayed_alone(tiny_result):
    """(K, G) genomes, one a trial (the transfer's lockstep replays): on the C engine each
    trial's numbers are those of its genome replayed alone, to the bit."""
    g = tiny_result.best_genome.copy()
    quick = g.copy()
    quick[:TINY.num_weights] *= 3.0
    pert = analysis.perturbations(jax.random.PRNGKey(2), 4, 0.1)
    d, _ = replay.distances(TINY, np.stack([g, quick, g, quick]), pert)
    alone = {k: replay.distances(TINY, h, pert)[0] for k, h in (("g", g), ("quick", quick))}
    np.testing.assert_array_equal(d, [alone["g"][0], alone["quick"][1], alone["g"][2],
                                      alone["quick"][3]])
    assert d[0] != d[1]
    # in a larger lockstep replay (8 trials: the transfer's champion-major layout) the same bits
    tiled = jax.tree_util.tree_map(lambda a: np.tile(a, (2,) + (1,) * (np.ndim(a) - 1)), pert)
    d8, _ = replay.distances(TINY, np.repeat(np.stack([g, quick]), 4, axis=0), tiled)
    np.testing.assert_array_equal(d8, np.concatenate([alone["g"], alone["quick"]]))
    with pytest.raises(ValueError, match=r"genomes must have shape \(4, "):
        replay.distances(TINY, np.stack([g, g]), pert)
    with pytest.raises(ValueError, match="for one a trial"):
        replay.distances(TINY, np.zeros((4, 1, TINY.genome_size)), pert)


def test_native_replays_are_each_genomes_replay(tiny_result):
    """`native_replays` (the gait census's lockstep) records each genome's unperturbed trial as
    `replay` does alone, to the bit."""
    g = tiny_result.best_genome.copy()
    quick = g.copy()
    quick[:TINY.num_weights] *= 3.0
    trajs = replay.native_replays(TINY, np.stack([quick, g]))
    for t, h in zip(trajs, (quick, g)):
        alone = replay.replay(TINY, h)
        for name in ("qpos", "qvel", "outputs", "contacts", "final_qpos"):
            np.testing.assert_array_equal(getattr(t, name), getattr(alone, name))
        assert t.distance == alone.distance
    assert trajs[0].distance != trajs[1].distance
    with pytest.raises(ValueError, match="genomes must have shape"):
        replay.native_replays(TINY, g)


def test_period_experiment_factor_one_is_the_genome(tiny_result):
    g = tiny_result.best_genome
    d = analysis.period_experiment(TINY, g, factors=(0.5, 1.0, 2.0), n=3)
    pert = analysis.perturbations(jax.random.PRNGKey(TINY.seed + 15485863), 3, TINY.retrial_angle)
    np.testing.assert_array_equal(d[1], replay.distances(TINY, g, pert)[0])
    assert d.shape == (3, 3) and not np.array_equal(d[0], d[2])


def test_bad_engine_and_genome():
    with pytest.raises(ValueError, match="engine"):
        replay.replay(TINY, np.zeros(TINY.genome_size), engine="ode")
    with pytest.raises(ValueError, match="shape"):
        replay.replay(TINY, np.zeros(5))


def test_replay_programs_are_shared_across_seeds_and_floors():
    """Replaying another seed's or another floor's walker re-uses the compiled trials (the
    physics comes in as an argument): only program-shaping fields compile anew."""
    import dataclasses
    other = dataclasses.replace(TINY, seed=11, generations=9, friction=0.4, retrials=5)
    assert replay._mjx_fn(other, False) is replay._mjx_fn(TINY, False)
    assert replay._native_policy_fn(other) is replay._native_policy_fn(TINY)
    longer = dataclasses.replace(TINY, trial_seconds=1.0)
    assert replay._mjx_fn(longer, False) is not replay._mjx_fn(TINY, False)
