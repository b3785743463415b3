"""The Newton solver's small dense algebra as straight elementwise code (`Config.lanes`).

MJX-JAX's solver, vmapped over many robots, runs each robot's 14 x 14 algebra as batched library
calls: a batched GEMM for the Hessian H = M + J' diag(D active) J (76 constraint rows), a batched
Cholesky factorisation and two batched triangular solves, per gradient update (5 a step), and the
same for the smooth stage's mass matrix. At 16,384 robots on an H100 the Hessian's GEMM alone is
about 120 us a call (RESULTS.md session 26), far from what its 70 MB of Jacobians take to read.
Here the same arithmetic is written per robot as elementwise operations and sums over a
non-minor axis, so that XLA emits a few fused kernels with one robot's algebra a thread (a
robot per lane): the Hessian as a multiply-and-sum over the rows, the Cholesky factorisation and
its substitutions unrolled over the dofs.

Float32 throughout (the GEMM's sums in another order, and at full precision): a step agrees with
MJX's to rounding. No atomics, so runs repeat. Meant for wide programs on a GPU, where
`fused_newton` (one Triton program a robot) stops paying; on a CPU it is slower to compile.

`MJX_QUAD_LANES` (read when a step is traced) is a benchmark knob naming the parts to take, a
comma-separated subset of `cholesky` (the gradient update's factorisation and solve unrolled),
`hessian` (its product without MJX's transposed copy), `mass` (the mass matrix's factorisation
and solve unrolled) and `matvec` (the products J v and J' f of the line search and the
constraint update as multiply-and-sums); unset or empty: none.
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp

PARTS = ("cholesky", "hessian", "mass", "matvec")
ENV = "MJX_QUAD_LANES"


def parts() -> frozenset[str]:
    """The parts `ENV` names (read at trace time)."""
    raw = [p.strip() for p in os.environ.get(ENV, "").split(",") if p.strip()]
    bad = [p for p in raw if p not in PARTS]
    if bad:
        raise ValueError(f"{ENV}={os.environ[ENV]!r}: unknown part(s) {bad}; use {', '.join(PARTS)}")
    return frozenset(raw)


def hessian(mass, jac, weight):
    """mass + jac' diag(weight) jac, one product of the weighted rows with the rows (MJX's
    transposes the weighted copy first)."""
    return mass + jax.lax.dot_general(jac * weight[:, None], jac, (((0,), (0,)), ((), ())))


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


def update_gradient(m, d, ctx, parts):
    """Drop-in for `mujoco.mjx._src.solver._update_gradient` (Newton, pyramidal cones), with
    the `parts` "hessian" and "cholesky" taken as asked."""
    from mujoco.mjx._src import support
    impl = d._impl
    grad = ctx.Ma - d.qfrc_smooth - ctx.qfrc_constraint
    mass, jac, weight = support.full_m(m, d), impl.efc_J, impl.efc_D * ctx.active
    h = hessian(mass, jac, weight) if "hessian" in parts else mass + (jac.T * weight) @ jac
    h = 0.5 * (h + h.T)
    if "cholesky" in parts:
        return ctx.replace(grad=grad, Mgrad=cho_solve(h, grad))
    return ctx.replace(grad=grad, Mgrad=jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(h),
                                                                  grad))


def mul_j(jac, v):
    """jac v, as a multiply-and-sum over the dofs."""
    return jnp.sum(jac * v[None, :], axis=1)


def mul_jt(jac, f):
    """jac' f, as a multiply-and-sum over the rows."""
    return jnp.sum(jac * f[:, None], axis=0)


def update_constraint(m, d, ctx):
    """Drop-in for `mujoco.mjx._src.solver._update_constraint` (pyramidal cones, no friction
    loss: `line_search.supports`)."""
    impl = d._impl
    always = jnp.arange(ctx.Jaref.shape[0]) < impl.ne + impl.nf
    active = (ctx.Jaref < 0) | always
    efc_force = impl.efc_D * -ctx.Jaref * active
    cost = 0.5 * jnp.sum(impl.efc_D * ctx.Jaref * ctx.Jaref * active)
    gauss = 0.5 * jnp.dot(ctx.Ma - d.qfrc_smooth, ctx.qacc - d.qacc_smooth)
    return ctx.replace(qfrc_constraint=mul_jt(impl.efc_J, efc_force), gauss=gauss,
                       cost=cost + gauss, prev_cost=ctx.cost, efc_force=efc_force,
                       active=active, dm=0.0, u=0.0, h=0.0)
