"""A change of terrain along the way (`Config.carpet_at`): floor, then carpet of another
friction."""

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from mjx_quad import Config, ConfigError, analysis, body, evolution, replay, sweep
from mjx_quad.result import Result

from conftest import TINY

WALKER = Path(__file__).parents[1] / "examples" / "walk-h100-seed3"


def test_carpet_config_is_checked():
    with pytest.raises(ConfigError, match="carpet_at"):
        Config(carpet_at=float("inf"))
    with pytest.raises(ConfigError, match="carpet_at"):
        Config(carpet_at="far")
    with pytest.raises(ConfigError, match="carpet_friction.*without carpet_at"):
        Config(carpet_friction=1.0)
    with pytest.raises(ConfigError, match="carpet_friction"):
        Config(carpet_at=1.0, carpet_friction=-0.1)
    assert Config(carpet_at=-2, carpet_friction=1.0).carpet_at == -2


def test_carpet_is_a_static_switch_and_an_array_friction():
    """Where the carpet lies shapes the program; its friction is an array a sweep stacks."""
    a, b = (Config(carpet_at=1.0, carpet_friction=mu) for mu in (0.3, 0.9))
    assert evolution._program_config(a) == evolution._program_config(b)
    assert sweep.program_key(a) == sweep.program_key(b)
    assert evolution._program_config(a) != evolution._program_config(Config())
    assert float(body.physics_from_config(b).carpet_friction) == pytest.approx(0.9)


def test_on_carpet_sets_the_pairs_beyond_the_line():
    m = body.load_mj_model()
    geoms = body.pair_robot_geoms(m)
    assert sorted(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in geoms) == sorted(
        body.CONTACT_GEOMS)
    xpos = np.zeros((m.ngeom, 3), np.float32)
    xpos[geoms, 0] = np.linspace(-1.0, 1.0, len(geoms))      # half the pairs past x = 0.05
    mx = body.apply_physics(mjx.put_model(m), body.physics_from_config(Config()))
    out = body.on_carpet(mx, jnp.asarray(xpos), 0.05, jnp.float32(0.9))
    want = np.where(xpos[geoms, 0] >= 0.05, 0.9, 0.2)
    np.testing.assert_allclose(np.asarray(out.pair_friction[:, :2]), np.c_[want, want], rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(out.pair_friction[:, 2:]),
                                  np.asarray(mx.pair_friction[:, 2:]))   # spin and roll kept
    d = mujoco.MjData(m)
    d.geom_xpos[:] = xpos
    body.on_carpet_native(m, d, geoms, 0.05, 0.2, 0.9)
    np.testing.assert_allclose(m.pair_friction[:, :2], np.c_[want, want], rtol=1e-6)


def test_carpet_far_away_or_everywhere_is_one_floor():
    """A carpet beyond reach leaves every trial as it was, bit for bit; a carpet under the whole
    trial is a floor of the carpet's friction, with each trial's friction scale applied to both
    (minimal inputs: the robot does not sense the friction): bit for bit on the C engine, to
    float32 rounding on the MJX rollout (the program evolve runs)."""
    scaled = dataclasses.replace(TINY, perturb_friction=0.3)
    pop = evolution.init_state(scaled, jax.random.PRNGKey(1)).population
    pop = pop.at[:, :TINY.num_weights].multiply(10.0)          # a vigorous controller
    key = jax.random.PRNGKey(2)

    def distances(cfg):
        _, out = evolution._cached_score(cfg)(body.physics_from_config(cfg), pop, key)
        return np.asarray(out.distance)

    flat = distances(dataclasses.replace(scaled, friction=0.9))
    # XLA compiles the carpet's program apart, so it may round apart, and this vigorous
    # controller's chaos grows that (seen: 1 ulp, 7e-9 m; 4e-4 m on an AVX-512 CPU); the
    # floor's own friction moves these trials 20 times as far
    np.testing.assert_allclose(
        distances(dataclasses.replace(scaled, carpet_at=-1e3, carpet_friction=0.9)), flat,
        rtol=0, atol=2e-3)
    assert np.abs(flat).max() > 1e-3
    assert np.abs(distances(dataclasses.replace(scaled, friction=0.5)) - flat).max() > 0.04
    g = np.asarray(pop[0])
    pert = analysis.perturbations(jax.random.PRNGKey(5), 3, 0.05, friction=0.3)
    assert np.ptp(np.asarray(pert.friction_scale)) > 0.05
    native = lambda cfg: replay.distances(cfg, g, pert, engine="native")[0]
    for cfg in (dataclasses.replace(TINY, carpet_at=1e3, carpet_friction=1.5),
                dataclasses.replace(TINY, carpet_at=-1e3, carpet_friction=0.2)):
        np.testing.assert_array_equal(native(cfg), native(TINY))
    np.testing.assert_array_equal(
        native(dataclasses.replace(TINY, carpet_at=-1e3, carpet_friction=0.9)),
        native(dataclasses.replace(TINY, friction=0.9)))


