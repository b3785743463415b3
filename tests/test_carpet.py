"""A change of terrain along the way (`Config.carpet_at`): floor, then carpet of another friction."""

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
    body.on_carpet_native(m, d, 0.05, 0.2, 0.9)
    np.testing.assert_allclose(m.pair_friction[:, :2], np.c_[want, want], rtol=1e-6)


def test_carpet_far_away_or_everywhere_is_one_floor():
    """A carpet beyond reach leaves every trial as it was, bit for bit; a carpet under the whole
    trial is a floor of the carpet's friction, bit for bit (minimal inputs: the robot does not
    sense the friction)."""
    pop = evolution.init_state(TINY, jax.random.PRNGKey(1)).population
    pop = pop.at[:, :TINY.num_weights].multiply(10.0)          # a vigorous controller
    key = jax.random.PRNGKey(2)

    def distances(cfg):
        _, out = evolution._cached_score(cfg)(body.physics_from_config(cfg), pop, key)
        return np.asarray(out.distance)

    flat = distances(dataclasses.replace(TINY, friction=0.9))
    np.testing.assert_array_equal(
        distances(dataclasses.replace(TINY, carpet_at=-1e3, carpet_friction=0.9)), flat)
    assert np.abs(flat).max() > 1e-3
    g = np.asarray(pop[0])
    pert = analysis.perturbations(jax.random.PRNGKey(5), 3, 0.05)
    for cfg in (dataclasses.replace(TINY, carpet_at=1e3, carpet_friction=1.5),
                dataclasses.replace(TINY, carpet_at=-1e3, carpet_friction=0.2)):
        d, _ = replay.distances(cfg, g, pert, engine="native")
        np.testing.assert_array_equal(d, replay.distances(TINY, g, pert, engine="native")[0])


def test_walker_meets_the_carpet_where_it_lies():
    """The evolved walker's native trajectory is the flat floor's, bit for bit, until a geom
    that pairs with the floor reaches x = 1 m; a sticky carpet from there stops it short."""
    r = Result.load(WALKER)
    flat = replay.replay(r.config, r.best_genome)
    cfg = dataclasses.replace(r.config, carpet_at=1.0, carpet_friction=1.5)
    rug = replay.replay(cfg, r.best_genome)
    m = body.load_mj_model()
    d, geoms = mujoco.MjData(m), body.pair_robot_geoms(m)
    reach = np.empty(len(flat.qpos))
    for i, q in enumerate(flat.qpos):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        reach[i] = d.geom_xpos[geoms, 0].max()
    first = int(np.argmax(reach >= 1.0))        # the first state with a geom on the carpet
    assert 0 < first < len(flat.qpos) - 100
    # step `first + 1` is the first to read that state's kinematics: its result is state first+2
    np.testing.assert_array_equal(rug.qpos[:first + 2], flat.qpos[:first + 2])
    assert not np.array_equal(rug.qpos[-1], flat.qpos[-1])
    assert rug.distance < 0.8 * flat.distance


def test_engines_agree_on_a_carpet_under_the_front_feet():
    """Native and MJX over the same 16 perturbed re-trials, the front feet starting on a carpet
    five times as grippy as the floor under the rear feet (as tests/test_replay.py's check)."""
    cfg = dataclasses.replace(TINY, carpet_at=0.0, carpet_friction=1.0)
    g = evolution.init_state(TINY, jax.random.PRNGKey(4)).population[0]
    g = np.asarray(g).copy()
    g[:TINY.num_weights] *= 20.0                    # a vigorous controller, so trials spread
    pert = analysis.perturbations(jax.random.PRNGKey(5), replay.MJX_BATCH, 0.1)
    s = {e: analysis.summarize(*replay.distances(cfg, g, pert, engine=e))
         for e in replay.ENGINES}
    assert s["mjx"]["std"] > 1e-3 and s["mjx"]["unstable"] == 0
    assert analysis.agree(s["native"], s["mjx"]), s
    flat = analysis.summarize(*replay.distances(TINY, g, pert, engine="native"))
    assert flat["mean"] != s["native"]["mean"]


def test_carpet_experiment_of_the_walker():
    """`analysis.carpet_experiment` on the evolved walker: a carpet of the floor's own friction
    is no change at all (bit for bit); a sticky carpet halfway along costs it distance."""
    r = Result.load(WALKER)
    at, own, d = analysis.carpet_experiment(r.config, r.best_genome, frictions=(0.2, 1.5), n=3)
    assert at == pytest.approx(0.5 * own.mean()) and at > 1.0
    np.testing.assert_array_equal(d[0], own)
    assert d[1].mean() < 0.8 * own.mean()
