"""Rough ground (`Config.terrain="rough"`): a height field of random bumps, new for each trial."""

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjx_quad import Config, ConfigError, analysis, body, evolution, replay, rollout, sweep
from mjx_quad import terrain
from mjx_quad.result import Result

from conftest import TINY

WALKER = Path(__file__).parents[1] / "examples" / "walk-h100-seed3"


def test_rough_config_is_checked():
    with pytest.raises(ConfigError, match="terrain"):
        Config(terrain="gravel")
    with pytest.raises(ConfigError, match="rough_height"):
        Config(terrain="rough", rough_height=0.2)
    with pytest.raises(ConfigError, match="rough_height"):
        Config(terrain="rough", rough_height=-0.01)
    with pytest.raises(ConfigError, match="rough_height.*terrain='flat'"):
        Config(rough_height=0.05)
    rough = Config(terrain="rough", rough_height=0.0)
    assert rough.perturbed and rough.rescore_elites and not Config().perturbed


def test_rough_is_a_static_switch_and_an_array_height():
    """The terrain shapes the program; the bumps' height is an array a sweep stacks."""
    a, b = (Config(terrain="rough", rough_height=h) for h in (0.01, 0.05))
    assert evolution._program_config(a) == evolution._program_config(b)
    assert sweep.program_key(a) == sweep.program_key(b)
    assert evolution._program_config(a) != evolution._program_config(Config())
    assert float(body.physics_from_config(b).rough_height) == pytest.approx(0.05)


def test_heights_are_the_seeds_scaled_and_flat_at_the_start():
    h1, h2 = (np.asarray(terrain.heights(np.uint32(9), r)) for r in (0.01, 0.04))
    assert h1.shape == (terrain.NROW, terrain.NCOL)
    np.testing.assert_allclose(h2, 4 * h1, rtol=1e-6)        # one terrain, scaled
    x = terrain.grid_x()
    assert np.all(h2[:, x <= terrain.FLAT_UNTIL] == 0)
    full = h2[:, x >= terrain.FLAT_UNTIL + terrain.RAMP]
    assert 0 <= full.min() and full.max() <= 0.04 and 0.015 < full.mean() < 0.025
    assert len({np.asarray(terrain.heights(np.uint32(k), 0.01)).tobytes() for k in range(8)}) == 8


def test_ground_height_is_mujocos_height_field():
    """`ground_height` (gait contacts) interpolates as MuJoCo does: rays cast down onto the
    model's height field land on it."""
    m = body.load_mj_model(terrain="rough")
    assert body.has_rough_ground(m) and not body.has_rough_ground(body.load_mj_model())
    assert sorted(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
                  for g in body.pair_robot_geoms(m)) == sorted(body.CONTACT_GEOMS)
    h = np.asarray(terrain.heights(np.uint32(7), 0.05))
    terrain.lay(m, h)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    rng = np.random.default_rng(0)
    xy = np.c_[rng.uniform(*terrain.X_RANGE, 200), rng.uniform(-1, 1, 200) * terrain.HALF_WIDTH]
    xy = np.clip(xy, np.array([terrain.X_RANGE[0], -terrain.HALF_WIDTH]) + 1e-3,
                 np.array([terrain.X_RANGE[1], terrain.HALF_WIDTH]) - 1e-3)
    hit = np.array([1.0 - mujoco.mj_ray(m, d, np.array([x, y, 1.0]), np.array([0, 0, -1.0]),
                                        None, 1, -1, np.zeros(1, np.int32)) for x, y in xy])
    np.testing.assert_allclose(terrain.ground_height(h, xy[:, 0], xy[:, 1]), hit, atol=1e-6)
    assert hit.max() > 0.04


def test_each_trial_gets_its_own_terrain():
    """The program evolve runs lays the terrain of each trial's seed; perturbations draw the
    seeds from their own stream, so the start-state and friction draws are those of flat ground."""
    cfg = dataclasses.replace(TINY, terrain="rough", rough_height=0.03)
    mx = evolution._default_model(cfg)
    phys = body.physics_from_config(cfg)
    d0 = rollout.initial_data(cfg, mx, 1)
    m, _ = rollout.trial_start(cfg, mx, phys, d0, jnp.zeros(8), jnp.zeros(8), None, jnp.uint32(5))
    want = terrain.hfield_data(terrain.heights(np.uint32(5), 0.03))
    np.testing.assert_array_equal(np.asarray(m.hfield_data), np.asarray(want))
    key = jax.random.PRNGKey(4)
    p = rollout.sample_perturbation(key, 6, 0.1, 0.2, 0.3)
    ka, kv, kf = jax.random.split(key, 3)
    np.testing.assert_array_equal(np.asarray(p.qpos), np.asarray(0.1 * jax.random.normal(ka, (6, 8))))
    np.testing.assert_array_equal(np.asarray(p.terrain), np.asarray(jax.random.bits(
        jax.random.fold_in(key, rollout.TERRAIN_STREAM), (6,), jnp.uint32)))
    assert len(set(np.asarray(p.terrain).tolist())) == 6


def _retrials(n):
    return analysis.perturbations(jax.random.PRNGKey(11), n, 0.01)


