import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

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
    u, osc, x, out = replay._native_policy_fn(TINY)(g[None], np.int32(37), qpos[None], qvel[None],
                                                   grav, phys.friction, phys.strength)
    c = policy.decode(TINY, jnp.asarray(g))
    want = policy.control(TINY, c, 37 * 0.005, qpos, qvel, grav, phys.friction, phys.strength)
    np.testing.assert_array_equal(np.asarray(u[0]), np.asarray(want))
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
    for engine in ("native", "native_as_mjx"):
        t = replay.replay(TINY, g, engine=engine)
        assert t.contacts[10:].all() and not t.shin_contacts.any(), engine
        assert abs(t.distance) < 5e-3 and classify(t.contacts, 0.005).name == "stand"


def _saturating_genome(cfg, sign=1.0):
    """Every network output pinned at +-1 from the bias input: all servos clamped."""
    g = np.zeros(cfg.genome_size, np.float32)
    h = cfg.hidden_size
    for a, b in policy.weight_slices(cfg):
        g[a.start:a.start + h] = 3.0                     # bias row of W_in
        g[b] = sign * 3.0
    g[cfg.num_weights] = 10.0                            # a slow oscillator
    return g


def test_saturated_servo_damping_differs_between_c_and_mjx():
    """MJX keeps a clamped velocity servo's kv in the implicit step; C drops it. After one step
    with every servo saturated the C engine's joints move several times faster than MJX's, and
    native_as_mjx reproduces MJX (shares the compiled replay of test_mjx_replay_...)."""
    g = _saturating_genome(TINY)
    v = {e: replay.replay(TINY, g, engine=e).qvel[1, 6:] for e in replay.ENGINES}
    np.testing.assert_allclose(v["native_as_mjx"], v["mjx"], rtol=2e-3, atol=1e-5)
    assert np.all(np.abs(v["native"]) > 3 * np.abs(v["mjx"])), v
    m = body.load_mj_model()
    assert np.all(-m.actuator_biasprm[:, 2] == 10.0)   # the kv this relies on


def test_engines_agree_over_perturbed_retrials(tiny_result):
    g = tiny_result.best_genome.copy()
    g[:TINY.num_weights] *= 4.0                     # a vigorous controller, so trials spread
    pert = analysis.perturbations(jax.random.PRNGKey(5), replay.MJX_BATCH, 0.1)
    s = {e: analysis.summarize(*replay.distances(TINY, g, pert, engine=e))
         for e in ("native_as_mjx", "mjx")}
    assert s["mjx"]["std"] > 1e-3 and s["native_as_mjx"]["std"] > 1e-3
    assert s["mjx"]["unstable"] == 0
    assert analysis.agree(s["native_as_mjx"], s["mjx"]), s
    # the perturbations matter: the same trials, unperturbed, give one distance
    none = analysis.perturbations(jax.random.PRNGKey(5), 4, 0.0)
    d, _ = replay.distances(TINY, g, none, engine="native_as_mjx")
    assert np.ptp(d) == 0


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
