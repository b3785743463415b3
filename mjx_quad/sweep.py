"""Many runs as one program: the pure generation step `vmap`ped over runs (seeds x points of a
parameter grid), generations in one jitted `lax.scan` per chunk, compiled once.

Each run starts from `PRNGKey(seed)` exactly like `evolve` with that seed, and its physical and GA
parameters enter as arrays, so a run of a sweep computes what `evolve` computes alone. Whether the
numbers agree to the bit depends on XLA compiling the batched program the same way; the fitness
being chaotic, a last-bit difference can grow into a different walker. See README "Determinism".
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from mjx_quad import evolution, rollout
from mjx_quad.config import Config
from mjx_quad.result import Result

# Config fields a grid may vary inside one program, and where they live in `evolution.Params`.
ARRAY_FIELDS = {
    "friction": ("physics", "friction"),
    "pitch": ("physics", "pitch"),
    "joint_strength": ("physics", "strength"),
    "mutation_scale": ("ga", "mutation_scale"),
    "mutation_rate": ("ga", "mutation_rate"),
}


def run_configs(cfg: Config, seeds: Sequence[int], grid: dict[str, Sequence[float]] | None = None
                ) -> list[Config]:
    """One Config per run: the cartesian product of the grid's values, times the seeds."""
    grid = grid or {}
    bad = sorted(set(grid) - set(ARRAY_FIELDS))
    if bad:
        raise ValueError(f"grid fields {bad} change program shapes or are unknown; a grid may "
                         f"vary {sorted(ARRAY_FIELDS)} (run other fields as separate sweeps)")
    names = list(grid)
    out = []
    for values in itertools.product(*(grid[n] for n in names)):
        for seed in seeds:
            out.append(dataclasses.replace(cfg, seed=int(seed), **dict(zip(names, values))))
    return out


def stacked_params(configs: Sequence[Config]) -> evolution.Params:
    ps = [evolution.params_from_config(c) for c in configs]
    return jax.tree.map(lambda *xs: jnp.stack(xs), *ps)


def _static(cfg: Config) -> Config:
    """The config with array-valued fields reset, so runs that differ only there share a program."""
    return dataclasses.replace(cfg, seed=0, **{f: getattr(Config, f) for f in ARRAY_FIELDS})


def evolve_runs(configs: Sequence[Config], progress: Callable[[str], None] | None = print
                ) -> list[Result]:
    """Evolve every config (differing only in seed and `ARRAY_FIELDS`) in one vmapped program."""
    base = _static(configs[0])
    for c in configs:
        if _static(c) != base:
            raise ValueError("runs of one program may differ only in seed and "
                             f"{sorted(ARRAY_FIELDS)}")
    cfg = configs[0]
    mx = evolution._default_model(base)
    params = stacked_params(configs)
    length = evolution.chunk_length(cfg)
    gen = evolution.make_generation(base, mx)

    @jax.jit
    def run(states, params):
        def one(state, p):
            return jax.lax.scan(lambda s, _: gen(s, p), state, None, length=length)
        return jax.vmap(one)(states, params)

    states = jax.vmap(lambda k: evolution.init_state(base, k))(
        jnp.stack([jax.random.PRNGKey(c.seed) for c in configs]))
    chunks, t_start, first = [], time.perf_counter(), None
    n = len(configs)
    for c in range(cfg.generations // length):
        t0 = time.perf_counter()
        states, metrics = run(states, params)
        metrics = jax.device_get(metrics)
        dt = time.perf_counter() - t0
        first = dt if first is None else first
        chunks.append(metrics)
        if progress is not None:
            best = metrics["best_so_far"][:, -1]
            progress(f"gen {(c + 1) * length:4d}/{cfg.generations}  runs {n}  best-so-far "
                     f"max {best.max():.4f} mean {best.mean():.4f}  mean fitness "
                     f"{metrics['mean'][:, -1].mean():.4f}  "
                     f"{n * rollout.robot_steps(cfg, length) / dt:,.0f} robot-steps/s")
    history = {k: np.concatenate([m[k] for m in chunks], axis=1) for k in chunks[0]}
    host = jax.device_get(states)
    frag = retrial_runs(base, configs, np.asarray(host.best_genome), mx)
    timing = {"wall_s": time.perf_counter() - t_start, "first_chunk_s": first,
              "backend": jax.default_backend(), "runs_in_program": n}
    results = []
    for i, c in enumerate(configs):
        s_i = jax.tree.map(lambda a: a[i], host)
        h_i = {k: v[i] for k, v in history.items()}
        results.append(evolution.build_result(c, s_i, h_i, frag[i], timing))
    return results


def retrial_runs(base: Config, configs: Sequence[Config], best: np.ndarray, mx) -> list[dict]:
    """Fragility of every run's best genome in one batch: `retrials` perturbed re-trials each,
    under that run's own physics."""
    n, angle = base.retrials, base.retrial_angle
    phys = stacked_params(configs).physics

    @jax.jit
    def run(genomes, phys, keys):
        def one(g, p, k):
            pert = rollout.sample_perturbation(k, n, angle, angle, 0.0)
            return rollout.simulate(base, mx, p, jnp.broadcast_to(g, (n, g.shape[0])), pert)
        return jax.vmap(one)(genomes, phys, keys)

    keys = jnp.stack([jax.random.PRNGKey(c.seed + 7919) for c in configs])
    out = jax.device_get(run(jnp.asarray(best), phys, keys))
    return [evolution.summarize_distances(np.asarray(out.distance[i]), np.asarray(out.unstable[i]),
                                          angle) for i in range(len(configs))]
