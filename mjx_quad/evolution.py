"""One generation as a pure function, generations in a jitted `lax.scan`, and `evolve(cfg)`: the
thin, impure Python loop over chunks of generations that shows progress, checkpoints (with
`mjx_quad.checkpoint`, resumable bit for bit) and builds the Result.

Elite scores: with unperturbed trials (the paper's setting) a genome's trial is deterministic, so
an elite's score is carried forward instead of being re-scored at a new batch position (which, the
dynamics being chaotic, can give a different number; see README "Determinism"). With perturbed
trials (any of `perturb_angle`, `perturb_velocity`, `perturb_friction` above 0) elites are
re-scored honestly on fresh perturbations each generation, so the best-of-generation may fall
while the best-so-far never does.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import numbers
import os
import threading
import time
import warnings
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from mjx_quad import body, ga, morphology, rollout, solver_loop, xla
from mjx_quad import checkpoint as ckpt
from mjx_quad import result as result_mod
from mjx_quad.config import RESUME_FREE, Config
from mjx_quad.pytree import pytree_dataclass
from mjx_quad.result import Result


@pytree_dataclass
class Params:
    """Everything a sweep may vary without recompiling."""

    physics: body.Physics
    ga: ga.GAParams


def params_from_config(cfg: Config) -> Params:
    return Params(physics=body.physics_from_config(cfg), ga=ga.params_from_config(cfg))


@pytree_dataclass
class GAState:
    population: jax.Array       # (pop, G) genomes to be scored this generation
    carried_fitness: jax.Array  # (pop,) scores carried forward for elite slots
    carried: jax.Array          # (pop,) bool: slot holds an elite with a carried score
    key: jax.Array              # PRNG key
    generation: jax.Array       # () int32
    best_genome: jax.Array      # (G,) best scored so far
    best_fitness: jax.Array     # ()
    best_generation: jax.Array  # () generation it was scored in (-1: none yet)
    best_index: jax.Array       # () its slot in that generation's batch
    best_population: jax.Array  # (pop, G) that generation's batch: re-scoring it reproduces
    best_trial_key: jax.Array   # that generation's trial key
    last_population: jax.Array  # (pop, G) the batch scored last
    last_fitness: jax.Array     # (pop,) its fitness (carried scores in elite slots)
    last_trial_key: jax.Array   # its trial key


def init_state(cfg: Config, key=None) -> GAState:
    """The state before generation 0 (a random population, nothing scored yet), from the run's
    seed or `key`. One compiled program per population shape: as eager operations, each of its
    steps was a compile of its own (about 1 s in a fresh CPU process)."""
    key = jax.random.PRNGKey(cfg.seed) if key is None else key
    return _init_program(cfg.population, cfg.num_weights)(key, *ga.init_ranges(cfg))


@functools.lru_cache(maxsize=16)
def _init_program(n: int, num_weights: int):
    def init(key, scale, lo, hi, lo2, hi2, legs_hi):
        key, k_init = jax.random.split(key)
        pop = ga.random_genomes(k_init, n, num_weights, scale, lo, hi, lo2, hi2, legs_hi)
        return GAState(population=pop, carried_fitness=jnp.zeros(n), carried=jnp.zeros(n, bool),
                       key=key, generation=jnp.int32(0), best_genome=pop[0],
                       best_fitness=jnp.float32(-1.0), best_generation=jnp.int32(-1),
                       best_index=jnp.int32(0), best_population=pop, best_trial_key=key,
                       last_population=pop, last_fitness=jnp.zeros(n), last_trial_key=key)

    return jax.jit(init)   # not `xla.jit`: its compile options are refused inside another jit


def make_generation(cfg: Config, mx) -> Callable:
    """A pure `(state, params) -> (state, metrics)` for one generation: score, record, reproduce."""

    def generation(state: GAState, params: Params):
        key, k_trial, k_next = jax.random.split(state.key, 3)
        fresh, outcome = rollout.score(cfg, mx, params.physics, state.population, k_trial)
        fitness = fresh if cfg.rescore_elites else jnp.where(state.carried, state.carried_fitness, fresh)
        old = state.carried & (not cfg.rescore_elites)     # (pop,) slots with a carried score
        # a genome with a trial that blew up (scored 0) is never an elite, parent or best-so-far
        blew_up = outcome.unstable.any(axis=1) & ~old
        # the best freshly scored genome of this generation (carried scores are old news)
        scored = jnp.where(old | blew_up, -jnp.inf, fresh)
        i = jnp.argmax(scored)
        better = scored[i] > state.best_fitness
        pick = lambda new, old: jnp.where(better, new, old)
        g_best = jnp.argmax(jnp.where(blew_up, -jnp.inf, fitness))   # a stable one if any
        distance = outcome.distance.mean(axis=1)
        metrics = {
            "best": fitness[g_best], "mean": fitness.mean(), "min": fitness.min(),
            "best_distance": distance[g_best], "mean_distance": distance.mean(),
            "unstable": outcome.unstable.sum(), "best_genome": state.population[g_best],
        }
        if cfg.leg_choices is not None:   # the population's share on each choice's legs
            metrics.update(morphology.shares(cfg, state.population))
        population, carried_fitness, carried = ga.reproduce(
            cfg, k_next, state.population, jnp.where(blew_up, -1.0, fitness), params.ga)
        carried_fitness = jnp.maximum(carried_fitness, 0.0)   # an unstable elite (if it must be)
        state = GAState(
            population=population, carried_fitness=carried_fitness, carried=carried, key=key,
            generation=state.generation + 1,
            best_genome=pick(state.population[i], state.best_genome),
            best_fitness=pick(scored[i], state.best_fitness),
            best_generation=pick(state.generation, state.best_generation),
            best_index=pick(i.astype(jnp.int32), state.best_index),
            best_population=pick(state.population, state.best_population),
            best_trial_key=pick(k_trial, state.best_trial_key),
            last_population=state.population, last_fitness=fitness, last_trial_key=k_trial)
        metrics["best_so_far"] = state.best_fitness
        return state, metrics

    return generation


def make_chunk(cfg: Config, mx, length: int) -> Callable:
    """Jitted `(state, params) -> (state, metrics stacked over `length` generations)`."""
    gen = make_generation(cfg, mx)

    @xla.jit
    def run(state, params):
        return jax.lax.scan(lambda s, _: gen(s, params), state, None, length=length)

    return run


OVERLAP_S = 10.0   # after a chunk shorter than this, a GPU runs the next while the host saves it


def run_chunks(run: Callable, state, params, first: int, last: int,
               dispatched: Callable[[], None] | None = None, overlap_s: float | None = None):
    """The impure loop's core, shared by `evolve` and `sweep.evolve_runs`: runs chunks
    `first..last-1` of the jitted chunk program `run`, yielding (chunk index, state, the chunk's
    metrics on the host, seconds from its dispatch until the loop collected its metrics) after
    each. (With overlap, that includes any of the caller's work on the chunk before that
    outlasted the device's work on this one.)

    With `overlap_s`, after a chunk that ran on the device for less than that (its compile left
    out), the next chunk is handed to the device before this one is yielded, so the caller's work
    on it (progress, a checkpoint: 0.4 s each on a GPU machine) overlaps the device's work
    instead of adding to it. The results are the same. A caller that stops then leaves one chunk
    running, which the process waits for when it exits: hence the bound. `dispatched()` is
    called once, when the first chunk has been compiled and handed to the device, before waiting
    for it: the moment from which the host is idle."""
    pending, t0 = None, 0.0
    for c in range(first, last):
        if pending is None:
            t0 = time.perf_counter()
            pending = run(state, params)
            t_run = time.perf_counter()   # the call returns once traced, compiled and handed over
            if dispatched is not None and c == first:
                dispatched()
        (state, metrics), pending = pending, None
        _wait(metrics)
        metrics = jax.device_get(metrics)
        t1 = time.perf_counter()
        # the bound is on the device's time for a chunk, the first chunk's compile left out
        if overlap_s is not None and t1 - t_run < overlap_s and c + 1 < last:
            pending = run(state, params)
            t_run = time.perf_counter()
        yield c, state, metrics, t1 - t0
        t0 = t1


def _wait(tree, poll_s: float = 0.005) -> None:
    """Wait for a dispatched chunk in short sleeps: Python runs signal handlers only between
    bytecodes, so a blocking `device_get` would hold a Ctrl-C (and a second one, "stop at once")
    until the chunk ends, minutes with long trials."""
    leaves = [x for x in jax.tree.leaves(tree) if isinstance(x, jax.Array)]
    while not all(x.is_ready() for x in leaves):
        time.sleep(poll_s)


def checkpoint_period(cfg: Config, length: int) -> int:
    """Chunks between checkpoints: `checkpoint_every` generations rounded up to whole chunks (0:
    only at the end)."""
    return -(-cfg.checkpoint_every // length) if cfg.checkpoint_every else 0


def chunk_length(cfg: Config) -> int:
    """The largest divisor of `generations` not above `chunk`, so one compilation serves all."""
    return max(d for d in range(1, min(cfg.chunk, cfg.generations) + 1) if cfg.generations % d == 0)


def progress_line(cfg: Config, gen: int, m: dict, steps_per_s: float) -> str:
    dist = float(m["best_distance"][-1])
    legs = ""
    if cfg.leg_choices is not None and morphology.share_key(cfg.leg_choices[0]) in m:
        legs = "  legs " + " ".join(f"{k:g}x {float(m[morphology.share_key(k)][-1]):.0%}"
                                    for k in cfg.leg_choices)
    return (f"gen {gen:4d}/{cfg.generations}  best {float(m['best'][-1]):8.4f} "
            f"({dist:+.3f} {cfg.unit})  "
            f"mean {float(m['mean'][-1]):8.4f}  best-so-far {float(m['best_so_far'][-1]):8.4f}  "
            f"unstable {int(m['unstable'][-1])}{legs}  {steps_per_s:,.0f} robot-steps/s")


def evolve(cfg: Config, *, progress: Callable[[str], None] | None = print, mj_model=None,
           checkpoint_dir: str | os.PathLike | None = None,
           resume: str | os.PathLike | None = None) -> Result:
    """Evolve a population for `cfg.generations` generations and return the Result.

    Impure driver: the generations run in jitted `lax.scan` chunks; between chunks this loop
    prints a progress line and, with a `checkpoint_dir`, saves the complete GA state and the
    history every `cfg.checkpoint_every` generations (rounded up to whole chunks) and after the
    last chunk, and mirrors the history to `checkpoint_dir/history.csv`. There a SIGINT or
    SIGTERM stops the run at the end of the chunk it is in, saves a checkpoint and raises
    `checkpoint.Interrupted`. `resume=DIR` continues the run checkpointed in DIR from its newest
    intact checkpoint (refusing a config that differs) and keeps checkpointing there unless
    `checkpoint_dir` says otherwise. The same config and seed give the same Result on the same
    device, interrupted and resumed or not.
    """
    t_start = time.perf_counter()   # the model's load and the device's start-up count too
    params = params_from_config(cfg)
    length = chunk_length(cfg)
    if mj_model is None:
        mx, run = _default_model(cfg), _cached_chunk(cfg, length)
    else:
        mx = rollout.make_mjx_model(cfg, mj_model)
        run = make_chunk(cfg, mx, length)
    # warnings go to `progress`, or with progress=None to `warnings.warn`
    report = progress if progress is not None else (lambda line: warnings.warn(line, stacklevel=3))
    info = progress if progress is not None else (lambda line: None)
    for line in (identical_trials_warning(cfg), unused_ls_warning(cfg, mx)):
        if line:
            report(line)
    retrial_mx = None if mj_model is None else mx
    with contextlib.ExitStack() as stack:
        store = _open_store(cfg, checkpoint_dir, resume, stack)
        # the model's fingerprint, for the checkpoints (a resume always has a store)
        model = None if store is None else (
            default_model_digest(cfg) if mj_model is None else _model_digest(mx))
        state, chunks, start = init_state(cfg), [], 0
        if resume is not None:
            state, chunks, start = _restore(cfg, resume, store, model, report, info)
        stop = stack.enter_context(ckpt.StopOnSignal(enabled=store is not None))
        every = checkpoint_period(cfg, length)
        n_chunks, compile_s, save_s = cfg.generations // length, None, 0.0
        warm = []   # the re-trials compile once the first chunk runs (not beside its compile)
        start_retrials = lambda: warm.append(_precompile_retrials(cfg, retrial_mx))
        overlap = OVERLAP_S if _host_idle_while_running() else None
        for c, state, metrics, dt in run_chunks(run, state, params, start // length, n_chunks,
                                                dispatched=start_retrials, overlap_s=overlap):
            compile_s = dt if compile_s is None else compile_s
            chunks.append(metrics)
            gen = (c + 1) * length
            if progress is not None:
                progress(progress_line(cfg, gen, metrics, rollout.robot_steps(cfg, length) / dt))
            done, stopping = c + 1 == n_chunks, stop.requested   # one read: a stop saves first
            if store is not None and (done or stopping or (every and (c + 1) % every == 0)):
                t_save = time.perf_counter()
                with stop.protect():
                    _save(cfg, store, gen, state, chunks, model)
                save_s += time.perf_counter() - t_save
            if stopping and not done:
                raise ckpt.Interrupted(gen, store.run_dir, stop.signal_name)
        if stop.requested:   # it came during the last chunk: every generation is saved
            info(f"{stop.signal_name} came in the last chunk: finishing the run (its re-trials "
                 "and result; Ctrl-C again stops at once)")
    history = _history(chunks)
    t_retrial = time.perf_counter()
    for thread in filter(None, warm):
        thread.join()
    fragility = retrial(cfg, np.asarray(state.best_genome), mx=retrial_mx)
    retrial_s = time.perf_counter() - t_retrial
    if progress is not None:
        progress(fragility_line(float(state.best_fitness), int(state.best_generation), fragility,
                                cfg.unit))
    for line in instability_warnings(cfg, history, int(state.best_generation)):
        report(line)
    timing = {"wall_s": time.perf_counter() - t_start, "first_chunk_s": compile_s,
              "checkpoint_s": save_s, "retrial_s": retrial_s,
              "backend": jax.default_backend(), "resumed_from": start if resume else None}
    return build_result(cfg, jax.device_get(state), history, fragility, timing)


def _open_store(cfg: Config, checkpoint_dir, resume, stack: contextlib.ExitStack):
    """The checkpoint store evolve writes to (None without a directory), checked for a resume
    that has nothing to resume and a fresh run that would mix with another run's checkpoints."""
    if resume is not None and not ckpt.has_checkpoints(resume):
        raise ckpt.CheckpointError(f"{resume} holds no checkpoint to resume from (no finished "
                                   f"step in {ckpt.checkpoint_root(resume)})")
    store_dir = checkpoint_dir if checkpoint_dir is not None else resume
    if store_dir is None:
        return None
    same = resume is not None and Path(resume).resolve() == Path(store_dir).resolve()
    if not same and ckpt.has_checkpoints(store_dir):
        raise ckpt.CheckpointError(
            f"{store_dir} already holds checkpoints of a run; pass resume={str(store_dir)!r} to "
            "continue it, or choose another directory")
    return stack.enter_context(ckpt.Checkpoints(store_dir, keep=cfg.keep_checkpoints))


def _history(chunks: list[dict]) -> dict[str, np.ndarray]:
    return {k: np.concatenate([m[k] for m in chunks]) for k in chunks[0]} if chunks else {}


def _model_digest(mx) -> str:
    """A fingerprint of the MJX model (body and solver settings), so a resumed run refuses another
    body."""
    leaves = [np.asarray(x) for x in jax.tree.leaves(mx) if hasattr(x, "dtype")]
    return ckpt.digest(leaves)


def checkpoint_extra(model: str) -> dict:
    """What a checkpoint records beside the config: the model's fingerprint and the backend."""
    return {"model": model, "backend": jax.default_backend()}


def backend_warning(extra: dict, path) -> str | None:
    """A warning when a checkpoint was saved on another kind of device: runs repeat only per
    device, and the solver settings left at None are chosen per backend."""
    saved = extra.get("backend")
    if saved is None or saved == jax.default_backend():
        return None
    return (f"warning: {path} was saved on {saved}, and this run continues on "
            f"{jax.default_backend()}: the solver settings left at None are chosen per backend and "
            "runs repeat only on one device, so the rest will not match the run left alone")


def _save(cfg: Config, store, gen: int, state: GAState, chunks: list[dict], model: str) -> None:
    history = _history(chunks)
    store.save(gen, state, history, cfg.to_dict(), extra=checkpoint_extra(model))
    # the on-disk history mirrors the newest checkpoint (written after it is committed)
    result_mod.write_history_csv(store.run_dir / "history.csv", history)


def _restore(cfg: Config, resume, store, model: str, report, info
             ) -> tuple[GAState, list[dict], int]:
    source = (store if store is not None and store.run_dir.resolve() == Path(resume).resolve()
              else None)
    with contextlib.ExitStack() as stack:
        if source is None:
            source = stack.enter_context(ckpt.Checkpoints(resume, keep=cfg.keep_checkpoints))
        r = source.restore(jax.eval_shape(lambda: init_state(cfg)), config=cfg.to_dict(),
                           ignore=RESUME_FREE)
    for line in r.skipped:
        report(f"warning: {line}")
    if line := backend_warning(r.extra, source.root / str(r.step)):
        report(line)
    if r.extra.get("model") != model:
        raise ckpt.CheckpointError(f"checkpoint {source.root / str(r.step)} was saved with another "
                                   "body or solver model than this run's")
    if r.step % chunk_length(cfg) or int(r.state.generation) != r.step:
        raise ckpt.CheckpointError(f"checkpoint {source.root / str(r.step)} is not at a chunk "
                                   f"boundary of this config (chunk length {chunk_length(cfg)})")
    state = jax.tree.map(jnp.asarray, r.state)
    if store is not None:   # the on-disk history is the restored checkpoint's from now on
        result_mod.write_history_csv(store.run_dir / "history.csv", r.history)
    info(f"resumed from generation {r.step} ({source.root / str(r.step)})")
    return state, ([r.history] if r.history else []), r.step


def identical_trials_warning(cfg: Config) -> str | None:
    """A warning when a genome's `cfg.trials` trials would repeat one another (nothing perturbed;
    a steered task's trials alternate two commands): the run costs that many times the compute
    for the score of one (of two)."""
    kinds = 2 if cfg.steered else 1
    if cfg.trials > kinds and not cfg.perturbed:
        what = "the same trial" if kinds == 1 else "each command's trial"
        return (f"warning: trials={cfg.trials} with no perturbation (perturb_angle, "
                f"perturb_velocity and perturb_friction all 0) runs {what} "
                f"{cfg.trials // kinds} times; set a perturbation, or trials={kinds}")
    return None


def unused_ls_warning(cfg: Config, mx) -> str | None:
    """A warning when `cfg.ls_iterations` is set but the line search that runs on `mx` is the
    exact one (`line_search="exact"`, the GPU's default), which takes no iterations: the setting
    would change nothing, silently."""
    if (cfg.ls_iterations != Config.ls_iterations and cfg.impl == "jax"
            and solver_loop.line_search_for(mx, cfg.line_search) == "exact"):
        return (f"warning: ls_iterations={cfg.ls_iterations} is unused: the exact line search "
                "(line_search='exact', the GPU's default) finds its minimum in one pass; set "
                "line_search='zoom' for MJX's iterative search")
    return None


def instability_warnings(cfg: Config, history: dict, best_generation: int) -> list[str]:
    """Warnings for a run in which trials blew up (scored 0, never selected), so that a run that
    mostly measured numerical failure is not mistaken for a result."""
    out = []
    bad = int(np.sum(history.get("unstable", 0)))
    total = len(history.get("unstable", ())) * cfg.population * cfg.trials
    if bad:
        out.append(f"warning: {bad} of {total} trials ({100 * bad / total:.1f}%) became unstable "
                   "(NaN, infinite or implausible state) and scored 0; if that is many, check "
                   "friction, joint_strength, max_joint_speed and the solver iterations")
    if best_generation < 0:
        out.append("warning: no genome was ever scored with every trial stable: the run has no "
                   "best genome (best_generation -1)")
    return out


def fragility_line(best_fitness: float, best_generation: int, f: dict,
                   unit: str = "m") -> str:
    if best_generation < 0:
        return "no stable genome was scored in this run"
    line = (f"best fitness {best_fitness:.4f} (generation {best_generation}); "
            f"{len(f['distances'])} perturbed re-trials: distance {f['mean']:.3f} +- "
            f"{f['std']:.3f} {unit} (min {f['min']:.3f}, max {f['max']:.3f})")
    if f.get("unstable"):   # a blown-up re-trial scores 0: say so, or it reads as standing
        line += (f"; warning: {f['unstable']} of {len(f['distances'])} re-trials became "
                 f"unstable and count as 0 {unit}")
    return line


def build_result(cfg: Config, s: GAState, history: dict, fragility: dict, timing: dict) -> Result:
    """A Result from a final (host) state of one run."""
    return Result(
        config=cfg, history=history, best_genome=np.asarray(s.best_genome),
        best_fitness=float(s.best_fitness), best_generation=int(s.best_generation),
        best_index=int(s.best_index), best_population=np.asarray(s.best_population),
        best_trial_key=np.asarray(s.best_trial_key),
        final_population=np.asarray(s.last_population), final_fitness=np.asarray(s.last_fitness),
        final_trial_key=np.asarray(s.last_trial_key), fragility=fragility, timing=timing)


def summarize_distances(d: np.ndarray, unstable: np.ndarray, angle: float) -> dict:
    """Re-trial distances and their summary; "std" is the sample standard deviation (ddof 1), as
    in `analysis.summarize`."""
    return {"distances": d.tolist(), "mean": float(d.mean()),
            "std": float(d.std(ddof=1)) if d.size > 1 else 0.0,
            "min": float(d.min()), "max": float(d.max()), "unstable": int(unstable.sum()),
            "angle": angle}


def evaluate(cfg: Config, genomes, key=None, *, mj_model=None) -> np.ndarray:
    """Fitness (batch,) of `genomes` (batch, genome_size) with the same rollout the GA uses.

    With the batch, device and `key` (the trial key) of a generation, this reproduces the scores
    that generation recorded. `key` matters only for perturbed configs.
    """
    genomes = np.asarray(genomes, np.float32)
    if genomes.ndim != 2 or genomes.shape[1] != cfg.genome_size:
        raise ValueError(f"genomes must have shape (batch, {cfg.genome_size}) for this config "
                         f"({cfg.num_weights} weights + 3 rhythm genes"
                         f"{'' if cfg.leg_choices is None else ' + the legs gene'}); got "
                         f"{genomes.shape}")
    key = jax.random.PRNGKey(0) if key is None else _check_key(key)
    if mj_model is None:
        fn = _cached_score(cfg)
    else:
        mx = rollout.make_mjx_model(cfg, mj_model)
        fn = xla.jit(lambda phys, g, k: rollout.score(cfg, mx, phys, g, k))
    fit, _ = fn(params_from_config(cfg).physics, genomes, key)
    return np.asarray(fit)


def _check_key(key):
    """A raw PRNG key as `jax.random.PRNGKey` makes it (uint32 of shape (2,)), or ValueError."""
    if key is None:
        return None
    if jnp.issubdtype(getattr(key, "dtype", None), jax.dtypes.prng_key):
        key = jax.random.key_data(key)    # a typed key (jax.random.key) holds the same data
    k = np.asarray(key)
    if k.shape != (2,) or k.dtype != np.uint32:
        raise ValueError(f"key must be a PRNG key as jax.random.PRNGKey(seed) makes it (uint32, "
                         f"shape (2,)); got {k.dtype} of shape {k.shape}")
    return jnp.asarray(k)


# Config fields that never enter a compiled generation, score or re-trial: the loop's, the
# seed (it is in the state) and those that enter as `Params` arrays. Configs that differ only in
# these share compiled programs. (`sweep.program_key` is the finer key of which runs may be
# stacked into one vmapped sweep program.)
NOT_COMPILED = ("generations", "seed", "chunk", "checkpoint_every", "keep_checkpoints",
                "retrials", "retrial_angle", "friction", "pitch", "joint_strength",
                "carpet_friction", "rough_height", "mutation_rate", "mutation_scale",
                "init_weight_scale", "init_output_scale")


def _program_config(cfg: Config) -> Config:
    """The config with every field in `NOT_COMPILED` at its default: the compiled-program key."""
    return dataclasses.replace(cfg, **{f: getattr(Config, f) for f in NOT_COMPILED})


# Compiled programs for the default asset, shared by every call whose config has the same
# `_program_config` (tests, notebooks and sweeps re-use them instead of recompiling).
def _default_model(cfg: Config):
    return _model_for(_program_config(cfg))


@functools.lru_cache(maxsize=16)
def _model_for(cfg: Config):
    return rollout.make_mjx_model(cfg)


def default_model_digest(cfg: Config) -> str:
    """`_model_digest` of `_default_model(cfg)`, computed once (on a GPU it costs a host copy of
    each of the model's arrays)."""
    return _digest_for(_program_config(cfg))


@functools.lru_cache(maxsize=16)
def _digest_for(cfg: Config) -> str:
    return _model_digest(_model_for(cfg))


def _cached_chunk(cfg: Config, length: int):
    return _chunk_for(_program_config(cfg), length)


@functools.lru_cache(maxsize=16)
def _chunk_for(cfg: Config, length: int):
    return make_chunk(cfg, _model_for(cfg), length)


def _cached_score(cfg: Config):
    return _score_for(_program_config(cfg))


@functools.lru_cache(maxsize=16)
def _score_for(cfg: Config):
    mx = _model_for(cfg)
    return xla.jit(lambda phys, g, k: rollout.score(cfg, mx, phys, g, k))


def precompile(fn, *args) -> threading.Thread:
    """Compiles the jitted `fn` for `args` in a background thread, so that a program needed later
    (the end-of-run re-trials) compiles while the generations run: XLA compiles without holding
    Python's lock, and a later call of `fn` on arguments of the same types reuses the program.
    Join the thread before that call (else it compiles a second time). An error here is left for
    that call to raise."""
    def work():
        try:
            fn.lower(*args).compile()
        except Exception:   # noqa: BLE001  (the call after `join` raises it, with its traceback)
            pass
    thread = threading.Thread(target=work, name="mjx_quad-precompile", daemon=True)
    thread.start()
    return thread


def _host_idle_while_running() -> bool:
    return jax.default_backend() == "gpu"


def _precompile_retrials(cfg: Config, mx) -> threading.Thread | None:
    """On a GPU, starts compiling the end-of-run re-trials' program (7.5-40 s on an H100, with the
    step's levers) while the generations run, when the host's cores are otherwise idle. On a CPU
    the generations use the cores it would take (measured: no gain), so None. `evolve` starts it
    once the first chunk runs, not beside that chunk's own tracing and compile."""
    if not _host_idle_while_running():
        return None
    return precompile(_cached_retrial(cfg, cfg.retrials, float(cfg.retrial_angle), mx),
                      *_retrial_args(cfg, np.zeros(cfg.genome_size, np.float32)))


def _cached_retrial(cfg: Config, n: int, angle: float, mx=None):
    if mx is None:
        return _retrial_for(_program_config(cfg), n, angle)
    # An mjx.Model holds arrays and cannot key an lru_cache: cache by identity, holding the model
    # so that its id stays its own (a run's precompile and final re-trials share one program).
    key = (_program_config(cfg), n, angle, id(mx))
    if key not in _CUSTOM_RETRIALS:
        while len(_CUSTOM_RETRIALS) >= 4:
            _CUSTOM_RETRIALS.pop(next(iter(_CUSTOM_RETRIALS)))
        _CUSTOM_RETRIALS[key] = (mx, xla.jit(retrial_fn(cfg, n, angle, mx)))
    return _CUSTOM_RETRIALS[key][1]


_CUSTOM_RETRIALS: dict = {}


@functools.lru_cache(maxsize=16)
def _retrial_for(cfg: Config, n: int, angle: float):
    return xla.jit(retrial_fn(cfg, n, angle))


def retrial_fn(cfg: Config, n: int, angle: float, mx=None) -> Callable:
    """The pure `(genome, phys, key) -> Outcome` of `n` re-trials (unjitted, for vmapping)."""
    mx = _model_for(cfg) if mx is None else mx

    def run(genome, phys, key):
        pert = rollout.sample_perturbation(key, n, angle, angle, 0.0)
        return rollout.simulate(cfg, mx, phys, jnp.broadcast_to(genome, (n, genome.shape[0])), pert)

    return run


def retrial_key(seed: int):
    """The PRNG key of a run's end-of-run re-trials (shared by `retrial`, sweeps and analysis)."""
    return jax.random.PRNGKey(seed + 7919)


def _retrial_args(cfg: Config, genome, key=None) -> tuple:
    """(genome, physics, key): the arguments of `retrial`'s program, as `precompile` needs them."""
    key = retrial_key(cfg.seed) if key is None else key
    return jnp.asarray(genome, jnp.float32), body.physics_from_config(cfg), key


def retrial(cfg: Config, genome, n: int | None = None, angle: float | None = None, key=None,
            mx=None) -> dict:
    """Fragility of one genome: its distance over `n` re-trials whose initial joint angles and
    velocities are perturbed by N(0, angle). Returns distances and their summary."""
    n = cfg.retrials if n is None else n
    angle = cfg.retrial_angle if angle is None else angle
    if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 1:
        raise ValueError(f"retrial: n must be a positive integer, got {n!r}")
    if isinstance(angle, bool) or not isinstance(angle, numbers.Real) or not np.isfinite(angle) \
            or angle < 0:
        raise ValueError(f"retrial: angle must be a finite number >= 0, got {angle!r}")
    genome = result_mod.check_genome(cfg, genome, "retrial genome")
    run = _cached_retrial(cfg, int(n), float(angle), mx)
    out = jax.device_get(run(*_retrial_args(cfg, genome, _check_key(key))))
    return summarize_distances(np.asarray(out.distance), np.asarray(out.unstable), angle)
