"""Where a whole `mjx-quad evolve` process's wall time goes, from the interpreter's start to
its exit: the imports, then `mjx_quad.cli.main` run in this process with the evolve loop's
steps timed (the backend's start-up, the model, the checkpoint store, the initial state, each
chunk, each checkpoint, the re-trials, the result's files). Prints one markdown table: each
step's start (seconds since the process started) and its length.

    python benchmarks/timeline.py evolve --preset paper -o /tmp/paper

The arguments are `mjx-quad`'s. The steps are timed by wrapping the functions `evolve` calls,
so the run is the same run (the same programs and history).
"""

import functools
import sys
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


def wrap(owner, attr: str, label: str | None = None) -> None:
    """Replace `owner.attr` with a timed version (a generator's time counts until it ends)."""
    fn = getattr(owner, attr)
    label = label or attr

    @functools.wraps(fn)
    def timed(*args, **kwargs):
        t = now()
        try:
            return fn(*args, **kwargs)
        finally:
            EVENTS.append((label, t, now() - t))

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


def main(argv: list[str]) -> int:
    EVENTS.append(("interpreter start-up and the package's light import", 0.0, now()))
    timed_import("jax")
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
    print(f"| **until the table** | | **{now():.2f}** |")
    return rc


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