def test_walker_on_rough_ground_native():
    """On the C engine: the flat height field costs the walker a little (its contacts are made
    another way than the plane's), bumps cost it more, and replay records the trial's ground."""
    r = Result.load(WALKER)
    pert = _retrials(8)
    dist = {h: replay.distances(dataclasses.replace(r.config, terrain="rough", rough_height=h),
                                r.best_genome, pert)[0].mean() for h in (0.0, 0.04)}
    flat = replay.distances(r.config, r.best_genome, pert)[0].mean()
    assert 0.85 * flat < dist[0.0] <= 1.02 * flat
    assert dist[0.04] < 0.8 * dist[0.0]
    cfg = dataclasses.replace(r.config, terrain="rough", rough_height=0.02)
    traj = replay.replay(cfg, r.best_genome, perturb=replay.single_perturbation(terrain=3))
    np.testing.assert_array_equal(traj.ground, np.asarray(terrain.heights(np.uint32(3), 0.02)))
    assert replay.replay(r.config, r.best_genome).ground is None


def test_gait_contacts_on_rough_ground_are_mujocos():
    """The recorded foot and shin contacts on rough ground (their distance from the plane of
    the ground's triangle under them) are MuJoCo's own contacts with the ground at nearly every
    step."""
    r = Result.load(WALKER)
    cfg = dataclasses.replace(r.config, terrain="rough", rough_height=0.03)
    traj = replay.replay(cfg, r.best_genome, perturb=replay.single_perturbation(terrain=3))
    assert traj.distance > 0.5 and 0.1 < traj.contacts.mean() < 0.9
    m = body.configure(body.load_mj_model(terrain="rough"), cfg)
    terrain.lay(m, traj.ground)
    d = mujoco.MjData(m)
    gid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)
    feet, shins = [gid(f) for f in body.FEET], [gid(f"{leg}_shin") for leg in body.LEGS]
    theirs = {"feet": np.zeros_like(traj.contacts), "shins": np.zeros_like(traj.contacts)}
    for i, q in enumerate(traj.qpos):
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        for c in d.contact[:d.ncon]:
            for name, geoms in (("feet", feet), ("shins", shins)):
                for k, g in enumerate(geoms):
                    if g in (c.geom1, c.geom2) and c.dist <= 0:
                        theirs[name][i, k] = True
    assert theirs["shins"].mean() > 0.02                  # it does kneel on the bumps
    assert (traj.contacts == theirs["feet"]).mean(0).min() > 0.97
    assert (traj.shin_contacts == theirs["shins"]).mean(0).min() > 0.95


def _seeded(n):
    """n unperturbed trials, each on the terrain of seed 1 .. n."""
    p = jax.device_get(rollout.no_perturbation(n))
    return dataclasses.replace(p, terrain=np.arange(1, n + 1, dtype=np.uint32))


@pytest.mark.slow
def test_engines_agree_on_rough_ground():
    """Over 12 perturbed re-trials (each its own terrain) of the walker on bumps of 0.03 m,
    5 s long (half its trial, to keep the suite short); on both engines each trial's physics
    runs on its own seed's terrain (the same start, four terrains: four distances), in order.
    All 16 trials make one MJX batch (`replay.MJX_BATCH`)."""
    r = Result.load(WALKER)
    cfg = dataclasses.replace(r.config, terrain="rough", rough_height=0.03, trial_seconds=5.0)
    pert = jax.tree.map(lambda a, b: np.concatenate([a, b]), _retrials(12), _seeded(4))
    d = {e: replay.distances(cfg, r.best_genome, pert, engine=e)[0] for e in replay.ENGINES}
    out = {e: analysis.summarize(v[:12]) for e, v in d.items()}
    assert out["native"]["mean"] > 0.8
    assert analysis.agree(out["native"], out["mjx"]), out
    for e, v in d.items():
        assert np.ptp(v[12:]) > 0.02, (e, v[12:])
    last = jax.tree.map(lambda a: a[15:], pert)         # trial 16 alone: on its own terrain still
    assert replay.distances(cfg, r.best_genome, last)[0][0] == d["native"][15]


def test_c_engine_runs_each_trial_on_its_own_terrain():
    """`replay.distances` on the C engine (the slow engine test above checks MJX's too): the
    same start on four terrains, four distances; the last trial on its own, the same distance."""
    r = Result.load(WALKER)
    cfg = dataclasses.replace(r.config, terrain="rough", rough_height=0.05, trial_seconds=3.0)
    d = replay.distances(cfg, r.best_genome, _seeded(4))[0]
    assert np.ptp(d) > 0.02, d
    last = jax.tree.map(lambda a: a[3:], _seeded(4))
    assert replay.distances(cfg, r.best_genome, last)[0][0] == d[3]


def test_evolves_program_runs_each_trial_on_its_own_terrain():
    """`rollout.simulate` (what `evolve` scores with): the same start on four terrains, four
    distances; the same trial on its own, the same distance."""
    r = Result.load(WALKER)
    cfg = dataclasses.replace(r.config, terrain="rough", rough_height=0.05, trial_seconds=3.0)
    mx, phys = evolution._default_model(cfg), body.physics_from_config(cfg)
    run = jax.jit(lambda g, p: rollout.simulate(cfg, mx, phys, g, p).distance)
    g = jnp.broadcast_to(jnp.asarray(r.best_genome), (4, cfg.genome_size))
    d = np.asarray(run(g, _seeded(4)))
    assert np.ptp(d) > 0.02, d
    np.testing.assert_allclose(np.asarray(run(g, jax.tree.map(lambda a: a[::-1], _seeded(4)))),
                               d[::-1], atol=1e-5)


def test_rough_experiment(tmp_path):
    r = Result.load(WALKER)
    flat, rough = analysis.rough_experiment(r.config, r.best_genome, heights=(0.0, 0.05), n=3)
    assert flat.shape == (3,) and rough.shape == (2, 3)
    assert rough[1].mean() < rough[0].mean() < 1.05 * flat.mean()
