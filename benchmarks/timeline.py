"""Where a whole `mjx-quad evolve` process's wall time goes, from the interpreter's start to
its exit: the imports, then `mjx_quad.cli.main` run in this process with the evolve loop's
steps timed (the backend's start-up, the model, the checkpoint store, the initial state, each
chunk, each checkpoint, the re-trials, the result's files). Prints one markdown table: each
step's start (seconds since the process started) and its length.

    python benchmarks/timeline.py evolve --preset paper -o /tmp/paper

The arguments are `mjx-quad`'s. The steps are timed by wrapping the functions `evolve` calls,
so the run is the same run (the same programs and history). JAX's own compile events (tracing,
lowering to MLIR, XLA's compile, the persistent cache) are listed too, each with the thread it ran
in, so that a chunk's time splits into compile and run. `--serial-backend`, before `mjx-quad`'s
arguments, undoes session 27's lever for an A/B: the backend starts on the first array, after
the imports, instead of in `cli.start_backend`'s thread during them.
"""

import functools
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from mjx_quad import cli  # noqa: E402  (light: no JAX, no MuJoCo)

_OFFSET = cli._process_age_s() - time.perf_counter()   # perf_counter -> seconds since the start
EVENTS: list[tuple[str, float, float]] = []       # (step, start, length)


def now() -> float:
    return time.perf_counter() + _OFFSET


def timed_import(name: str):
    t = now()
    module = __import__(name, fromlist=["_"])
    EVENTS.append((f"import {name}", t, now() - t))
    return module


def wrap(owner, attr: str, label: str | None = None, thread: bool = False,
         min_s: float = 0.0) -> None:
    """Replace `owner.attr` with a timed version (a generator's time counts until it ends);
    `thread` adds the name of the thread it ran in to the label; calls under `min_s` go
    unlisted."""
    fn = getattr(owner, attr)
    label = label or attr

    @functools.wraps(fn)
    def timed(*args, **kwargs):
        t = now()
        try:
            return fn(*args, **kwargs)
        finally:
            where = f" ({threading.current_thread().name})" if thread else ""
            if now() - t >= min_s:
                EVENTS.append((label + where, t, now() - t))

    setattr(owner, attr, timed)


def wrap_chunks(evolution) -> None:
    """Time each chunk `run_chunks` yields: from the previous yield (or its start) to this one."""
    inner = evolution.run_chunks

    def run_chunks(*args, **kwargs):
        t = now()
        for item in inner(*args, **kwargs):
            EVENTS.append((f"chunk {item[0]} (until its metrics are on the host)", t, now() - t))
            yield item
            t = now()

    evolution.run_chunks = run_chunks


MIN_COMPILE_EVENT_S = 0.2   # JAX's compile events shorter than this are summed, not listed


def listen_to_compiles(small: dict) -> None:
    """Record JAX's compile-duration events (which end when they are reported)."""
    import jax

    def on_duration(event: str, duration: float, **_) -> None:
        if "compile" not in event and "cache" not in event:
            return
        name = event.rsplit("/", 1)[-1]
        if duration < MIN_COMPILE_EVENT_S:
            small[name] = small.get(name, 0.0) + duration
            return
        where = threading.current_thread().name
        EVENTS.append((f"  jax: {name} ({where})", now() - duration, duration))

    jax.monitoring.register_event_duration_secs_listener(on_duration)
    from jax._src import compilation_cache, compiler   # private: timed only if still there
    for owner, attr in ((compiler, "_cache_write"), (compilation_cache, "compress_executable")):
        if hasattr(owner, attr):
            wrap(owner, attr, f"  jax: {attr} (the persistent cache's write)", thread=True,
                 min_s=0.01)


def main(argv: list[str]) -> int:
    serial = argv[:1] == ["--serial-backend"]
    argv = argv[serial:]
    EVENTS.append(("interpreter start-up and the package's light import", 0.0, now()))
    timed_import("jax")
    small: dict[str, float] = {}
    listen_to_compiles(small)
    wrap(cli, "_warm_backend", "  the backend's start, first array and compile", thread=True)
    if serial:
        cli.start_backend = lambda: None
    else:
        cli.start_backend()   # where `mjx-quad evolve` starts it: after importing JAX
    timed_import("mujoco")
    timed_import("mjx_quad.mjx_import")   # MJX
    evolution = timed_import("mjx_quad.evolution")
    from mjx_quad import checkpoint, result

    wrap(evolution, "params_from_config", "params (the backend starts on its first array)")
    wrap(evolution, "_default_model", "the MJX model")
    wrap(evolution, "_open_store", "the checkpoint store")
    wrap(evolution, "default_model_digest", "the model's fingerprint")
    wrap(evolution, "init_state", "the initial state")
    wrap(evolution, "_precompile_retrials", "start the re-trials' compile thread")
    wrap(evolution, "_save", "checkpoint")
    wrap(evolution, "retrial", "re-trials (joining their compile)")
    wrap(evolution, "build_result", "the Result")
    wrap(result.Result, "save", "the result's files")
    wrap(checkpoint.Checkpoints, "__exit__", "close the checkpoint store")
    wrap_chunks(evolution)
    wrap(cli, "compile_cache", "the compile cache's setting")
    t = now()
    rc = cli.main(argv)
    EVENTS.append(("cli.main", t, now() - t))
    print("\n| step | start (s) | length (s) |\n|---|---|---|")
    for label, start, length in sorted(EVENTS, key=lambda e: e[1]):
        print(f"| {label} | {start:.2f} | {length:.2f} |")
    for name, total in sorted(small.items()):
        print(f"| jax: {name}, events under {MIN_COMPILE_EVENT_S} s (sum) | | {total:.2f} |")
    print(f"| **until the table** | | **{now():.2f}** |")
    return rc


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
