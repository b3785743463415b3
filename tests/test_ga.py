import jax
import jax.numpy as jnp
import numpy as np

from mjx_quad import Config, ga, policy

CFG = Config(population=10, elite_fraction=0.2)


def test_all_zero_fitness_selects_uniformly_without_nan():
    p = ga.selection_probabilities(jnp.zeros(10))
    np.testing.assert_allclose(np.asarray(p), 0.1)
    idx = ga.select_parents(jax.random.PRNGKey(0), jnp.zeros(10), 5000)
    counts = np.bincount(np.asarray(idx), minlength=10)
    assert counts.min() > 350      # ~500 each
    p = ga.selection_probabilities(jnp.array([jnp.nan, 1.0, 0.0, jnp.inf]))
    assert np.all(np.isfinite(np.asarray(p))) and float(p[1]) == 1.0


def test_selection_is_fitness_proportional():
    f = jnp.array([0.0, 1.0, 3.0, 0.0])
    idx = np.asarray(ga.select_parents(jax.random.PRNGKey(1), f, 8000))
    frac = np.bincount(idx, minlength=4) / 8000
    np.testing.assert_allclose(frac, [0, 0.25, 0.75, 0], atol=0.02)


def test_initial_output_weights_are_small():
    pop = np.asarray(ga.init_population(CFG, jax.random.PRNGKey(0)))
    mask = policy.output_weight_mask(CFG)
    assert pop.shape == (10, CFG.genome_size)
    assert np.abs(pop[:, mask]).max() <= CFG.init_output_scale
    assert np.abs(pop[:, ~mask][:, :CFG.num_weights]).max() > 0.5
    lo, hi = CFG.init_period
    assert np.all((pop[:, -3] >= lo) & (pop[:, -3] <= hi))
    assert np.all((pop[:, -2:] >= 0) & (pop[:, -2:] < 1))


def test_reproduce_keeps_elites_and_size():
    key = jax.random.PRNGKey(2)
    pop = ga.init_population(CFG, key)
    fit = jnp.array([3, 9, 1, 7, 0, 0, 2, 8, 5, 4.0])
    new, carried, mask = ga.reproduce(CFG, key, pop, fit, ga.params_from_config(CFG))
    assert new.shape == pop.shape
    np.testing.assert_array_equal(np.asarray(new[:2]), np.asarray(pop[jnp.array([1, 7])]))
    np.testing.assert_array_equal(np.asarray(carried[:2]), [9, 8])
    assert np.asarray(mask).tolist() == [True, True] + [False] * 8
    # children are mutated copies of fitness-proportional parents: none is an exact zero-fit parent
    children = np.asarray(new[2:])
    assert not any(np.array_equal(c, np.asarray(pop[4])) for c in children)


def test_mutation_respects_gene_bounds():
    cfg = Config(population=50, mutation_rate=1.0, mutation_scale=5.0)
    pop = ga.init_population(cfg, jax.random.PRNGKey(0))
    out = np.asarray(ga.mutate(cfg, jax.random.PRNGKey(1), pop, ga.params_from_config(cfg)))
    lo, hi = cfg.period_bounds
    assert np.all((out[:, -3] >= lo) & (out[:, -3] <= hi))
    assert np.all((out[:, -2:] >= 0) & (out[:, -2:] < 1))
    assert np.all(out[:, :-3] != np.asarray(pop)[:, :-3])
    none = np.asarray(ga.mutate(Config(mutation_rate=0.0), jax.random.PRNGKey(1), pop[:30],
                                ga.params_from_config(Config(mutation_rate=0.0))))
    np.testing.assert_array_equal(none, np.asarray(pop[:30]))
