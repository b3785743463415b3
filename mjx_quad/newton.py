"""MJX-JAX's Newton constraint solver as one GPU kernel a robot (`Config.fused_newton`).

At batch 30 a GPU step costs its kernel count times the ~2.3 us a tiny kernel takes. MJX's solver
is about 100 of a step's 241 kernels: per gradient update (one at its start and one an
iteration) a GEMM for H = M + J' diag(D active) J, a symmetrising fusion, a library Cholesky
factorisation and two library triangular solves; per iteration the line search and the
constraint update. Here, in Pallas kernels with one Triton program a robot, this body's 14 dofs
and 76 constraint rows (padded to powers of two, 16 and 128) stay in registers:

- `solve_constraints` replaces `solver.solve` (with the exact line search, `line_search`): the
  warm start's choice, the 4 iterations, each applied only where MJX's loop would apply it, and
  all solves in one kernel. 148 kernels a step, 1.41x at batch 30 on an H100; but 0.52x at
  16,384, where one long program a robot leaves the card's SMs short of room, so `None` fuses
  only small programs (`solver_loop.FUSED_MAX_ROBOTS`).
- `update_gradient` replaces `solver._update_gradient` alone (for MJX's zoom search, or
  `fused_newton="gradient"`): 199 kernels a step, 1.23x at batch 30.
- `solve_mass` replaces the smooth stage's dense `factor_m` + `solve_m` (a library Cholesky and
  two triangular solves, about 12 kernels) in either mode: one kernel. 1.08x a step at batch 30
  (0.438 -> 0.406 ms, H200, RESULTS.md session 13).

The same arithmetic as MJX's in float32 (the Cholesky is right-looking over the lower triangle,
MJX's reads the upper), so a step agrees with MJX's to rounding (about 1e-5 of the largest
acceleration), and a kernel's sums run in a fixed order with no atomics, so runs repeat. On a GPU
the kernels compile through Triton; anywhere else `pallas_call` runs in interpret mode (the same
kernel as plain JAX operations: for tests, slow).

Two environment variables, read when a program is traced, are benchmark knobs, not settings:
`MJX_QUAD_NEWTON_WARPS` (the warps of a kernel's program; 4, the fastest measured) and
`MJX_QUAD_NEWTON_SEARCH_BLOCK` (the line search's kinks bracketed at a time, for a program of
fewer warps; benchmarks/kernel_parts.py, RESULTS.md session 28).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco

from mjx_quad import xla
from mjx_quad.mjx_import import mjx

_MIN_BLOCK = 16   # Triton's dot wants each dimension at least 16
_MINVAL = mujoco.mjMINVAL
_MAX_ROWS = 256   # padded constraint rows `solve_constraints` takes (`fits`)
WARPS_ENV = "MJX_QUAD_NEWTON_WARPS"   # a benchmark knob: warps of each kernel's program
_WARPS = 4
BLOCK_ENV = "MJX_QUAD_NEWTON_SEARCH_BLOCK"   # a benchmark knob: the line search's kinks a block


def warps() -> int:
    """Warps a kernel's Triton program runs on (`WARPS_ENV`; default 4)."""
    return int(xla.knob(WARPS_ENV, ("1", "2", "4", "8", "16"), str(_WARPS)))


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


def search_block() -> int | None:
    """Kinks the fused solver's line search brackets at a time (`BLOCK_ENV`; default, or 0, all
    of them at once)."""
    return int(xla.knob(BLOCK_ENV, ("0", "16", "32", "64"))) or None


def _iota(rows: int):
    return jax.lax.broadcasted_iota(jnp.int32, (rows,), 0)


def _pick(v, k):
    """v[k] of a register vector (Triton has no dynamic indexing of a value)."""
    return jnp.sum(jnp.where(_iota(v.shape[0]) == k, v, 0.0))


def _hessian(mass, jac, weight):
    jw = jac * weight[:, None]
    return mass + jax.lax.dot_general(jw, jac, (((0,), (0,)), ((), ())),
                                      precision=jax.lax.Precision.HIGHEST)


def _column(a, k):
    """a[:, k] of a register matrix."""
    col = jax.lax.broadcasted_iota(jnp.int32, a.shape, 1)
    return jnp.sum(jnp.where(col == k, a, 0.0), axis=1)


def _cho_solve(a, g, n: int):
    """x with a x = g for an SPD register matrix `a` whose first `n` rows are the dofs:
    a right-looking Cholesky a = L L' over its lower triangle with L z = g solved alongside,
    then L' x = z. Loops over the dofs, not unrolled, so that Triton compiles each body once."""
    rows = a.shape[0]
    col = jax.lax.broadcasted_iota(jnp.int32, (rows, rows), 1)
    idx = _iota(rows)

    def factor(k, carry):
        a, low, diag, y, z = carry
        ck = _column(a, k)
        dk = jnp.sqrt(_pick(ck, k))
        lk = jnp.where(idx >= k, ck / dk, 0.0)
        zk = _pick(y, k) / dk
        return (a - lk[:, None] * lk[None, :], jnp.where(col == k, lk[:, None], low),
                jnp.where(idx == k, dk, diag), y - lk * zk, jnp.where(idx == k, zk, z))

    zero = jnp.zeros((rows,), jnp.float32)
    _, low, diag, _, z = jax.lax.fori_loop(0, n, factor,
                                           (a, jnp.zeros_like(a), zero + 1.0, g, zero))

    def backward(j, x):
        k = n - 1 - j
        xk = (_pick(z, k) - jnp.sum(_column(low, k) * x)) / _pick(diag, k)
        return jnp.where(idx == k, xk, x)

    return jax.lax.fori_loop(0, n, backward, zero)


