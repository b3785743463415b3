"""Co-evolved legs (`Config.leg_choices`, `mjx_quad.morphology`): the config, the gene, and that
a robot in a mixed batch steps the physics of a run with its legs as a fixed leg_scale, on both
engines."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad import (Config, ConfigError, Result, analysis, body, cli, evolve, ga, morphology,
                      plots, policy, replay, rollout)
from mjx_quad import evolution

from conftest import TINY

CHOICES = (0.75, 1.0, 1.5)
CO = dataclasses.replace(TINY, leg_choices=CHOICES, generations=2, trial_seconds=0.3)


@pytest.mark.parametrize("bad", [(1.0,), (1.0, 0.75), (1.0, 1.0), (0.4, 1.0), (1.0, 2.5),
                                 [0.75, 1.0], (1.0, float("nan"))])
def test_bad_leg_choices(bad):
    with pytest.raises(ConfigError, match="leg_choices"):
        Config(leg_choices=bad)


def test_leg_choices_refused_beside():
    for kw in ({"leg_scale": 1.2}, {"impl": "warp"}, {"terrain": "rough"}):
        with pytest.raises(ConfigError, match="leg_choices"):
            Config(leg_choices=CHOICES, **kw)
    with pytest.raises(ConfigError, match="leg_choices"):   # the choices reshape the asset
        rollout.make_mjx_model(CO, body.load_mj_model())


def test_limb_length_input_is_each_robots_own():
    cfg = dataclasses.replace(CO, inputs=("bias", "oscillator", "limb_length"))
    genomes = jnp.zeros((3, cfg.genome_size)).at[:, -1].set(jnp.array([0.0, 1.2, 2.0]))
    limbs = jax.vmap(lambda g: policy.decode(cfg, g).limb)(genomes)
    np.testing.assert_array_equal(
        limbs, np.float32([body.limb_length(k) for k in (0.75, 1.0, 1.5)]))
    q, v = (jnp.asarray(a, jnp.float32) for a in body.start_pose("walk"))
    c = policy.decode(cfg, genomes[2])
    s = policy.sense(cfg, q, v, body.gravity(0.0), jnp.ones(4), jnp.float32(0.9), jnp.float32(3.0),
                     limb=c.limb)
    x = policy.network_inputs(cfg, s)                         # (4 legs, bias, osc, limb)
    np.testing.assert_array_equal(x[:, 2], np.float32(body.limb_length(1.5)))
    fixed_cfg, g = morphology.fixed(cfg, np.asarray(genomes[2]))   # replays: the config's own
    assert policy.decode(fixed_cfg, jnp.asarray(g)).limb is None
    s = policy.sense(fixed_cfg, q, v, body.gravity(0.0), jnp.ones(4), jnp.float32(0.9),
                     jnp.float32(3.0))
    np.testing.assert_array_equal(policy.network_inputs(fixed_cfg, s), x)


def test_genome_and_config_round_trip():
    assert CO.genome_size == CO.controller_size + 1 == TINY.genome_size + 1
    assert Config.from_dict(CO.to_dict()) == CO                 # a list in JSON, a tuple again
    assert Config.from_dict({k: v for k, v in TINY.to_dict().items()
                             if k != "leg_choices"}).leg_choices is None   # an older config


def test_the_gene_starts_and_mutates_in_range():
    key = jax.random.PRNGKey(0)
    cfg = dataclasses.replace(CO, population=200)
    pop = np.asarray(ga.init_population(cfg, key))
    legs = pop[:, -1]
    assert pop.shape == (200, cfg.genome_size)
    assert legs.min() >= 0 and legs.max() <= 2 and legs.std() > 0.3   # spread over the choices
    assert set(np.asarray(morphology.level(cfg, pop))) == {0, 1, 2}
    # each choice equally likely at the start (not 1/4, 1/2, 1/4, as a uniform gene would give)
    many = np.asarray(ga.init_population(dataclasses.replace(CO, population=6000), key))
    share = np.bincount(np.asarray(morphology.level(cfg, many)), minlength=3) / 6000
    np.testing.assert_allclose(share, 1 / 3, atol=0.025)
    # the controller's genes are those of a run without co-evolved legs, bit for bit
    plain = np.asarray(ga.init_population(dataclasses.replace(cfg, leg_choices=None), key))
    np.testing.assert_array_equal(pop[:, :-1], plain)
    kids = np.asarray(ga.mutate(cfg, jax.random.PRNGKey(1), jnp.asarray(pop),
                                ga.params_from_config(cfg)))
    moved = kids[:, -1] != legs
    assert 0.1 < moved.mean() < 0.5                            # about mutation_rate of them
    assert kids[:, -1].min() >= 0 and kids[:, -1].max() <= 2
    np.testing.assert_array_equal(kids[:, cfg.num_weights + 1:cfg.controller_size] >= 0, True)


@pytest.fixture(scope="module")
def mixed():
    """One batch, one program: four genomes choosing legs 0, 1, 2 and 2 (a gene of 2.4 rounds
    to 2), then the first one's controller on each of the three bodies; their distances."""
    pop = np.array(evolution.init_state(dataclasses.replace(CO, population=4)).population)
    pop[:, -1] = [0.0, 1.0, 2.0, 2.4]
    pop[:, :CO.num_weights] *= 4   # vigorous controllers, so that another body shows
    pop = np.concatenate([pop, np.repeat(pop[:1], 3, axis=0)])
    pop[4:, -1] = [0, 1, 2]
    mx = rollout.make_mjx_model(CO)
    phys = body.physics_from_config(CO)
    out = jax.jit(lambda g: rollout.simulate(CO, mx, phys, g, rollout.no_perturbation(7)))(
        jnp.asarray(pop))
    return pop, np.asarray(out.distance)


