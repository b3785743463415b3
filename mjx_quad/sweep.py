"""Whole experiments as one program (paper: the friction, pitch, strength, input-set and standing
experiments). The pure generation step is `vmap`ped over runs (seeds x points of a parameter grid)
and all generations of a chunk run in one jitted `lax.scan`, compiled once per program.

Grid fields that are arrays of the model or the GA (`ARRAY_FIELDS`) vary inside one program;
fields that change shapes (inputs, hidden, task, symmetry, population, trial length, ...) split
the sweep into programs run one after the other. Runs are sharded over all local devices with a
`Mesh` over the run axis; groups of runs too large for device memory are split before anything
runs (the compiled program's memory analysis is checked against the device's limit).

Each run starts from `PRNGKey(seed)` exactly like `evolve` with that seed. On CPU a run of a sweep
has been bit-identical to `evolve` alone (tested); where XLA compiles the batched program
differently (other devices, other batch shapes) the chaotic fitness can drift apart, so tests and
the README compare such cases in distribution (README "Determinism").
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import time
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from mjx_quad import evolution, rollout
from mjx_quad.config import Config, ConfigError
from mjx_quad.result import Result

# Config fields a grid may vary inside one program, and where they live in `evolution.Params`.
ARRAY_FIELDS = ("friction", "pitch", "joint_strength", "mutation_scale", "mutation_rate")
MEMORY_FRACTION = 0.85   # of the device's memory limit a program may plan to use


def grid_points(grid: dict[str, Sequence[Any]] | None) -> list[dict[str, Any]]:
    """The cartesian product of a grid, as one dict of field values per point."""
    grid = grid or {}
    fields = {f.name for f in dataclasses.fields(Config)}
    bad = sorted(set(grid) - fields)
    if bad:
        raise ConfigError(f"grid field(s) {bad} are not Config fields")
    for name, values in grid.items():
        if isinstance(values, (str, bytes)) or not hasattr(values, "__len__") or len(values) == 0:
            raise ConfigError(f"grid.{name} must be a non-empty list of values, got {values!r}")
    names = list(grid)
    return [dict(zip(names, v)) for v in itertools.product(*(grid[n] for n in names))]


def run_configs(cfg: Config, seeds: Sequence[int], grid: dict[str, Sequence[Any]] | None = None
                ) -> list[Config]:
    """One validated Config per run: every grid point times every seed (seeds innermost)."""
    return [dataclasses.replace(cfg, seed=int(s), **p) for p in grid_points(grid) for s in seeds]


def program_key(cfg: Config) -> Config:
    """The config with seed and array-valued fields reset: runs with equal keys share a program."""
    return dataclasses.replace(cfg, seed=0, **{f: getattr(Config, f) for f in ARRAY_FIELDS})


def stacked_params(configs: Sequence[Config]) -> evolution.Params:
    ps = [evolution.params_from_config(c) for c in configs]
    return jax.tree.map(lambda *xs: jnp.stack(xs), *ps)


@functools.lru_cache(maxsize=8)
def _program(base: Config, length: int) -> Callable:
    """Jitted `(states, params) -> (states, metrics)`: `length` generations of every run."""
    gen = evolution.make_generation(base, evolution._default_model(base))

    def run(states, params):
        def one(state, p):
            return jax.lax.scan(lambda s, _: gen(s, p), state, None, length=length)
        return jax.vmap(one)(states, params)

    return jax.jit(run)


_COMPILED: dict = {}


def _compiled(base: Config, length: int, group: int, devices: tuple, prepare: Callable):
    """The program compiled ahead of time for `group` runs on `devices` (cached), so its memory
    use is known before it runs."""
    key = (evolution._program_config(base), length, group, devices)
    if key not in _COMPILED:
        dummy = [dataclasses.replace(base, seed=i) for i in range(group)]
        _COMPILED[key] = _program(key[0], length).lower(*prepare(dummy)).compile()
    return _COMPILED[key]


def _device_limit(device) -> int | None:
    stats = device.memory_stats() if hasattr(device, "memory_stats") else None
    return int(stats["bytes_limit"]) if stats and "bytes_limit" in stats else None


def _planned_bytes(compiled) -> int | None:
    try:
        ma = compiled.memory_analysis()
    except Exception:  # not every backend reports it
        return None
    if ma is None:
        return None
    return int(ma.temp_size_in_bytes + ma.argument_size_in_bytes + ma.output_size_in_bytes
               - getattr(ma, "alias_size_in_bytes", 0))


def _shard(tree, sharding):
    return jax.tree.map(lambda a: jax.device_put(a, sharding), tree)


def _pad(configs: list[Config], multiple: int) -> list[Config]:
    extra = (-len(configs)) % multiple
    return configs + [configs[-1]] * extra


def evolve_runs(configs: Sequence[Config], progress: Callable[[str], None] | None = print,
                devices: Sequence | None = None, max_runs: int | None = None) -> list[Result]:
    """Evolve every config (they may differ only in seed and `ARRAY_FIELDS`) in one program.

    Impure driver like `evolve`: chunks of generations run jitted; between chunks it prints
    progress. Runs are sharded over `devices` (default: all local devices) and processed in
    groups of at most `max_runs` (default: as many as the device memory holds).
    """
    configs = list(configs)
    base = program_key(configs[0])
    for c in configs:
        if program_key(c) != base:
            raise ValueError("runs of one program may differ only in seed and "
                             f"{list(ARRAY_FIELDS)}; got {c} vs {configs[0]}")
    devices = list(devices or jax.local_devices())
    nd = len(devices)
    mesh = Mesh(np.array(devices), ("runs",))
    sharding = NamedSharding(mesh, PartitionSpec("runs"))
    length = evolution.chunk_length(base)

    def prepare(group):
        states = jax.vmap(lambda k: evolution.init_state(base, k))(
            jnp.stack([jax.random.PRNGKey(c.seed) for c in group]))
        return _shard(states, sharding), _shard(stacked_params(group), sharding)

    group = min(len(configs), max_runs or len(configs))
    group = max(nd, -(-group // nd) * nd)
    limit = _device_limit(devices[0])
    while True:   # plan before running: never die of OOM half-way through
        compiled = _compiled(base, length, group, tuple(devices), prepare)
        planned = _planned_bytes(compiled)
        if not (limit and planned and planned / nd > MEMORY_FRACTION * limit) or group <= nd:
            break
        group = max(nd, (group // 2) // nd * nd)
    if limit and planned and planned / nd > MEMORY_FRACTION * limit:
        raise MemoryError(f"one program of {group} runs needs {planned / 2**30:.1f} GiB, more "
                          f"than {MEMORY_FRACTION:.0%} of the device's {limit / 2**30:.1f} GiB; "
                          "use a smaller population, trials or trial length")
    results: list[Result] = []
    t_start = time.perf_counter()
    for g0 in range(0, len(configs), group):
        chunk_cfgs = configs[g0:g0 + group]
        padded = chunk_cfgs + [chunk_cfgs[-1]] * (group - len(chunk_cfgs))
        states, params = prepare(padded)
        metrics_list = []
        for c in range(base.generations // length):
            t0 = time.perf_counter()
            states, metrics = compiled(states, params)
            metrics = jax.device_get(metrics)
            dt = time.perf_counter() - t0
            metrics_list.append(metrics)
            if progress is not None:
                k = len(chunk_cfgs)
                best = metrics["best_so_far"][:k, -1]
                progress(f"gen {(c + 1) * length:4d}/{base.generations}  runs {g0 + 1}-{g0 + k} "
                         f"of {len(configs)}  best-so-far max {best.max():.4f} mean "
                         f"{best.mean():.4f}  mean fitness {metrics['mean'][:k, -1].mean():.4f}  "
                         f"{group * rollout.robot_steps(base, length) / dt:,.0f} robot-steps/s")
        history = {k: np.concatenate([m[k] for m in metrics_list], axis=1) for k in metrics_list[0]}
        host = jax.device_get(states)
        frag = retrial_runs(base, padded, np.asarray(host.best_genome))
        timing = {"wall_s": time.perf_counter() - t_start, "backend": jax.default_backend(),
                  "runs_in_program": group, "devices": nd}
        for i, c in enumerate(chunk_cfgs):
            s_i = jax.tree.map(lambda a: a[i], host)
            h_i = {k: v[i] for k, v in history.items()}
            results.append(evolution.build_result(c, s_i, h_i, frag[i], timing))
    return results


@functools.lru_cache(maxsize=8)
def _retrial_program(base: Config) -> Callable:
    n, angle = base.retrials, base.retrial_angle
    mx = evolution._default_model(base)   # keyed by the program config inside

    def run(genomes, phys, keys):
        def one(g, p, k):
            pert = rollout.sample_perturbation(k, n, angle, angle, 0.0)
            return rollout.simulate(base, mx, p, jnp.broadcast_to(g, (n, g.shape[0])), pert)
        return jax.vmap(one)(genomes, phys, keys)

    return jax.jit(run)


def retrial_runs(base: Config, configs: Sequence[Config], best: np.ndarray) -> list[dict]:
    """Fragility of every run's best genome in one batch: `retrials` perturbed re-trials each,
    under that run's own physics, with the same keys `evolution.retrial` uses."""
    keys = jnp.stack([jax.random.PRNGKey(c.seed + 7919) for c in configs])
    out = jax.device_get(_retrial_program(base)(jnp.asarray(best),
                                                stacked_params(configs).physics, keys))
    return [evolution.summarize_distances(np.asarray(out.distance[i]), np.asarray(out.unstable[i]),
                                          base.retrial_angle) for i in range(len(configs))]