def _solve_kernel(n, m_ref, j_ref, w_ref, g_ref, x_ref):
    x_ref[...] = _cho_solve(_hessian(m_ref[...], j_ref[...], w_ref[...]), g_ref[...], n)


def _call(kernel, out_shape, *args):
    """`kernel` as one Triton program a robot on a GPU (Pallas' interpret mode elsewhere)."""
    from jax.experimental import pallas as pl
    from jax.experimental.pallas import triton as pltriton
    gpu = jax.default_backend() == "gpu"
    return pl.pallas_call(kernel, out_shape=out_shape, interpret=not gpu,
                          compiler_params=pltriton.CompilerParams(num_warps=warps()))(*args)


def _vec(v, size: int):
    """`v` in float32, zero-padded to `size`."""
    return jnp.pad(v.astype(jnp.float32), (0, size - v.shape[0]))


def _padded_mass(mass):
    """`mass` in float32 padded to a power of two (the padded dofs: identity rows, so with a zero
    right-hand side they stay 0), and the padded dof count."""
    n = mass.shape[0]
    nn = _pow2(n)
    pad = (jnp.arange(nn) >= n).astype(jnp.float32)
    return jnp.pad(mass.astype(jnp.float32), ((0, nn - n), (0, nn - n))) + jnp.diag(pad), nn


def _padded_system(mass, jac):
    """(mass, jac) in float32 padded to powers of two (`_padded_mass`; zero Jacobian columns for
    the padded dofs), and the padded dof and row counts."""
    mp, nn = _padded_mass(mass)
    r, n = jac.shape
    rr = _pow2(r)
    jp = jnp.pad(jac.astype(jnp.float32), ((0, rr - r), (0, nn - n)))
    return mp, jp, nn, rr


def _mass_kernel(n, m_ref, g_ref, x_ref):
    x_ref[...] = _cho_solve(m_ref[...], g_ref[...], n)


def solve_mass(mass, x):
    """mass^-1 x for one robot's dense mass matrix, factorised as it solves: a drop-in for MJX's
    `factor_m` then `solve_m` (dense), one kernel instead of about 12. `x`: (nv,) or (nv, k)."""
    if x.ndim == 2:
        return jax.vmap(lambda col: solve_mass(mass, col), in_axes=1, out_axes=1)(x)
    n = mass.shape[0]
    mp, nn = _padded_mass(mass)
    out = _call(functools.partial(_mass_kernel, n), jax.ShapeDtypeStruct((nn,), jnp.float32), mp,
                _vec(x, nn))
    return out[:n].astype(x.dtype)


def solve(mass, jac, weight, grad):
    """x with (mass + jac' diag(weight) jac) x = grad, for one robot (vmap it for a batch)."""
    n = mass.shape[0]
    mp, jp, nn, rr = _padded_system(mass, jac)
    x = _call(functools.partial(_solve_kernel, n), jax.ShapeDtypeStruct((nn,), jnp.float32), mp,
              jp, _vec(weight, rr), _vec(grad, nn))
    return x[:n].astype(grad.dtype)


def update_gradient(m, d, ctx):
    """Drop-in for `mujoco.mjx._src.solver._update_gradient` (Newton, pyramidal cones)."""
    from mujoco.mjx._src import support
    impl = d._impl
    grad = ctx.Ma - d.qfrc_smooth - ctx.qfrc_constraint
    mgrad = solve(support.full_m(m, d), impl.efc_J, impl.efc_D * ctx.active, grad)
    return ctx.replace(grad=grad, Mgrad=mgrad)


