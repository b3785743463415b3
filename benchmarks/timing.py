"""The timing loop of the benchmarks that time one piece of the step alone (`hessian.py`,
`exact_search.py`): jit and vmap a function, call it once (its compile), then `calls` times."""

import time

import jax
import numpy as np


def piece(fn, args, calls: int):
    """(first output as numpy, compile seconds, best ms, median ms) of `jit(vmap(fn))(*args)`."""
    t0 = time.perf_counter()
    run = jax.jit(jax.vmap(fn))
    out = np.asarray(run(*args))
    compile_s, times = time.perf_counter() - t0, []
    for _ in range(calls):
        t0 = time.perf_counter()
        run(*args).block_until_ready()
        times.append(time.perf_counter() - t0)
    return out, compile_s, 1e3 * min(times), 1e3 * float(np.median(times))
