"""MJX-JAX's constraint-solver loop with a fixed trip count.

MJX-JAX runs a step's solver iterations in a `lax.while_loop` whose exit depends on the data (the
iteration cap, or convergence). On a GPU such a loop copies its condition back to the host on
every trip, a device-to-host sync inside each time step. Inside `fixed_trips(n)` that loop is
traced instead as a scan of exactly n trips, each applying the body only where the condition still
holds: the same iterations on the same values as a vmapped `while_loop` (which also runs the body
for every robot and keeps the finished ones), with no sync. n must bound the loop: MJX's condition
stops it after `Model.opt.iterations` trips, which `step` passes.

`step(..., straight=True)` (`Config.unroll_solver`, on by default on a GPU) goes further: the n
trips, and each trip's fixed line-search scan, are traced one after another, so a step has no
loop at all. Same arithmetic; on a GPU fewer kernels and loop-carried copies (1.29x at batch 30),
on a CPU slower.

`step(..., line_search="exact")` (`Config.line_search`, on by default on a GPU) swaps MJX's
iterative line search for `line_search.linesearch`, which finds the same minimum in one pass
(1.35x at batch 30 on a GPU, and compiles 2.9x faster; on a CPU no faster).

`step(..., fused=True)` (`Config.fused_newton`, on by default on a GPU for small programs) runs
the whole solver as one kernel a robot (`newton`; 1.41x more at batch 30), or with the zoom
search only its linear solves; either way the smooth stage's mass-matrix factorisation and solve
are one kernel too (`newton.solve_mass`).

`step(..., lanes_on=True)` (`Config.lanes`, on by default on a GPU for programs of at least
4,096 robots, where the solver is not fused) writes the solver's and the mass matrix's Cholesky
solves and the J v, J' f products as elementwise code (`lanes`; 1.18x at 16,384 robots on an
H100), and sums its Hessian over only the rows that touch each entry (1.23x more, H200).

`step(..., sums=True)` (`Config.static_sums`, on by default on a GPU) runs MJX's sums up the body
tree as additions instead of scatter-adds (`static_sums`; 136 -> 88 kernels and 1.59x at batch
30 on an H100, 1.33x at 16,384).

MJX's solver is reached through `mujoco.mjx._src.solver`, a private module: its `jax` name is
replaced by a forwarder that changes only `lax.while_loop` (and, straight, `lax.scan`'s unrolling),
and only inside `fixed_trips`; its `_linesearch`, `_update_gradient` and `solve`, and
`mujoco.mjx._src.smooth`'s `factor_m` and `solve_m`, by ones that are MJX's own outside
`exact_line_search` and `fused_newton`. If a future MJX moves these, `step`
falls back to the plain `mjx.step` (same results, slower), or refuses `line_search="exact"` and
`fused_newton=True`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mjx_quad import line_search as exact_ls
from mjx_quad import lanes, newton, static_sums, tracing
from mjx_quad.config import LINE_SEARCHES
from mjx_quad.mjx_import import mjx

_state = tracing.Settings(trips=None, straight=False, exact=False, fused=None, lanes=False)
_ZOOM = None   # MJX's own line search, once installed
_GRADIENT = None   # MJX's own gradient update, once installed
_CONSTRAINT = None   # MJX's own constraint update, once installed
_SOLVE = None   # MJX's own solver, once installed
_FACTOR_M = _SOLVE_M = None   # MJX's own mass-matrix factorisation and solve, once installed


def _masked_scan(cond_fun, body_fun, init_val, trips: int, straight: bool):
    def trip(val):
        go = cond_fun(val)
        new = body_fun(val)
        return jax.tree.map(lambda a, b: jnp.where(go, a, b), new, val)
    if straight:
        for _ in range(trips):
            init_val = trip(init_val)
        return init_val
    return jax.lax.scan(lambda v, _: (trip(v), None), init_val, None, length=trips)[0]


class _Lax:
    """`jax.lax`, but for `while_loop` (and, straight, `scan`) inside `fixed_trips`."""

    def __getattr__(self, name):
        return getattr(jax.lax, name)

    @staticmethod
    def while_loop(cond_fun, body_fun, init_val):
        trips = _state.trips
        if trips is None:
            return jax.lax.while_loop(cond_fun, body_fun, init_val)
        return _masked_scan(cond_fun, body_fun, init_val, trips, _state.straight)

    @staticmethod
    def scan(*args, **kwargs):
        if _state.trips is not None and _state.straight:
            kwargs["unroll"] = True   # the line search: fixed trips, traced one after another
        return jax.lax.scan(*args, **kwargs)


class _Jax:
    """`jax`, with `_Lax` for `lax`."""

    lax = _Lax()

    def __getattr__(self, name):
        return getattr(jax, name)


def _linesearch(m, d, ctx):
    if _state.exact:
        return exact_ls.linesearch(m, d, ctx, lanes.mul_j if _state.lanes else None)
    return _ZOOM(m, d, ctx)


def _update_gradient(m, d, ctx):
    if _state.fused == "gradient":
        return newton.update_gradient(m, d, ctx)
    if _state.lanes:
        return lanes.update_gradient(m, d, ctx)
    return _GRADIENT(m, d, ctx)


def _update_constraint(m, d, ctx):
    if _state.lanes:
        return lanes.update_constraint(m, d, ctx)
    return _CONSTRAINT(m, d, ctx)


def _solve(m, d):
    if _state.fused == "solver":
        if newton.fits(d):
            return newton.solve_constraints(m, d)
        with fused_newton("gradient"):   # too many rows for one program: fuse the solves only
            return _SOLVE(m, d)
    return _SOLVE(m, d)


def _mass_fused(m) -> bool:
    from mujoco.mjx._src import support
    return _state.fused is not None and not support.is_sparse(m)


def lanes_running() -> bool:
    """Whether the step being traced runs the solver as `lanes` code."""
    return bool(_state.lanes)


def _mass_lanes(m) -> bool:
    from mujoco.mjx._src import support
    return _state.lanes and not support.is_sparse(m)


def _factor_m(m, d):
    if _mass_fused(m):
        return d   # `_solve_m` factorises as it solves; qLD is left as it was
    if _mass_lanes(m):
        return d.tree_replace({"_impl.qLD": lanes.factor(d._impl.M)})
    return _FACTOR_M(m, d)


def _solve_m(m, d, x):
    if _mass_fused(m):
        return newton.solve_mass(d._impl.M, x)
    if _mass_lanes(m):
        return lanes.solve_factored(d._impl.qLD, x)
    return _SOLVE_M(m, d, x)


def _install_mass() -> None:
    """With `fused_newton`, the smooth stage's dense mass-matrix factorisation and solve (MJX's
    `smooth.factor_m`, `smooth.solve_m`, about 12 kernels) become one kernel, `newton.solve_mass`
    (MJX's own if this MJX moved them)."""
    global _FACTOR_M, _SOLVE_M
    try:
        from mujoco.mjx._src import smooth
    except ImportError:
        return
    if smooth.factor_m is _factor_m or not (callable(getattr(smooth, "factor_m", None))
                                            and callable(getattr(smooth, "solve_m", None))):
        return
    _FACTOR_M, _SOLVE_M = smooth.factor_m, smooth.solve_m
    smooth.factor_m, smooth.solve_m = _factor_m, _solve_m


def _install() -> bool:
    global _ZOOM, _GRADIENT, _SOLVE, _CONSTRAINT
    try:
        from mujoco.mjx._src import solver
    except ImportError:
        return False
    _install_mass()
    if isinstance(getattr(solver, "jax", None), _Jax):
        return True
    if (getattr(solver, "jax", None) is not jax or not callable(getattr(solver, "solve", None))
            or not callable(getattr(solver, "_linesearch", None))
            or not callable(getattr(solver, "_update_gradient", None))
            or not callable(getattr(solver, "_update_constraint", None))):
        return False
    _ZOOM, _GRADIENT, _SOLVE = solver._linesearch, solver._update_gradient, solver.solve
    _CONSTRAINT = solver._update_constraint
    solver._linesearch, solver._update_gradient, solver.solve = (_linesearch, _update_gradient,
                                                                 _solve)
    solver._update_constraint = _update_constraint
    solver.jax = _Jax()
    return True


INSTALLED = _install()


def fixed_trips(n: int, straight: bool = False):
    """While tracing inside this context, MJX-JAX's solver loop is a masked scan of `n` trips;
    `straight`: the trips, and the line search's, traced one after another with no loop at all
    (a step of straight-line code: longer to compile, one region for XLA to fuse and to capture
    in a CUDA graph)."""
    if n < 1:
        raise ValueError(f"fixed_trips needs n >= 1, got {n}")
    return _state.set(trips=int(n), straight=bool(straight))


def exact_line_search(on: bool = True):
    """While tracing inside this context, MJX-JAX's solver uses `line_search.linesearch`."""
    return _state.set(exact=bool(on))


def fused_newton(mode: str | None = "solver"):
    """While tracing inside this context, MJX-JAX's Newton solver runs as one kernel a robot
    (`mode` "solver": `newton.solve_constraints`, which has the exact line search) or only its
    gradient updates' solves do ("gradient": `newton.update_gradient`); None: MJX's own."""
    return _state.set(fused=mode)


def _why_not(m, supports) -> str | None:
    """None if a replacement whose own check is `supports` can run on model `m`, else why not."""
    if m.impl != mjx.Impl.JAX:
        return "it needs MJX-JAX (impl='jax')"
    if not INSTALLED:
        return "this MJX's solver could not be patched"
    return supports(m)


def _why_not_fused(m) -> str | None:
    return _why_not(m, newton.supports)


# The most robots stepped together for which `fused_newton=None` fuses. One program a robot is
# fast while all of them run at once. Rollout, fused against unfused (H200, session 13): 1.47x at
# 30 robots, 1.38x at 240, 1.09x at 1,024, 1.04x at 2,048, 0.99x at 4,096; 0.52x at 16,384
# (H100, session 10).
FUSED_MAX_ROBOTS = 2048


def fused_newton_for(m, fused: bool | str | None, robots: int = 1) -> bool | str:
    """Whether `step` fuses the Newton solver on model `m` for `fused`: as given, or for None on
    a GPU where `m` allows it (MJX-JAX, Newton, pyramidal cones) and at most `FUSED_MAX_ROBOTS`
    `robots` are stepped together."""
    if fused is not None:
        return fused
    return (jax.default_backend() == "gpu" and robots <= FUSED_MAX_ROBOTS
            and _why_not_fused(m) is None)


def _why_not_exact(m) -> str | None:
    return _why_not(m, exact_ls.supports)


def line_search_for(m, line_search: str | None) -> str:
    """The line search `step` runs on model `m` for `line_search`: as given, or for None "exact"
    on a GPU where `m` allows it (MJX-JAX, pyramidal cones, no friction loss), else "zoom"."""
    if line_search is not None:
        return line_search
    return "exact" if jax.default_backend() == "gpu" and _why_not_exact(m) is None else "zoom"


def static_sums_for(m, sums: bool | None) -> bool:
    """Whether `step` sums up model `m`'s body tree with `static_sums` for `sums`: as given, or
    for None on a GPU where it applies (MJX-JAX, and MJX's tree scan found to patch)."""
    if sums is not None and not isinstance(sums, bool):
        raise ValueError(f"static_sums must be True, False or None, got {sums!r}")
    applies = m.impl == mjx.Impl.JAX and static_sums.INSTALLED
    if sums and not applies:
        why = ("it needs MJX-JAX (impl='jax')" if m.impl != mjx.Impl.JAX
               else "this MJX's tree scan could not be patched")
        raise ValueError(f"static_sums=True cannot be used here: {why}")
    if sums is None:
        return applies and jax.default_backend() == "gpu"
    return sums


def _why_not_lanes(m) -> str | None:
    return _why_not(m, lanes.supports)


# The fewest robots stepped together for which `lanes=None` takes `lanes`: measured 1.10x at 4,096
# robots and 1.18x at 16,384 (H100, session 34), for a compile about 28 s longer; not measured
# between `FUSED_MAX_ROBOTS` and 4,096, where a short sweep could lose more to the compile.
LANES_MIN_ROBOTS = 4096


def lanes_for(m, on: bool | None, fused: bool | str, robots: int = 1) -> bool:
    """Whether `step` runs the solver's solves as `lanes` code on model `m` for `on`, where the
    solver is not `fused`: as given, or for None on a GPU where `m` allows it and at least
    `LANES_MIN_ROBOTS` `robots` are stepped together."""
    if fused:
        return False
    if on is None:
        return (jax.default_backend() == "gpu" and robots >= LANES_MIN_ROBOTS
                and _why_not_lanes(m) is None)
    return bool(on)


def step(m, d, straight: bool | None = False, line_search: str | None = "zoom",
         fused: bool | str | None = False, sums: bool | None = False,
         lanes_on: bool | None = False):
    """`mjx.step`, with MJX-JAX's solver loop as a fixed-trip scan (MJX-Warp: unchanged);
    `straight`: see `fixed_trips`; None: straight when JAX's default backend is a GPU (there 1.29x
    faster at batch 30 and 1.14x at 16,384, H200; on a CPU slower). `line_search`: "zoom" (MJX's)
    or "exact" (`line_search.linesearch`; MJX-JAX only); None: exact on a GPU where the model
    allows it (there 1.35x at batch 30, H100; on a CPU no faster), else zoom. `fused`: the Newton
    solver as one kernel a robot (`newton`; with the zoom search, or `fused="gradient"`, only its
    linear solves); None: on a GPU where the model allows it, as for one robot (`rollout.resolved`
    decides None for a whole program). `sums`: MJX-JAX's sums up the body tree as additions
    (`static_sums`); None: on a GPU. `lanes_on`: where the solver is not fused, its solves and
    matrix-vector products as elementwise code (`lanes`; MJX-JAX, Newton, pyramidal cones); None:
    as for one robot, off (`rollout.resolved` decides None for a whole program)."""
    if line_search is not None and line_search not in LINE_SEARCHES:
        raise ValueError(f"line_search must be one of {LINE_SEARCHES} or None, got {line_search!r}")
    if straight is None:
        straight = jax.default_backend() == "gpu"
    line_search = line_search_for(m, line_search)
    exact = line_search == "exact"
    why = _why_not_exact(m) if exact else None
    if why:
        raise ValueError(f"line_search='exact' cannot be used here: {why}")
    fused = fused_newton_for(m, fused)
    why = _why_not_fused(m) if fused else None
    if why:
        raise ValueError(f"fused_newton={fused!r} cannot be used here: {why}")
    sums = static_sums_for(m, sums)
    lanes_on = lanes_for(m, lanes_on, fused)
    why = _why_not_lanes(m) if lanes_on else None
    if why:
        raise ValueError(f"lanes=True cannot be used here: {why}")
    if not (INSTALLED and m.impl == mjx.Impl.JAX):
        with static_sums.static_sums(sums):   # MJX-Warp (never on), or an unpatched solver
            return mjx.step(m, d)
    iterations = m.opt.iterations
    mode = None if not fused else "solver" if exact and fused is True else "gradient"
    with (exact_line_search(exact), fused_newton(mode), static_sums.static_sums(sums),
          _state.set(lanes=lanes_on)):
        if isinstance(iterations, int) and iterations >= 2:
            with fixed_trips(iterations, straight):
                return mjx.step(m, d)
        return mjx.step(m, d)   # a solver without the loop (1 iteration)
