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

With a `checkpoint_dir` a sweep is resumable: the stacked states and history of the group of runs
in flight are checkpointed (`mjx_quad.checkpoint`) every `checkpoint_every` generations, finished
groups are saved as Results, and `resume` continues from there, refusing another sweep. Layout:
`<dir>/sweep-checkpoint.json` (the sweep), `<dir>/program-PP/runs.json` (its runs and grouping),
`<dir>/program-PP/group-GGG/checkpoints/` and `.../group-GGG/results/NNNN/` (a finished group).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import itertools
import json
import os
import time
import warnings
from pathlib import Path
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from mjx_quad import checkpoint as ckpt
from mjx_quad import evolution, rollout, xla
from mjx_quad.config import RESUME_FREE, Config, ConfigError
from mjx_quad.result import Result

# Config fields a grid may vary inside one program, and where they live in `evolution.Params`.
ARRAY_FIELDS = ("friction", "pitch", "joint_strength", "carpet_friction", "rough_height",
                "mutation_scale", "mutation_rate")
MEMORY_FRACTION = 0.85   # of the device's memory limit a program may plan to use
SWEEP_MANIFEST = "sweep-checkpoint.json"   # in a sweep's checkpoint directory


def grid_points(grid: dict[str, Sequence[Any]] | None) -> list[dict[str, Any]]:
    """The cartesian product of a grid, as one dict of field values per point."""
    grid = grid or {}
    fields = {f.name for f in dataclasses.fields(Config)}
    bad = sorted(set(grid) - fields)
    if bad:
        raise ConfigError(f"grid field(s) {bad} are not Config fields")
    if "seed" in grid:
        raise ConfigError("grid.seed: seeds are not a grid axis; give them as the sweep's seeds "
                          "(a sweep file's `seeds = N` runs seeds 0..N-1 at every point)")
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
    """The config with seed and array-valued fields reset: runs with equal keys are stacked into
    one vmapped program. It is finer than `evolution._program_config` (the key of the compiled
    chunk cache, which also ignores the loop fields and the initial weight scales): stacked runs
    must also agree on generations, chunking and initialisation, which the sweep driver shares."""
    return dataclasses.replace(cfg, seed=0, **{f: getattr(Config, f) for f in ARRAY_FIELDS})


def stacked_params(configs: Sequence[Config]) -> evolution.Params:
    ps = [evolution.params_from_config(c) for c in configs]
    return jax.tree.map(lambda *xs: jnp.stack(xs), *ps)


def initial_states(configs: Sequence[Config]) -> evolution.GAState:
    """The stacked generation-0 GA states of these runs, each seeded by its own seed."""
    base = program_key(configs[0])
    return jax.vmap(lambda k: evolution.init_state(base, k))(
        jnp.stack([jax.random.PRNGKey(c.seed) for c in configs]))


def program(configs: Sequence[Config], length: int) -> Callable:
    """The jitted `(states, params) -> (states, metrics)` that advances these runs (stacked, as
    from `initial_states` and `stacked_params`) by `length` generations: the program
    `evolve_runs` runs, for benchmarks and custom drivers."""
    return _program(evolution._program_config(program_key(configs[0])), length)


@functools.lru_cache(maxsize=8)
def _program(base: Config, length: int) -> Callable:
    """Jitted `(states, params) -> (states, metrics)`: `length` generations of every run."""
    gen = evolution.make_generation(base, evolution._default_model(base))

    def run(states, params):
        def one(state, p):
            return jax.lax.scan(lambda s, _: gen(s, p), state, None, length=length)
        return jax.vmap(one, axis_name=rollout.RUNS_AXIS)(states, params)

    return xla.jit(run)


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