def test_mixed_batch_steps_each_robots_own_body(mixed):
    pop, dist = mixed
    # the robots on the last choice's legs (not the model the program was built on) step as a
    # run with leg_scale=1.5 does
    rows = [2, 3, 6]
    fixed = [morphology.fixed(CO, pop[i]) for i in rows]
    cfg = fixed[0][0]
    assert all(c == cfg for c, _ in fixed) and cfg.leg_scale == 1.5 and cfg.leg_choices is None
    genomes = np.stack([g for _, g in fixed])
    assert genomes.shape == (3, CO.controller_size)
    mx, phys = rollout.make_mjx_model(cfg), body.physics_from_config(cfg)
    alone = jax.jit(lambda g: rollout.simulate(cfg, mx, phys, g, rollout.no_perturbation(3)))(
        jnp.asarray(genomes))
    np.testing.assert_allclose(dist[rows], np.asarray(alone.distance), atol=1e-5)
    # the legs matter: one controller on the three bodies goes three ways
    d = dist[4:]
    assert min(abs(d[0] - d[1]), abs(d[1] - d[2]), abs(d[0] - d[2])) > 1e-4, d   # noise: 1e-8


def test_native_engine_agrees_on_mixed_legs(mixed):
    pop, dist = mixed
    native = [float(replay.distances(CO, g, rollout.no_perturbation(1))[0][0]) for g in pop]
    np.testing.assert_allclose(native, dist, atol=2e-3)


def test_evolve_with_co_evolved_legs(tmp_path, capsys):
    lines = []
    r = evolve(CO, progress=lines.append)
    last = r.history
    assert any(f"legs 0.75x {last['legs_share_0.75'][-1]:.0%} 1x {last['legs_share_1'][-1]:.0%} "
               f"1.5x {last['legs_share_1.5'][-1]:.0%}" in line for line in lines), lines
    assert r.best_genome.shape == (CO.genome_size,)
    assert 0 <= r.best_genome[-1] <= 2
    legs = analysis.legs_by_generation(r)                    # the analysis' legs picture
    assert len(legs) == CO.generations and set(legs) <= set(CHOICES)
    assert legs[int(np.argmax(r.history["best"]))] == morphology.choice(CO, r.best_genome)
    # the whole population's share on each choice, generation by generation
    shares = morphology.shares_by_generation(CO, r.history)
    assert shares.shape == (CO.generations, len(CHOICES))
    np.testing.assert_allclose(shares.sum(1), 1.0, atol=1e-6)
    np.testing.assert_allclose(shares * CO.population, np.round(shares * CO.population),
                               atol=1e-4)   # whole genomes
    first = np.mean(morphology.level(CO, np.asarray(evolution.init_state(CO).population))[:, None]
                    == np.arange(len(CHOICES)), axis=0)
    np.testing.assert_allclose(shares[0], first, atol=1e-6)   # generation 0 is the random one
    assert morphology.shares_by_generation(TINY, r.history) is None
    plots.legs({"run": legs, "again": legs}, CHOICES, tmp_path / "legs.png", shares=shares)
    assert (tmp_path / "legs.png").stat().st_size > 1000
    r.save(tmp_path / "co")
    header = (tmp_path / "co" / "history.csv").read_text().splitlines()[0].split(",")
    assert {morphology.share_key(k) for k in CHOICES} <= set(header)
    back = Result.load(tmp_path / "co")
    np.testing.assert_array_equal(back.best_genome, r.best_genome)
    np.testing.assert_array_equal(morphology.shares_by_generation(CO, back.history), shares)
    traj = replay.replay(back.config, back.best_genome)        # the champion's own body
    assert np.isfinite(traj.distance)
    assert cli.main(["show", str(tmp_path / "co")]) == 0
    out = capsys.readouterr().out
    assert "co-evolved from 0.75, 1, 1.5x" in out
    assert f"legs: {morphology.choice(CO, r.best_genome):g}x" in out
