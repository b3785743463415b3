"""The Newton solver's small dense solves as straight elementwise code (`Config.lanes`).

MJX-JAX's solver, vmapped over many robots, runs each robot's 14 x 14 solves as batched library
calls: a batched Cholesky factorisation and two batched triangular solves per gradient update (5
a step), the same for the smooth stage's mass matrix, and batched matrix-vector products J v and
J' f in the line search and the constraint update. At 16,384 robots on an H100 each Cholesky call
took 88 us (RESULTS.md session 34). Here the same arithmetic is written per robot as elementwise
operations, so that XLA fuses each into a kernel or two with one robot's algebra a thread (a
robot per lane): the factorisation and its substitutions unrolled over the dofs, the products as
multiply-and-sums. The Hessian's own product stays MJX's: as a multiply-and-sum it was 3x slower
(session 34).

Float32 throughout: a step agrees with MJX's to rounding. No atomics, so runs repeat. For wide
programs on a GPU, where `fused_newton` (one Triton program a robot) stops paying: 1.18x a
rollout at 16,384 robots, 1.10x at 4,096 (H100); the unrolled code compiles about 28 s longer.
"""

from __future__ import annotations

import jax.numpy as jnp

from mjx_quad import line_search
from mjx_quad.mjx_import import mjx


def supports(m) -> str | None:
    """None if the lanes solves apply to the MJX-JAX model `m`, else why not: the Newton solver,
    and `update_constraint`'s model, the exact line search's (pyramidal cones, no friction
    loss)."""
    if m.opt.solver != mjx.SolverType.NEWTON:
        return "it needs the Newton solver"
    why = line_search.supports(m)
    if why:
        return why
    if m.nv > 64:
        return f"it unrolls the dofs' algebra, at most 64 (the model has {m.nv})"
    return None


def cholesky(a):
    """The lower Cholesky factor of the SPD matrix `a` (its lower triangle read, MJX's
    `cho_factor` reads the upper: the same for the symmetric matrices given here), as a list of
    rows of scalars, unrolled."""
    n = a.shape[0]
    low = [[None] * n for _ in range(n)]
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s = s - low[j][k] * low[j][k]
        d = jnp.sqrt(s)
        low[j][j] = d
        inv = 1.0 / d
        for i in range(j + 1, n):
            s = a[i, j]
            for k in range(j):
                s = s - low[i][k] * low[j][k]
            low[i][j] = s * inv
    return low


def substitute(low, g):
    """x with L L' x = g, for the factor `low` (rows of scalars) of `cholesky`."""
    n = len(low)
    z = [None] * n
    for i in range(n):
        s = g[i]
        for k in range(i):
            s = s - low[i][k] * z[k]
        z[i] = s / low[i][i]
    x = [None] * n
    for i in reversed(range(n)):
        s = z[i]
        for k in range(i + 1, n):
            s = s - low[k][i] * x[k]
        x[i] = s / low[i][i]
    return jnp.stack(x)


def cho_solve(a, g):
    """a^-1 g for an SPD matrix `a` and a vector `g`, unrolled."""
    return substitute(cholesky(a), g)


def factor(a):
    """MJX's dense `qLD` for `a`: the upper factor U with U' U = a, as an array."""
    low = cholesky(a)
    n = len(low)
    zero = jnp.zeros_like(low[0][0])
    return jnp.stack([jnp.stack([low[j][i] if j >= i else zero for j in range(n)])
                      for i in range(n)])


def solve_factored(upper, x):
    """a^-1 x from MJX's dense `qLD` (U' U = a); `x`: (nv,) or (nv, k)."""
    n = upper.shape[0]
    low = [[upper[j, i] if j <= i else None for j in range(n)] for i in range(n)]
    if x.ndim == 2:
        return jnp.stack([substitute(low, x[:, c]) for c in range(x.shape[1])], axis=1)
    return substitute(low, x)


def update_gradient(m, d, ctx):
    """Drop-in for `mujoco.mjx._src.solver._update_gradient` (`supports`): MJX's Hessian, its
    solve unrolled."""
    from mujoco.mjx._src import support
    impl = d._impl
    grad = ctx.Ma - d.qfrc_smooth - ctx.qfrc_constraint
    h = support.full_m(m, d) + (impl.efc_J.T * (impl.efc_D * ctx.active)) @ impl.efc_J
    return ctx.replace(grad=grad, Mgrad=cho_solve(0.5 * (h + h.T), grad))


def mul_j(jac, v):
    """jac v, as a multiply-and-sum over the dofs."""
    return jnp.sum(jac * v[None, :], axis=1)


def mul_jt(jac, f):
    """jac' f, as a multiply-and-sum over the rows."""
    return jnp.sum(jac * f[:, None], axis=0)


def update_constraint(m, d, ctx):
    """Drop-in for `mujoco.mjx._src.solver._update_constraint` (`supports`), J' f as a
    multiply-and-sum."""
    impl = d._impl
    always = jnp.arange(ctx.Jaref.shape[0]) < impl.ne + impl.nf
    active = (ctx.Jaref < 0) | always
    efc_force = impl.efc_D * -ctx.Jaref * active
    cost = 0.5 * jnp.sum(impl.efc_D * ctx.Jaref * ctx.Jaref * active)
    gauss = 0.5 * jnp.dot(ctx.Ma - d.qfrc_smooth, ctx.qacc - d.qacc_smooth)
    return ctx.replace(qfrc_constraint=mul_jt(impl.efc_J, efc_force), gauss=gauss,
                       cost=cost + gauss, prev_cost=ctx.cost, efc_force=efc_force,
                       active=active, dm=0.0, u=0.0, h=0.0)