def _solver_kernel(n, always_rows, iterations, warm, m_ref, j_ref, d_ref, aref_ref, fs_ref,
                   as_ref, aw_ref, p_ref, qacc_ref, force_ref, qfrc_ref):
    """MJX-JAX's `solver.solve` (Newton, pyramidal cones, no friction loss, the exact line
    search) for one robot, every trip in registers."""
    from mjx_quad.line_search import minimise
    block = search_block()
    mass, jac, efc_d, aref = m_ref[...], j_ref[...], d_ref[...], aref_ref[...]
    qfrc_smooth, qacc_smooth = fs_ref[...], as_ref[...]
    rows, dofs = jac.shape
    tol = _pick(p_ref[...], 0)
    always = _iota(rows) < always_rows
    r2 = jax.lax.broadcasted_iota(jnp.int32, (dofs, dofs), 0)
    c2 = jax.lax.broadcasted_iota(jnp.int32, (dofs, dofs), 1)
    trace = jnp.maximum(_MINVAL, jnp.sum(jnp.where((r2 == c2) & (r2 < n), mass, 0.0)))
    mul_m = lambda v: jnp.sum(mass * v[None, :], axis=1)
    mul_j = lambda v: jnp.sum(jac * v[None, :], axis=1)

    def constraint(qacc, ma, jaref):
        active = (jaref < 0) | always
        force = jnp.where(active, -efc_d * jaref, 0.0)
        cost = 0.5 * jnp.sum(jnp.where(active, efc_d * jaref * jaref, 0.0))
        gauss = 0.5 * jnp.sum((ma - qfrc_smooth) * (qacc - qacc_smooth))
        qfrc = jnp.sum(jac * force[:, None], axis=0)
        return active, force, qfrc, cost + gauss

    def gradient(ma, qfrc, active):
        grad = ma - qfrc_smooth - qfrc
        h = _hessian(mass, jac, jnp.where(active, efc_d, 0.0))
        return grad, _cho_solve(h, grad, n)

    qacc = qacc_smooth
    if warm:
        qacc_warm = aw_ref[...]
        cost_of = lambda q: constraint(q, mul_m(q), mul_j(q) - aref)[3]
        qacc = jnp.where(cost_of(qacc_warm) < cost_of(qacc_smooth), qacc_warm, qacc_smooth)
    ma, jaref = mul_m(qacc), mul_j(qacc) - aref
    active, force, qfrc, cost = constraint(qacc, ma, jaref)
    grad, mgrad = gradient(ma, qfrc, active)

    def iteration(_, carry):
        prev_cost, qacc, ma, jaref, force, qfrc, cost, grad, search = carry
        # MJX's loop condition; once false it stays false, so the trip count needs no check
        go = ~(((prev_cost - cost) / trace < tol)
               | (jnp.sqrt(jnp.sum(grad * grad)) / trace < tol)) if iterations > 1 else True
        mv, jv = mul_m(search), mul_j(search)
        alpha = minimise(jaref, jv, efc_d, always,
                         jnp.sum(search * ma) - jnp.sum(search * qfrc_smooth),
                         0.5 * jnp.sum(search * mv), block)
        q2, ma2, jaref2 = qacc + alpha * search, ma + alpha * mv, jaref + alpha * jv
        active2, force2, qfrc2, cost2 = constraint(q2, ma2, jaref2)
        grad2, mgrad2 = gradient(ma2, qfrc2, active2)
        new = (cost, q2, ma2, jaref2, force2, qfrc2, cost2, grad2, -mgrad2)
        return tuple(jnp.where(go, a, b) for a, b in zip(new, carry))

    carry = (jnp.float32(jnp.inf), qacc, ma, jaref, force, qfrc, cost, grad, -mgrad)
    _, qacc, _, _, force, qfrc, _, _, _ = jax.lax.fori_loop(0, iterations, iteration, carry)
    qacc_ref[...] = qacc
    force_ref[...] = force
    qfrc_ref[...] = qfrc


def fits(d) -> bool:
    """Whether `solve_constraints` holds `d`'s constraint rows: its line search takes a rows x
    rows matrix in registers (this body: 76 rows, padded to 128)."""
    return _pow2(d._impl.efc_J.shape[0]) <= _MAX_ROWS


def solve_constraints(m, d):
    """Drop-in for `mujoco.mjx._src.solver.solve` (Newton, pyramidal cones, no friction loss,
    the exact line search; `fits(d)`): the whole solver as one kernel a robot."""
    from mujoco.mjx._src.types import DisableBit
    impl = d._impl
    n, r = m.nv, impl.efc_J.shape[0]
    f32 = jnp.float32
    mass, jac, nn, rr = _padded_system(impl.M, impl.efc_J)
    params = _vec(jnp.reshape(jnp.asarray(m.opt.tolerance, f32), (1,)), _MIN_BLOCK)
    warm = not (int(m.opt.disableflags) & int(DisableBit.WARMSTART))
    kernel = functools.partial(_solver_kernel, n, int(impl.ne + impl.nf), int(m.opt.iterations),
                               warm)
    shapes = (jax.ShapeDtypeStruct((nn,), f32), jax.ShapeDtypeStruct((rr,), f32),
              jax.ShapeDtypeStruct((nn,), f32))
    qacc, force, qfrc = _call(kernel, shapes, mass, jac, _vec(impl.efc_D, rr),
                              _vec(impl.efc_aref, rr), _vec(d.qfrc_smooth, nn),
                              _vec(d.qacc_smooth, nn), _vec(d.qacc_warmstart, nn), params)
    dt = d.qacc.dtype
    return d.tree_replace({"qfrc_constraint": qfrc[:n].astype(dt), "qacc": qacc[:n].astype(dt),
                           "_impl.efc_force": force[:r].astype(dt)})
