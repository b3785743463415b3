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
"""

from __future__ import annotations

import contextlib
import functools
import os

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


def knob(env: str, allowed: tuple[str, ...], default: str | None = None) -> str:
    """A benchmark knob's value from the environment variable `env` (read when a program is
    traced): `default` (the first allowed value if None) when unset; a ValueError naming the
    allowed values for any other."""
    raw = os.environ.get(env, "").strip()
    if not raw:
        return allowed[0] if default is None else default
    if raw not in allowed:
        raise ValueError(f"{env}={raw!r}: use {', '.join(allowed[:-1])} or {allowed[-1]}")
    return raw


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