def sweep(cfg: Config, grid: dict[str, Sequence[Any]] | None = None, seeds: Sequence[int] = (0,),
          *, progress: Callable[[str], None] | None = print, devices=None,
          max_runs: int | None = None, name: str = "sweep"):
    """Evolve every (grid point, seed) of an experiment; returns a `SweepResult`.

    Points that differ only in `ARRAY_FIELDS` run in one vmapped program; other fields make
    separate programs, run one after the other.
    """
    from mjx_quad.sweep_result import SweepResult

    points = grid_points(grid)
    configs = run_configs(cfg, seeds, grid)
    point_of_run = [i for i in range(len(points)) for _ in seeds]
    programs: dict[Config, list[int]] = {}
    for i, c in enumerate(configs):
        programs.setdefault(program_key(c), []).append(i)
    results: list[Result | None] = [None] * len(configs)
    t0 = time.perf_counter()
    for p, idx in enumerate(programs.values()):
        if progress is not None:
            diff = {k: v for k, v in points[point_of_run[idx[0]]].items() if k not in ARRAY_FIELDS}
            progress(f"program {p + 1}/{len(programs)} {diff or ''}: {len(idx)} runs")
        for i, r in zip(idx, evolve_runs([configs[i] for i in idx], progress, devices, max_runs)):
            results[i] = r
    return SweepResult(name=name, base=cfg, grid=dict(grid or {}), seeds=list(seeds),
                       points=points, point_of_run=point_of_run, results=results,
                       wall_s=time.perf_counter() - t0)