def _reach(qpos):
    """(T,) the largest x of a geom paired with the floor, state by state."""
    m = body.load_mj_model()
    d, geoms = mujoco.MjData(m), body.pair_robot_geoms(m)
    out = np.empty(len(qpos))
    for i, q in enumerate(qpos):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        out[i] = d.geom_xpos[geoms, 0].max()
    return out


@pytest.mark.parametrize("engine", replay.ENGINES)
def test_walker_meets_the_carpet_where_it_lies(engine):
    """The evolved walker's trajectory is the flat floor's until a geom that pairs with the floor
    reaches x = 1 m (bit for bit on the C engine; on MJX the carpet's test is another program,
    whose float32 rounding XLA may fuse otherwise on some CPUs: 2e-5 apart on an AMD EPYC); a
    sticky carpet from there stops it short."""
    r = Result.load(WALKER)
    flat = replay.replay(r.config, r.best_genome, engine)
    cfg = dataclasses.replace(r.config, carpet_at=1.0, carpet_friction=1.5)
    rug = replay.replay(cfg, r.best_genome, engine)
    first = int(np.argmax(_reach(flat.qpos) >= 1.0))   # the first state with a geom on the carpet
    assert 0 < first < len(flat.qpos) - 100
    # step `first + 1` is the first to read that state's kinematics: its result is state first+2
    if engine == "native":
        np.testing.assert_array_equal(rug.qpos[:first + 2], flat.qpos[:first + 2])
    else:
        np.testing.assert_allclose(rug.qpos[:first + 2], flat.qpos[:first + 2], rtol=0, atol=1e-3)
    assert not np.array_equal(rug.qpos[-1], flat.qpos[-1])
    assert rug.distance < 0.8 * flat.distance


def test_engines_agree_on_the_walkers_carpet():
    """Native and MJX over the same 16 perturbed re-trials of the walker meeting a carpet of 0.6
    at x = 1 m (as tests/test_replay.py's check); the carpet costs both about a fifth of the
    distance, far more than their difference, so an engine that ignored it would disagree."""
    r = Result.load(WALKER)
    cfg = dataclasses.replace(r.config, carpet_at=1.0, carpet_friction=0.6)
    pert = analysis.perturbations(jax.random.PRNGKey(5), replay.MJX_BATCH, r.config.retrial_angle)
    s = analysis.engine_summaries(cfg, r.best_genome, pert)
    assert s["mjx"]["unstable"] == 0 and analysis.agree(s["native"], s["mjx"]), s
    flat = analysis.summarize(*replay.distances(r.config, r.best_genome, pert, engine="native"))
    assert max(s["native"]["mean"], s["mjx"]["mean"]) < 0.9 * flat["mean"]


def test_carpet_experiment_of_the_walker():
    """`analysis.carpet_experiment` on the evolved walker (C engine): a carpet of the floor's own
    friction is no change at all (bit for bit); a sticky carpet halfway along costs it distance."""
    r = Result.load(WALKER)
    at, own, d = analysis.carpet_experiment(r.config, r.best_genome, frictions=(0.2, 1.5), n=3)
    assert at == pytest.approx(0.5 * own.mean()) and at > 1.0
    np.testing.assert_array_equal(d[0], own)
    assert d[1].mean() < 0.8 * own.mean()
    # a walker evolved across a carpet meets the other carpets where its own lay, and its
    # baseline is the floor alone
    carpeted = dataclasses.replace(r.config, carpet_at=0.7, carpet_friction=1.5)
    at, own2, d2 = analysis.carpet_experiment(carpeted, r.best_genome, frictions=(1.5,), n=3)
    assert at == 0.7
    np.testing.assert_array_equal(own2, own)
    pert = analysis.perturbations(jax.random.PRNGKey(r.config.seed + 15485863), 3,
                                  r.config.retrial_angle)      # the period experiment's
    np.testing.assert_array_equal(d2[0], replay.distances(carpeted, r.best_genome, pert)[0])
