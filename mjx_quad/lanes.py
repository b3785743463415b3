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
import mujoco
import numpy as np

from mjx_quad import line_search, xla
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
    """The lower Cholesky factor of the SPD matrix `a` (an array or rows of scalars; its lower
    triangle read, MJX's `cho_factor` reads the upper: the same for the symmetric matrices given
    here), as a list of rows of scalars, unrolled."""
    n = len(a)
    low = [[None] * n for _ in range(n)]
    for j in range(n):
        s = a[j][j]
        for k in range(j):
            s = s - low[j][k] * low[j][k]
        d = jnp.sqrt(s)
        low[j][j] = d
        inv = 1.0 / d
        for i in range(j + 1, n):
            s = a[i][j]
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


HESSIAN_ENV = "MJX_QUAD_LANES_HESSIAN"   # a benchmark knob (read at trace time): groups, rows, mjx


def row_dofs(m):
    """Each constraint row's dofs, in MJX-JAX's row order: the only columns of the row's J that
    MJX can make nonzero (a limit row its joint's dof; a contact row the dofs of the chains from
    its two bodies to the world, which `support.jac` masks). None where the model has rows this
    does not map (equality, tendon or ball-joint limits, elliptic cones, culled contacts). The
    contacts come from MJX's own grouping, each pair repeated by its collision function's contact
    count, so `rough_contact`'s functions, while installed, are counted as they run."""
    from mjx_quad.contact_jacobian import chain, slots
    jt, limited = np.asarray(m.jnt_type), np.asarray(m.jnt_limited).astype(bool)
    if (m.neq or m.ntendon or m.opt.cone != mjx.ConeType.PYRAMIDAL
            or m.opt.disableflags & mjx.DisableBit.CONSTRAINT
            or np.any(limited & (jt == int(mujoco.mjtJoint.mjJNT_BALL)))):
        return None
    contacts = slots(m)
    if contacts is None or any(dim not in (1, 3, 4, 6) for dim, _, _ in contacts):
        return None
    geom_body = np.asarray(m.geom_bodyid)
    slide_hinge = np.isin(jt, (int(mujoco.mjtJoint.mjJNT_SLIDE), int(mujoco.mjtJoint.mjJNT_HINGE)))
    rows = [(int(m.jnt_dofadr[j]),) for j in np.nonzero(limited & slide_hinge)[0]]
    for dim, g1, g2 in contacts:   # make_constraint's order: frictionless, then pyramids by condim
        on = chain(m, geom_body[g1]) | chain(m, geom_body[g2])
        dofs = tuple(int(i) for i in np.nonzero(on)[0])
        rows += [dofs] * max(1, 2 * (dim - 1))
    return rows


def hessian(mass, jac, weight, rows, grouped=False):
    """mass + jac' diag(weight) jac as rows of scalars, each entry summed over only the
    constraint rows that touch both its dofs (`rows`, from `row_dofs`): on this body 2,156
    products a robot instead of the dense product's 14,896. `grouped`: the rows that share their
    dofs (a contact's pyramid, a pair's contacts: 13 groups of 76 rows here) as one small
    multiply-and-sum each, then 173 scalar additions instead of 2,156 (a smaller program)."""
    n = mass.shape[0]
    h = [[mass[a, c] for c in range(n)] for a in range(n)]
    groups = {}
    for r, dofs in enumerate(rows):
        groups.setdefault(dofs, []).append(r)
    for dofs, members in groups.items():
        if not dofs:                     # a contact of bodies without joints: no entry
            continue
        if grouped and len(members) > 1:
            jg = _take(_take(jac, members, 0), dofs, 1)
            block = jnp.sum((_take(weight, members, 0)[:, None] * jg)[:, :, None]
                            * jg[:, None, :], axis=0)
            for i, a in enumerate(dofs):
                for j in range(i, len(dofs)):
                    h[a][dofs[j]] = h[a][dofs[j]] + block[i, j]
            continue
        for r in members:
            wj = {a: weight[r] * jac[r, a] for a in dofs}
            for i, a in enumerate(dofs):
                for c in dofs[i:]:
                    h[a][c] = h[a][c] + wj[a] * jac[r, c]
    for a in range(n):
        for c in range(a):
            h[a][c] = h[c][a]
    return h


def _take(x, index, axis):
    """x at the static indices `index` along `axis`: a slice where they run in a row."""
    index = list(index)
    if index == list(range(index[0], index[0] + len(index))):
        return jnp.moveaxis(jnp.moveaxis(x, axis, 0)[index[0]:index[0] + len(index)], 0, axis)
    return jnp.take(x, np.asarray(index), axis=axis)


def _mapped_rows(m, d):
    """`row_dofs` where it maps `d`'s rows, else None (MJX's product then)."""
    rows = row_dofs(m)
    return rows if rows is not None and len(rows) == d._impl.efc_J.shape[0] else None


def hessian_setting() -> str:
    """`HESSIAN_ENV`'s value: groups (the default: 1.23x a rollout at 16,384 robots on an H200,
    session 37), rows (the same sums one row at a time; no faster there, 3x the compile) or mjx
    (MJX's dense product)."""
    return xla.knob(HESSIAN_ENV, ("mjx", "rows", "groups"), "groups")


def update_gradient(m, d, ctx):
    """Drop-in for `mujoco.mjx._src.solver._update_gradient` (`supports`): the Hessian over the
    rows that touch each entry (`hessian`; MJX's dense product with `HESSIAN_ENV=mjx` or where
    `row_dofs` has no map), its solve unrolled."""
    from mujoco.mjx._src import support
    impl = d._impl
    grad = ctx.Ma - d.qfrc_smooth - ctx.qfrc_constraint
    how = hessian_setting()
    rows = None if how == "mjx" else _mapped_rows(m, d)
    if rows is not None:
        h = hessian(support.full_m(m, d), impl.efc_J, impl.efc_D * ctx.active, rows,
                    grouped=how == "groups")
        return ctx.replace(grad=grad, Mgrad=substitute(cholesky(h), grad))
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
