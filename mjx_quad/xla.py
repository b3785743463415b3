"""`jax.jit` with the package's XLA compile options.

On the CPU, XLA's YNNPACK fusions (`xla_cpu_experimental_ynn_fusion_type`) run MJX's small
reductions, the constraint solver's line search above all, slowly: without them a step of 30
robots is 1.7-2.0x faster on two cores and whole GA generations 2.5-2.7x (benchmarks/RESULTS.md,
session 7), and a saved walker's 96 re-trials keep their distribution (3.323 +- 0.406 m against
3.325 +- 0.402 m).
So `jit` turns them off there. The option is passed per program rather than in XLA_FLAGS,
because a jaxlib that lacks a flag aborts the process on an unknown XLA_FLAGS entry but only
refuses an unknown compile option, which `options` checks once. `MJX_QUAD_YNNPACK=1` keeps
XLA's default. GPUs get no options.

`cache_writes_in_background` moves JAX's persistent-cache writes off the path from a compile to
the device.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import functools
import os
import time

import jax
import jax.numpy as jnp

YNN_ENV = "MJX_QUAD_YNNPACK"
_CPU = {"xla_cpu_experimental_ynn_fusion_type": ""}


@functools.cache
def _accepted(backend: str) -> dict:
    if backend != "cpu":
        return {}
    try:
        jax.jit(lambda x: x + 1, compiler_options=_CPU).lower(jnp.zeros(1)).compile()
    except Exception:   # an older or newer jaxlib without the option: XLA's defaults
        return {}
    return dict(_CPU)


def options() -> dict:
    """The compile options for JAX's default backend."""
    if os.environ.get(YNN_ENV, "").strip() == "1":
        return {}
    return dict(_accepted(jax.default_backend()))


_EXTRA: list[dict] = []


@contextlib.contextmanager
def extra_options(**opts):
    """Adds XLA compile options (e.g. `xla_gpu_command_buffer_scheduling_mode="CONCURRENT"`) to
    the programs `jit` wraps inside this context: per-program A/B runs of XLA settings in one
    process, which XLA_FLAGS (read once, at start) cannot give."""
    _EXTRA.append(dict(opts))
    try:
        yield
    finally:
        _EXTRA.pop()


def jit(fn=None, **kwargs):
    """`jax.jit(fn, **kwargs)` with `options()` and any `extra_options` (also usable as a bare
    decorator)."""
    if fn is None:
        return functools.partial(jit, **kwargs)
    opts = options()
    for extra in _EXTRA:
        opts.update(extra)
    return jax.jit(fn, compiler_options=opts, **kwargs)


_CACHE_WRITER: list[concurrent.futures.ThreadPoolExecutor] = []
WRITE_DELAY_S = 0.05   # lets the compiling thread hand its program to the device first


def cache_writes_in_background() -> bool:
    """Write programs to JAX's persistent compilation cache in a worker thread.

    JAX writes a newly compiled program to the cache (serialising the executable) inside the
    call that compiled it, before that call hands the program to the device, so the device waits
    for the disk: 0.2-0.3 s for the paper run's chunk program on an H200, 0.7 s on a 2-core CPU
    (benchmarks/RESULTS.md, session 27). Here the call returns at once and one worker writes each
    program meanwhile; the process waits for pending writes when it exits, so none is lost. The
    programs are the same, cached or not. Goes through JAX's private `compiler._cache_write`:
    where a JAX lacks it, writes stay where they were and this returns False."""
    from jax._src import compiler

    inner = getattr(compiler, "_cache_write", None)
    if inner is None:
        return False
    if _CACHE_WRITER:
        return True
    pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="mjx_quad-cache-write")
    _CACHE_WRITER.append(pool)

    def later(args, kwargs):
        time.sleep(WRITE_DELAY_S)
        inner(*args, **kwargs)   # JAX's own: a failed write is a warning, never an error

    @functools.wraps(inner)
    def write(*args, **kwargs):
        seconds = args[1] if len(args) > 1 else kwargs.get("compile_time_secs")
        if isinstance(seconds, (int, float)) and (
                seconds < jax.config.jax_persistent_cache_min_compile_time_secs):
            return inner(*args, **kwargs)   # a quick compile: JAX writes nothing
        pool.submit(later, args, kwargs)

    compiler._cache_write = write
    return True