def evolve_runs(configs: Sequence[Config], progress: Callable[[str], None] | None = print,
                devices: Sequence | None = None, max_runs: int | None = None, *,
                checkpoint_dir: str | os.PathLike | None = None, resume: bool = False,
                stop: ckpt.StopOnSignal | None = None) -> list[Result]:
    """Evolve every config (they may differ only in seed and `ARRAY_FIELDS`) in one program.

    Impure driver like `evolve`: chunks of generations run jitted; between chunks it prints
    progress. Runs are sharded over `devices` (default: all local devices) and processed in
    groups of at most `max_runs` (default: as many as the device memory holds).

    With a `checkpoint_dir`, the stacked state and history of the group in flight are saved
    every `checkpoint_every` generations (the first config's, rounded up to whole chunks) and a
    finished group's Results under `group-GGG/results/`; a SIGINT or SIGTERM (or `stop`, the
    caller's handler) stops at the end of a chunk, saves and raises `checkpoint.Interrupted`.
    `resume=True` loads finished groups and continues the one in flight from its newest intact
    checkpoint, refusing other runs or another grouping; the histories are those of the same
    runs left alone (same devices, same grouping).
    """
    _check_max_runs(max_runs)
    configs = list(configs)
    base = program_key(configs[0])
    for c in configs:
        if program_key(c) != base:
            raise ValueError("runs of one program may differ only in seed and "
                             f"{list(ARRAY_FIELDS)}; got {c} vs {configs[0]}")
    lines = [*map(evolution.identical_trials_warning, configs),
             evolution.unused_ls_warning(base, evolution._default_model(base))]
    for line in dict.fromkeys(filter(None, lines)):
        (progress or warnings.warn)(line)
    devices = list(devices or jax.local_devices())
    nd = len(devices)
    mesh = Mesh(np.array(devices), ("runs",))
    sharding = NamedSharding(mesh, PartitionSpec("runs"))
    length = evolution.chunk_length(base)

    def prepare(group):
        return _shard(initial_states(group), sharding), _shard(stacked_params(group), sharding)

    group = min(len(configs), max_runs or len(configs))
    group = max(nd, -(-group // nd) * nd)
    limit = _device_limit(devices[0])
    while True:   # plan before running: never die of OOM half-way through
        compiled = _compiled(base, length, group, tuple(devices), prepare)
        planned = _planned_bytes(compiled)
        # XLA's memory analysis of a sharded program is already per device
        if not (limit and planned and planned > MEMORY_FRACTION * limit) or group <= nd:
            break
        group = max(nd, (group // 2) // nd * nd)
    if limit and planned and planned > MEMORY_FRACTION * limit:
        raise MemoryError(f"one program of {group} runs needs {planned / 2**30:.1f} GiB a device, "
                          f"more than {MEMORY_FRACTION:.0%} of its {limit / 2**30:.1f} GiB; "
                          "use a smaller population, trials or trial length")
    root = None if checkpoint_dir is None else Path(checkpoint_dir)
    if root is not None:
        _check_runs(root, configs, group, resume)
    n_chunks = base.generations // length
    every = evolution.checkpoint_period(configs[0], length)
    say = progress or (lambda line: None)
    results: list[Result] = []
    t_start = time.perf_counter()
    warm = None
    with contextlib.ExitStack() as stack:
        if stop is None:
            stop = stack.enter_context(ckpt.StopOnSignal(enabled=root is not None))
        for g0 in range(0, len(configs), group):
            chunk_cfgs = configs[g0:g0 + group]
            k = len(chunk_cfgs)
            where = f"runs {g0 + 1}-{g0 + k} of {len(configs)}"
            gdir = None if root is None else root / f"group-{g0 // group:03d}"
            done = None if gdir is None else _finished(gdir, g0, chunk_cfgs)
            if done is not None:
                say(f"{where}: finished before, loaded from {gdir / 'results'}")
                results += done
                continue
            padded = _padded(chunk_cfgs, group)
            if warm is None and evolution._host_idle_while_running():
                # as in `evolve`: compile the re-trials while the first group to run runs
                warm = evolution.precompile(_retrial_program(base), *_retrial_inputs(
                    padded, np.zeros((group, base.genome_size), np.float32)))
            states, params = prepare(padded)
            metrics_list, start = [], 0
            with contextlib.ExitStack() as gstack:
                store = None if gdir is None else gstack.enter_context(
                    ckpt.Checkpoints(gdir, keep=configs[0].keep_checkpoints))
                meta = {"group": group, "runs": [c.to_dict() for c in padded]}
                if store is not None and store.steps():
                    states, metrics_list, start = _restore_group(store, base, states, meta,
                                                                 sharding, say)
                    say(f"{where}: resumed from generation {start}")
                overlap = evolution.OVERLAP_S if evolution._host_idle_while_running() else None
                for c, states, metrics, dt in evolution.run_chunks(
                        compiled, states, params, start // length, n_chunks, overlap_s=overlap):
                    metrics_list.append(metrics)
                    gen = (c + 1) * length
                    if progress is not None:
                        best = metrics["best_so_far"][:k, -1]
                        progress(f"gen {gen:4d}/{base.generations}  {where}  best-so-far max "
                                 f"{best.max():.4f} mean {best.mean():.4f}  mean fitness "
                                 f"{metrics['mean'][:k, -1].mean():.4f}  "
                                 f"{group * rollout.robot_steps(base, length) / dt:,.0f} "
                                 "robot-steps/s")
                    if store is None or c + 1 == n_chunks:
                        continue   # a finished group is saved as Results below
                    stopping = stop.requested   # one read: a stop saves before it raises
                    if stopping or (every and (c + 1) % every == 0):
                        with stop.protect():
                            store.save(gen, states, _group_history(metrics_list), meta,
                                       extra=evolution.checkpoint_extra(
                                           evolution.default_model_digest(base)))
                    if stopping:
                        raise ckpt.Interrupted(gen, root, stop.signal_name)
            if stop.requested:   # it came during this group's last chunk
                say(f"{where}: {stop.signal_name} came in its last chunk: finishing its runs "
                    "(re-trials and results; Ctrl-C again stops at once)")
            history = _group_history(metrics_list)
            host = jax.device_get(states)
            if warm is not None:
                warm.join()
            frag = retrial_runs(base, padded, np.asarray(host.best_genome))
            timing = {"wall_s": time.perf_counter() - t_start, "backend": jax.default_backend(),
                      "runs_in_program": group, "devices": nd,
                      "resumed_from": start if start else None}
            for i, c in enumerate(chunk_cfgs):
                s_i = jax.tree.map(lambda a: a[i], host)
                h_i = {key: v[i] for key, v in history.items()}
                results.append(evolution.build_result(c, s_i, h_i, frag[i], timing))
            if gdir is not None:
                with stop.protect():
                    for i, r in enumerate(results[g0:]):
                        r.save(gdir / "results" / f"{g0 + i:04d}")
            if stop.requested and g0 + group < len(configs):
                raise ckpt.Interrupted(base.generations, root, stop.signal_name)
    return results


def _padded(configs: list[Config], group: int) -> list[Config]:
    """A group's runs, filled up to `group` with copies of the last (one program serves all)."""
    return configs + [configs[-1]] * (group - len(configs))


def _group_history(metrics_list: list[dict]) -> dict[str, np.ndarray]:
    """The chunks' metrics of a group, (runs, generations, ...) per column."""
    return {k: np.concatenate([m[k] for m in metrics_list], axis=1) for k in metrics_list[0]}


def _write_json(path: Path, value: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(ckpt.jsonable(value), indent=1))
    os.replace(tmp, path)


def _check_runs(root: Path, configs: list[Config], group: int, resume: bool) -> None:
    """Record the runs and their grouping in `root/runs.json`, or check them against it."""
    want = {"group": group, "runs": [c.to_dict() for c in configs]}
    path = root / "runs.json"
    if not path.is_file():
        _write_json(path, want)
        return
    if not resume:
        raise ckpt.CheckpointError(f"{root} already holds checkpoints of runs; pass resume=True "
                                   "to continue them, or choose another directory")
    diff = ckpt.config_diff(json.loads(path.read_text()), ckpt.jsonable(want), ignore=RESUME_FREE)
    if diff:
        raise ckpt.CheckpointError(
            f"{root} holds checkpoints of other runs or another grouping: "
            f"{ckpt._short('; '.join(diff))}; resume the same sweep on the same devices with the "
            "same max_runs, or choose another directory")


def _finished(gdir: Path, g0: int, configs: list[Config]) -> list[Result] | None:
    """The saved Results of a finished group, or None if any is missing."""
    dirs = [gdir / "results" / f"{g0 + i:04d}" for i in range(len(configs))]
    if not all((d / "result.json").is_file() for d in dirs):
        return None
    # checkpoint_every and keep_checkpoints may differ on resume: the configs given win
    return [dataclasses.replace(Result.load(d), config=c) for d, c in zip(dirs, configs)]


def _restore_group(store, base: Config, states, meta: dict, sharding, say):
    """The stacked states and history of a group from its newest intact checkpoint."""
    template = jax.tree.map(lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype), states)
    r = store.restore(template, config=meta, ignore=RESUME_FREE)
    for line in r.skipped:
        say(f"warning: {line}")
    path = store.root / str(r.step)
    if line := evolution.backend_warning(r.extra, path):
        say(line)
    if r.extra.get("model") != evolution.default_model_digest(base):
        raise ckpt.CheckpointError(f"checkpoint {path} was saved with another body or solver "
                                   "model than this sweep's")
    if r.step % evolution.chunk_length(base) or np.any(np.asarray(r.state.generation) != r.step):
        raise ckpt.CheckpointError(f"checkpoint {path} is not at a chunk boundary of this config")
    return _shard(r.state, sharding), [r.history], r.step


@functools.lru_cache(maxsize=8)
def _retrial_program(base: Config) -> Callable:
    """`evolution.retrial`'s compiled re-trials, vmapped over runs (genome, physics, key)."""
    one = evolution.retrial_fn(evolution._program_config(base), base.retrials,
                               float(base.retrial_angle))
    return xla.jit(jax.vmap(one, axis_name=rollout.RUNS_AXIS))


def _retrial_inputs(configs: Sequence[Config], best, keys=None) -> tuple:
    """(best genomes, stacked physics, keys): `_retrial_program`'s arguments."""
    if keys is None:
        keys = jnp.stack([evolution.retrial_key(c.seed) for c in configs])
    return jnp.asarray(best, jnp.float32), stacked_params(configs).physics, keys


def retrial_runs(base: Config, configs: Sequence[Config], best: np.ndarray,
                 keys: jax.Array | None = None) -> list[dict]:
    """Fragility of every run's best genome in one batch: `retrials` perturbed re-trials each,
    under that run's own physics, with the same keys `evolution.retrial` uses (or `keys`, one
    per run)."""
    out = jax.device_get(_retrial_program(base)(*_retrial_inputs(configs, best, keys)))
    return [evolution.summarize_distances(np.asarray(out.distance[i]), np.asarray(out.unstable[i]),
                                          base.retrial_angle) for i in range(len(configs))]


def sweep(cfg: Config, grid: dict[str, Sequence[Any]] | None = None, seeds: Sequence[int] = (0,),
          *, progress: Callable[[str], None] | None = print, devices=None,
          max_runs: int | None = None, name: str = "sweep",
          checkpoint_dir: str | os.PathLike | None = None,
          resume: str | os.PathLike | None = None):
    """Evolve every (grid point, seed) of an experiment; returns a `SweepResult`.

    Points that differ only in `ARRAY_FIELDS` run in one vmapped program; other fields make
    separate programs, run one after the other. With a `checkpoint_dir` every program is
    checkpointed in `checkpoint_dir/program-PP` (see `evolve_runs`) and a SIGINT or SIGTERM stops
    at the end of a chunk with `checkpoint.Interrupted`; `resume=DIR` continues the sweep
    checkpointed in DIR (the same cfg, grid and seeds, or CheckpointError) without recomputing
    finished groups, with the same per-run histories as the sweep left alone.
    """
    from mjx_quad.sweep_result import SweepResult

    _check_max_runs(max_runs)   # before the manifest is written, which a retry would refuse
    _check_seeds(seeds)
    points = grid_points(grid)
    configs = run_configs(cfg, seeds, grid)
    point_of_run = [i for i in range(len(points)) for _ in seeds]
    programs: dict[Config, list[int]] = {}
    for i, c in enumerate(configs):
        programs.setdefault(program_key(c), []).append(i)
    if resume is not None and checkpoint_dir is not None and (
            Path(resume).resolve() != Path(checkpoint_dir).resolve()):
        raise ValueError("a sweep resumes in its own checkpoint directory: give resume only")
    root = Path(resume if resume is not None else checkpoint_dir) if (
        resume is not None or checkpoint_dir is not None) else None
    if root is not None:
        _check_sweep(root, cfg, grid, seeds, resume is not None)
    results: list[Result | None] = [None] * len(configs)
    t0 = time.perf_counter()
    with ckpt.StopOnSignal(enabled=root is not None) as stop:
        for p, idx in enumerate(programs.values()):
            if progress is not None:
                diff = {k: v for k, v in points[point_of_run[idx[0]]].items()
                        if k not in ARRAY_FIELDS}
                progress(f"program {p + 1}/{len(programs)} {diff or ''}: {len(idx)} runs")
            rs = evolve_runs([configs[i] for i in idx], progress, devices, max_runs,
                             checkpoint_dir=None if root is None else root / f"program-{p:02d}",
                             resume=resume is not None, stop=stop)
            for i, r in zip(idx, rs):
                results[i] = r
            if stop.requested and p + 1 < len(programs):
                raise ckpt.Interrupted(configs[idx[0]].generations, root, stop.signal_name)
    return SweepResult(name=name, base=cfg, grid=dict(grid or {}), seeds=list(seeds),
                       points=points, point_of_run=point_of_run, results=results,
                       wall_s=time.perf_counter() - t0)


def _check_seeds(seeds) -> None:
    seeds = list(seeds)
    if not seeds or len(set(seeds)) != len(seeds):
        raise ConfigError(f"seeds must be distinct and at least one, got {seeds!r} (a repeated "
                          "seed repeats a run and narrows the confidence intervals)")


def _check_max_runs(max_runs) -> None:
    if max_runs is not None and (isinstance(max_runs, bool) or not isinstance(max_runs, int)
                                 or max_runs < 1):
        raise ConfigError(f"max_runs must be a positive integer or None, got {max_runs!r}")


def has_sweep_checkpoint(path: str | os.PathLike) -> bool:
    return (Path(path) / SWEEP_MANIFEST).is_file()


def _check_sweep(root: Path, cfg: Config, grid, seeds, resume: bool) -> None:
    """Record the sweep in `root/sweep-checkpoint.json`, or check a resumed one against it."""
    want = {"base": cfg.to_dict(), "grid": dict(grid or {}), "seeds": list(seeds)}
    path = root / SWEEP_MANIFEST
    if resume and not path.is_file():
        raise ckpt.CheckpointError(f"{root} holds no sweep to resume ({SWEEP_MANIFEST} is "
                                   "missing)")
    if not resume:
        if path.is_file():
            raise ckpt.CheckpointError(f"{root} already holds checkpoints of a sweep; pass "
                                       f"resume={str(root)!r} to continue it, or choose another "
                                       "directory")
        _write_json(path, want)
        return
    diff = ckpt.config_diff(json.loads(path.read_text()), ckpt.jsonable(want), ignore=RESUME_FREE)
    if diff:
        raise ckpt.CheckpointError(f"{root} holds checkpoints of another sweep: "
                                   f"{ckpt._short('; '.join(diff))}; resume it with its own sweep "
                                   "(file, --tiny), or choose another directory")


def champions(results: Sequence[Result], k: int | None = None) -> list[dict]:
    """The most robust walker of each run, for judging runs whose scores are noisy or chaotic
    (the winner's curse: the best *score* is often a lucky trajectory).

    Candidates are the run's best-scored genome and the `k` (default: all) fittest of its last
    generation. Each is re-tried `retrials` times on selection perturbations and the one with the
    longest mean distance wins. The winner is then reported on held-out re-trials, the run's
    standard ones (`evolution.retrial_key`, as in `Result.fragility`), so its reported mean is not
    the maximum of noisy means. Returns per run the genome, its unperturbed distance, its
    held-out re-trial summary, its selection summary and which candidate it was (0 = the
    best-scored genome). The trials of all runs of one program are simulated in a few batches;
    runs of other programs (another trial length, task, network, ...) each under their own."""
    groups: dict[Config, list[int]] = {}
    for i, r in enumerate(results):
        groups.setdefault(program_key(r.config), []).append(i)
    out: list[dict] = [{}] * len(results)
    for base, idx in groups.items():
        for i, c in zip(idx, _program_champions(base, [results[i] for i in idx], k)):
            out[i] = c
    return out


def _program_champions(base: Config, results: Sequence[Result], k: int | None) -> list[dict]:
    """`champions` of runs that share the program `base`."""
    cands, cfgs = [], []
    for r in results:
        top = np.argsort(-r.final_fitness, kind="stable")[:k]
        cands += [r.best_genome, *r.final_population[top]]
        cfgs += [r.config] * (1 + len(top))
    cands = np.stack(cands).astype(np.float32)
    n = len(cands) // len(results)   # candidates a run: runs of one program share a population
    select_keys = jnp.stack([jax.random.fold_in(evolution.retrial_key(c.seed), 1) for c in cfgs])
    select = retrial_runs(base, cfgs, cands, select_keys)
    pick = np.array([s["mean"] for s in select]).reshape(len(results), n).argmax(axis=1)
    chosen = np.arange(len(results)) * n + pick
    run_cfgs = [r.config for r in results]
    held_out = retrial_runs(base, run_cfgs, cands[chosen])
    nominal = _nominal_program(base)(jnp.asarray(cands[chosen]), stacked_params(run_cfgs).physics)
    nominal = np.asarray(jax.device_get(nominal))
    return [{"genome": cands[j], "distance": float(nominal[i]), "retrial": held_out[i],
             "selection": select[j], "candidate": int(pick[i])} for i, j in enumerate(chosen)]


@functools.lru_cache(maxsize=8)
def _nominal_program(base: Config) -> Callable:
    """Unperturbed distance of each genome under its own physics."""
    mx = evolution._default_model(base)

    def run(genomes, phys):
        def one(g, p):
            return rollout.simulate(base, mx, p, g[None], rollout.no_perturbation(1)).distance[0]
        return jax.vmap(one, axis_name=rollout.RUNS_AXIS)(genomes, phys)

    return xla.jit(run)
