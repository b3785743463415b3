"""The Newton solver's linear solve as one GPU kernel (`Config.fused_newton`).

Each of the solver's gradient updates (one at its start and one an iteration) builds the Hessian
H = M + J' diag(D active) J, factorises it (Cholesky) and solves H x = grad. MJX-JAX writes this
as a matrix product, a symmetrising fusion and a library Cholesky factorisation and two
triangular solves: on a GPU a dozen small kernels per update, at batch 30 each as dear as its
launch. Here the whole update is one Pallas kernel, one program per robot: this body's 14 dofs
and 76 constraint rows fit in registers (padded to powers of two, 16 and 128), and the
factorisation and both substitutions are unrolled over the dofs. Same arithmetic as MJX's in
float32 (a right-looking Cholesky on the lower triangle, MJX's reads the upper), so the results
agree to rounding, and a kernel's sums run in a fixed order, so it repeats exactly.

On a GPU it compiles through Triton; anywhere else `pallas_call` runs in interpret mode (the
same kernel as plain JAX operations: for tests, slow).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from mujoco import mjx

_MIN_BLOCK = 16   # Triton's dot wants each dimension at least 16


def _pow2(n: int) -> int:
    return max(_MIN_BLOCK, 1 << (n - 1).bit_length())


def supports(m) -> str | None:
    """None if the fused solve applies to the MJX-JAX model `m`, else why not."""
    if m.opt.solver != mjx.SolverType.NEWTON:
        return "it needs the Newton solver"
    if m.opt.cone != mjx.ConeType.PYRAMIDAL:
        return "it needs pyramidal friction cones (the model has elliptic ones)"
    if m.nv > 64:
        return f"it holds the dofs in registers, at most 64 (the model has {m.nv})"
    return None


def _kernel(n, m_ref, j_ref, w_ref, g_ref, x_ref):
    rows = m_ref.shape[0]
    jw = j_ref[...] * w_ref[...][:, None]
    a = m_ref[...] + jax.lax.dot_general(jw, j_ref[...], (((0,), (0,)), ((), ())),
                                         precision=jax.lax.Precision.HIGHEST)
    col = jax.lax.broadcasted_iota(jnp.int32, (rows, rows), 1)
    idx = jax.lax.broadcasted_iota(jnp.int32, (rows,), 0)
    pick = lambda v, k: jnp.sum(jnp.where(idx == k, v, 0.0))
    lcols, diag = [], []                   # H = L L': L's columns and diagonal
    for k in range(n):
        ck = jnp.sum(jnp.where(col == k, a, 0.0), axis=1)
        dk = jnp.sqrt(pick(ck, k))
        lk = jnp.where(idx >= k, ck / dk, 0.0)
        a = a - lk[:, None] * lk[None, :]
        lcols.append(lk)
        diag.append(dk)
    y, z = g_ref[...], jnp.zeros((rows,), jnp.float32)
    for k in range(n):                     # L z = grad
        zk = pick(y, k) / diag[k]
        z = jnp.where(idx == k, zk, z)
        y = y - lcols[k] * zk
    x = jnp.zeros((rows,), jnp.float32)
    for k in reversed(range(n)):           # L' x = z
        xk = (pick(z, k) - jnp.sum(lcols[k] * x)) / diag[k]
        x = jnp.where(idx == k, xk, x)
    x_ref[...] = x


def _call(kernel, out_shape, *args, warps: int = 4):
    """`kernel` as one Triton program a robot on a GPU (Pallas' interpret mode elsewhere)."""
    from jax.experimental import pallas as pl
    from jax.experimental.pallas import triton as pltriton
    gpu = jax.default_backend() == "gpu"
    return pl.pallas_call(kernel, out_shape=out_shape, interpret=not gpu,
                          compiler_params=pltriton.CompilerParams(num_warps=warps))(*args)


def solve(mass, jac, weight, grad):
    """x with (mass + jac' diag(weight) jac) x = grad, for one robot (vmap it for a batch)."""
    n, r = mass.shape[0], jac.shape[0]
    nn, rr = _pow2(n), _pow2(r)
    f32 = jnp.float32
    pad = (jnp.arange(nn) >= n).astype(f32)   # the padded dofs: identity rows, zero gradient
    mp = jnp.pad(mass.astype(f32), ((0, nn - n), (0, nn - n))) + jnp.diag(pad)
    jp = jnp.pad(jac.astype(f32), ((0, rr - r), (0, nn - n)))
    wp = jnp.pad(weight.astype(f32), (0, rr - r))
    gp = jnp.pad(grad.astype(f32), (0, nn - n))
    x = _call(functools.partial(_kernel, n), jax.ShapeDtypeStruct((nn,), f32), mp, jp, wp, gp)
    return x[:n].astype(grad.dtype)


def update_gradient(m, d, ctx):
    """Drop-in for `mujoco.mjx._src.solver._update_gradient` (Newton, pyramidal cones)."""
    from mujoco.mjx._src import support
    impl = d._impl
    grad = ctx.Ma - d.qfrc_smooth - ctx.qfrc_constraint
    mgrad = solve(support.full_m(m, d), impl.efc_J, impl.efc_D * ctx.active, grad)
    return ctx.replace(grad=grad, Mgrad=mgrad)
