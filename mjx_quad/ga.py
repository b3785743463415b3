"""The genetic algorithm as pure functions (paper: "Genetic Algorithm").

Fitness-proportional parent choice, asexual reproduction by mutation, elitism of the top
`num_elites`, and an initial population whose weights onto the output layer are small (the paper's
fix for a first generation that all falls over and scores zero).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mjx_quad import morphology, policy
from mjx_quad.pytree import pytree_dataclass


@pytree_dataclass
class GAParams:
    """Sweepable GA hyper-parameters (scalars; a sweep may add a run axis)."""

    mutation_rate: jax.Array
    mutation_scale: jax.Array


def params_from_config(cfg) -> GAParams:
    return GAParams(mutation_rate=jnp.float32(cfg.mutation_rate),
                    mutation_scale=jnp.float32(cfg.mutation_scale))


def init_population(cfg, key) -> jax.Array:
    """(population, genome_size) random genomes: weights onto the hidden layer (and, with the
    neural rhythm, recurrent weights) uniform in +-init_weight_scale, output weights uniform in
    +-init_output_scale, then the rhythm genes: period uniform in init_period and offsets in
    [0, 1), or (neural) tau uniform in init_tau and couplings in +-init_weight_scale; then, with
    co-evolved legs, the legs' gene with each choice equally likely (`morphology`)."""
    return random_genomes(key, cfg.population, cfg.num_weights, *init_ranges(cfg))


def init_ranges(cfg) -> tuple[np.ndarray, np.float32, np.float32, np.float32, np.float32,
                              np.float32]:
    """The config's initial ranges as arrays: (genome_size,) weight scales, the first rhythm
    gene's bounds, the two others' and the legs' gene's top (so that one compiled
    `random_genomes` serves any)."""
    scale = np.where(policy.output_weight_mask(cfg), cfg.init_output_scale, cfg.init_weight_scale)
    if cfg.rhythm == "neural":
        (lo, hi), (lo2, hi2) = cfg.init_tau, (-cfg.init_weight_scale, cfg.init_weight_scale)
    else:
        (lo, hi), (lo2, hi2) = cfg.init_period, (0.0, 1.0)
    legs_hi = 0 if cfg.leg_choices is None else morphology.gene_top(cfg)
    return (scale.astype(np.float32), np.float32(lo), np.float32(hi), np.float32(lo2),
            np.float32(hi2), np.float32(legs_hi))


def random_genomes(key, n: int, num_weights: int, scale, lo, hi, lo2, hi2, legs_hi=0.0
                   ) -> jax.Array:
    """`init_population` with the config's ranges as arguments (`init_ranges`); a genome has
    the legs' gene when `scale` is one longer than the controller's genes."""
    kw, kp, ko = jax.random.split(key, 3)
    size = num_weights + 3   # the controller's genes: drawn alike with or without the legs' gene
    w = jax.random.uniform(kw, (n, size), minval=-1.0, maxval=1.0) * scale[:size]
    period = jax.random.uniform(kp, (n,), minval=lo, maxval=hi)
    offsets = jax.random.uniform(ko, (n, 2), minval=lo2, maxval=hi2)
    w = w.at[:, num_weights].set(period)
    w = w.at[:, num_weights + 1:].set(offsets)
    if scale.shape[0] > size:   # the legs' gene: each choice equally likely (the end choices
        # round from half-width intervals of [0, legs_hi], so the draw spans half a step more)
        legs = jax.random.uniform(jax.random.fold_in(key, 1), (n, 1), minval=-0.5,
                                  maxval=legs_hi + 0.5)
        w = jnp.concatenate([w, jnp.clip(legs, 0.0, legs_hi)], axis=1)
    return w


def selection_probabilities(fitness: jax.Array) -> jax.Array:
    """Fitness-proportional probabilities, never NaN. A negative or non-finite fitness marks an
    invalid genome (e.g. one whose trial blew up): it is never chosen. When every valid fitness
    is zero the valid genomes are equally likely (all genomes, if none is valid)."""
    valid = jnp.isfinite(fitness) & (fitness >= 0)
    f = jnp.where(valid, fitness, 0.0)
    total = f.sum()
    uniform = jnp.where(valid.any(), valid / jnp.maximum(valid.sum(), 1), 1.0 / f.shape[0])
    return jnp.where(total > 0, f / jnp.where(total > 0, total, 1.0), uniform)


def select_parents(key, fitness: jax.Array, n: int) -> jax.Array:
    """(n,) parent indices drawn with replacement, proportionate to fitness."""
    return jax.random.choice(key, fitness.shape[0], (n,), replace=True,
                             p=selection_probabilities(fitness))


def mutate(cfg, key, genomes: jax.Array, params: GAParams) -> jax.Array:
    """Each gene mutates with probability `mutation_rate`: weights get Gaussian noise of std
    `mutation_scale`; the period is scaled by exp(N(0, mutation_scale / 4)) and kept inside
    `period_bounds`; phase offsets get N(0, mutation_scale / 4) and wrap into [0, 1). With the
    neural rhythm tau is scaled as the period is, inside `tau_bounds`, and the couplings mutate
    as weights do. The legs' gene (co-evolved legs) moves by N(0, mutation_scale) x
    (choices - 1) / 4, inside [0, choices - 1]."""
    km, kn = jax.random.split(key)
    mask = jax.random.bernoulli(km, params.mutation_rate, genomes.shape)
    noise = jax.random.normal(kn, genomes.shape) * params.mutation_scale
    nw = cfg.num_weights
    w = genomes[:, :nw] + jnp.where(mask[:, :nw], noise[:, :nw], 0.0)
    neural = cfg.rhythm == "neural"
    lo, hi = cfg.tau_bounds if neural else cfg.period_bounds
    period = jnp.clip(genomes[:, nw] * jnp.exp(jnp.where(mask[:, nw], noise[:, nw] / 4, 0.0)), lo, hi)
    r = slice(nw + 1, nw + 3)
    if neural:
        offsets = genomes[:, r] + jnp.where(mask[:, r], noise[:, r], 0.0)
    else:
        offsets = jnp.mod(genomes[:, r] + jnp.where(mask[:, r], noise[:, r] / 4, 0.0), 1.0)
    parts = [w, period[:, None], offsets]
    if cfg.leg_choices is not None:
        top = morphology.gene_top(cfg)
        legs = genomes[:, nw + 3] + jnp.where(mask[:, nw + 3], noise[:, nw + 3] * top / 4, 0.0)
        parts.append(jnp.clip(legs, 0.0, top)[:, None])
    return jnp.concatenate(parts, axis=1)


def rank(fitness: jax.Array) -> jax.Array:
    """Indices from best to worst; ties keep the lower index first (deterministic)."""
    return jnp.argsort(-fitness, stable=True)


def reproduce(cfg, key, population: jax.Array, fitness: jax.Array, params: GAParams):
    """The next population: the `num_elites` best unchanged in slots 0.., then mutated children of
    fitness-proportionally chosen parents. Returns (population, elite fitness (pop,), elite mask)."""
    e = cfg.num_elites
    n = cfg.population
    order = rank(fitness)
    elites = population[order[:e]]
    ks, km = jax.random.split(key)
    parents = select_parents(ks, fitness, n - e)
    children = mutate(cfg, km, population[parents], params)
    new = jnp.concatenate([elites, children], axis=0)
    carried = jnp.zeros(n).at[:e].set(fitness[order[:e]])
    mask = jnp.arange(n) < e
    return new, carried, mask