def champions(results: Sequence[Result], k: int | None = None) -> list[dict]:
    """The most robust walker of each run: among its best-scored genome and the `k` (default:
    the elite count) fittest of its last generation, the one with the longest mean distance over
    `retrials` perturbed re-trials (the winner's curse: the best *score* of noisy or chaotic
    trials is often a lucky one). Returns per run the genome, its unperturbed distance and its
    re-trial summary. All candidates of all runs are simulated in one batch."""
    base = program_key(results[0].config)
    k = base.num_elites if k is None else k
    cands, cfgs, owner = [], [], []
    for i, r in enumerate(results):
        top = np.argsort(-r.final_fitness, kind="stable")[:k]
        for g in [r.best_genome, *r.final_population[top]]:
            cands.append(g)
            cfgs.append(r.config)
            owner.append(i)
    cands = np.stack(cands).astype(np.float32)
    frag = retrial_runs(base, cfgs, cands)
    nominal = _nominal_program(base)(jnp.asarray(cands), stacked_params(cfgs).physics)
    nominal = np.asarray(jax.device_get(nominal))
    out = []
    for i in range(len(results)):
        idx = [j for j, o in enumerate(owner) if o == i]
        j = max(idx, key=lambda j: frag[j]["mean"])
        out.append({"genome": cands[j], "distance": float(nominal[j]), "retrial": frag[j],
                    "candidate": idx.index(j)})
    return out


@functools.lru_cache(maxsize=8)
def _nominal_program(base: Config) -> Callable:
    """Unperturbed distance of each genome under its own physics."""
    mx = evolution._default_model(base)

    def run(genomes, phys):
        def one(g, p):
            return rollout.simulate(base, mx, p, g[None], rollout.no_perturbation(1)).distance[0]
        return jax.vmap(one)(genomes, phys)

    return jax.jit(run)
