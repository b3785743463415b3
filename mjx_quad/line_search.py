"""An exact line search for MJX-JAX's constraint solver (`Config.line_search="exact"`).

Along a search direction s, the solver's cost is convex and piecewise quadratic in the step
alpha: the Gauss term plus, for each constraint row i that is active (its Jaref_i + alpha Jv_i
< 0, or always, for equality rows), 0.5 D_i (Jaref_i + alpha Jv_i)^2. Its derivative is
continuous, piecewise linear and non-decreasing, with kinks only where a row's activity flips, at
alpha = -Jaref_i / Jv_i. So the minimum is found without iterating: the
derivative at every kink (one rows x rows reduction) brackets the minimum between two adjacent
kinks, where the active set is fixed and the minimum is one division. On a GPU the kinks are
sorted and scanned instead (`minimise_sorted`, `search_setting`), the same minimum.

MJX's own line search (`zoom`, MuJoCo's) brackets and bisects towards the same minimum, up to
`ls_iterations` trips of three evaluations each stopped at `ls_tolerance`; on a GPU each trip is a
few kernels, and a step runs 4 solver iterations of up to 6 trips. This replaces them with a
handful of kernels: 241 instead of 361 a step, 1.35x at batch 30 on an H100, so it is the GPU's
default (`Config.line_search=None`; benchmarks/RESULTS.md, session 9). It is
the converged line search, so what it changes is only how far from the minimum a step stops:
pyramidal friction cones without friction loss only (this robot's model); anything else is
refused by `supports`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco

from mjx_quad import xla
from mjx_quad.mjx_import import mjx

_MINVAL = mujoco.mjMINVAL
SEARCH_ENV = "MJX_QUAD_EXACT_SEARCH"   # a benchmark knob read at trace time: pairs, sorted, ...
_SORTS = {"sorted": "terms", "argsort": "index", "signed": "signed"}   # its values' sorts


def supports(m) -> str | None:
    """None if `exact` applies to the MJX-JAX model `m`, else why not."""
    if m.opt.cone != mjx.ConeType.PYRAMIDAL:
        return "it needs pyramidal friction cones (the model has elliptic ones)"
    impl = m._impl
    if bool(impl.dof_hasfrictionloss.any()) or bool(impl.tendon_hasfrictionloss.any()):
        return "it does not handle friction loss (the model has some)"
    return None


def minimise(jaref, jv, efc_d, always, gauss_lin, gauss_quad, block: int | None = None,
             materialise: bool = False):
    """The step alpha that minimises gauss_lin alpha + gauss_quad alpha^2 + sum over active rows
    of 0.5 efc_d (jaref + alpha jv)^2, a row active where jaref + alpha jv < 0 or `always`.
    `block`: bracket the minimum `block` kinks at a time (a loop over blocks of the rows x rows
    reduction: less to hold at once, for a GPU kernel's registers); the same kinks and slopes.
    `materialise`: each row's kink and slope terms computed into arrays before the rows x kinks
    sum, which XLA would otherwise fuse into it and recompute, a division, once a pair (the same
    numbers to the bit; on a CPU 1.31x the search at 4,096 robots). Not inside a Pallas kernel."""
    lin = efc_d * jv * jaref               # each row's derivative: lin + 2 alpha quad
    quad = 0.5 * efc_d * jv * jv
    kinked = (jv != 0) & ~always
    kink = jnp.where(kinked, -jaref / jnp.where(kinked, jv, 1.0), 0.0)
    if materialise:   # computed once a row, not once a (row, kink) pair inside the fused sum
        lin, quad, kink = jax.lax.optimization_barrier((lin, quad, kink))

    def bracket(kink_b, kinked_b):
        # The derivative at each kink k of the block (rows i on the last axis); a row's own kink
        # adds ~0 there. The block's kinks below and above the minimum.
        x = jaref[None, :] + kink_b[:, None] * jv[None, :]
        on = (x < 0) | always[None, :]
        slope = (gauss_lin + 2 * kink_b * gauss_quad
                 + jnp.sum(jnp.where(on, lin[None, :] + 2 * kink_b[:, None] * quad[None, :], 0.0),
                           -1))
        return (jnp.max(jnp.where(kinked_b & (slope <= 0), kink_b, -jnp.inf)),
                jnp.min(jnp.where(kinked_b & (slope > 0), kink_b, jnp.inf)))

    rows = jaref.shape[0]
    if block is None or block >= rows:
        lo, hi = bracket(kink, kinked)
    else:
        # kinks [b * block, (b + 1) * block) picked by a masked sum: a kernel cannot index a value
        pick = (jax.lax.broadcasted_iota(jnp.int32, (block, rows), 1)
                - jax.lax.broadcasted_iota(jnp.int32, (block, rows), 0))
        kinked_f = kinked.astype(jnp.float32)

        def one(b, lohi):
            sel = pick == b * block
            kb = jnp.sum(jnp.where(sel, kink[None, :], 0.0), axis=1)
            on_b = jnp.sum(jnp.where(sel, kinked_f[None, :], 0.0), axis=1) > 0
            lo_b, hi_b = bracket(kb, on_b)
            return jnp.maximum(lohi[0], lo_b), jnp.minimum(lohi[1], hi_b)

        lo, hi = jax.lax.fori_loop(0, -(-rows // block), one,
                                   (jnp.float32(-jnp.inf), jnp.float32(jnp.inf)))
    return _between(lo, hi, jaref, jv, always, lin, quad, gauss_lin, gauss_quad)


def minimise_sorted(jaref, jv, efc_d, always, gauss_lin, gauss_quad, form: str = "terms"):
    """`minimise` by sorting the kinks instead of summing over every (row, kink) pair.

    A row with Jv > 0 is active below its kink, one with Jv < 0 above it; so with the kinks in
    order, the derivative at each is the always-active rows' terms plus a suffix sum over the
    first kind and a prefix sum over the second: a sort and four scans a robot, O(n log n)
    work instead of the pairs' O(n^2) (76 rows: 5,776 pairs). The same bracket and minimum up to
    the sums' rounding (a row at its own kink adds ~0 either way), so not to the bit.
    `form`: what the sort carries with the kinks: "terms" (the four terms, five arrays),
    "index" (their order alone, then a gather of the terms: two arrays) or "signed" (each row's
    two terms, the quadratic one signed by Jv, which needs D >= 0, as MJX's efc_D always is:
    three arrays; the same terms after the sort, so the same minimum as "terms" where no kinks
    tie). One robot's rows, as `minimise` (vmap for more)."""
    lin = efc_d * jv * jaref
    quad = 0.5 * efc_d * jv * jv
    raw = -jaref / jnp.where(jv != 0, jv, 1.0)
    kinked = (jv != 0) & ~always & ~jnp.isnan(raw)      # a NaN row is never active (as pairs)
    kink = jnp.where(kinked, raw, jnp.inf)
    up, down = kinked & (jv > 0), kinked & (jv < 0)
    zero = jnp.zeros_like(lin)
    terms = (jnp.where(up, lin, zero), jnp.where(up, quad, zero),
             jnp.where(down, lin, zero), jnp.where(down, quad, zero))
    if form == "index":
        index = jax.lax.broadcasted_iota(jnp.int32, kink.shape, kink.ndim - 1)
        k, order = jax.lax.sort((kink, index), dimension=-1, num_keys=1)
        ul, uq, dl, dq = (jnp.take_along_axis(v, order, -1) for v in terms)
    elif form == "signed":               # quad >= 0, so its sign bit can say up or down
        on = up | down
        k, sl, sq = jax.lax.sort((kink, jnp.where(on, lin, zero),
                                  jnp.where(on, jnp.copysign(quad, jv), zero)),
                                 dimension=-1, num_keys=1)
        is_up = ~jnp.signbit(sq)
        ul, uq = jnp.where(is_up, sl, zero), jnp.where(is_up, sq, zero)
        dl, dq = jnp.where(is_up, zero, sl), jnp.where(is_up, zero, -sq)
    elif form == "terms":
        k, ul, uq, dl, dq = jax.lax.sort((kink, *terms), dimension=-1, num_keys=1)
    else:
        raise ValueError(f"form={form!r}: use terms, index or signed")
    # Sums over the kinks strictly after (rows with Jv > 0) and before (Jv < 0) each kink, each
    # its own scan: a total less a prefix would carry every row's rounding, active or not.
    pad = jnp.zeros_like(k[..., :1])
    after = [jnp.concatenate([jax.lax.cumsum(v, v.ndim - 1, reverse=True)[..., 1:], pad], -1)
             for v in (ul, uq)]
    before = [jnp.concatenate([pad, jnp.cumsum(v, -1)[..., :-1]], -1) for v in (dl, dq)]
    c_lin = gauss_lin + jnp.sum(jnp.where(always, lin, 0.0))
    c_quad = gauss_quad + jnp.sum(jnp.where(always, quad, 0.0))
    slope = c_lin + after[0] + before[0] + 2 * k * (c_quad + after[1] + before[1])
    finite = jnp.isfinite(k)
    lo = jnp.max(jnp.where(finite & (slope <= 0), k, -jnp.inf))
    hi = jnp.min(jnp.where(finite & (slope > 0), k, jnp.inf))
    return _between(lo, hi, jaref, jv, always, lin, quad, gauss_lin, gauss_quad)


def _between(lo, hi, jaref, jv, always, lin, quad, gauss_lin, gauss_quad):
    """The minimum between the bracketing kinks lo < hi (either may be infinite)."""
    # A point strictly between the two kinks, where the active set is the minimum's.
    lo_f, hi_f = jnp.isfinite(lo), jnp.isfinite(hi)
    inner = jnp.where(lo_f & hi_f, 0.5 * (lo + hi),
                      jnp.where(lo_f, lo + jnp.maximum(1.0, jnp.abs(lo)),
                                jnp.where(hi_f, hi - jnp.maximum(1.0, jnp.abs(hi)), 0.0)))
    on = ((jaref + inner * jv) < 0) | always
    num = gauss_lin + jnp.sum(jnp.where(on, lin, 0.0))
    den = 2 * (gauss_quad + jnp.sum(jnp.where(on, quad, 0.0)))
    alpha = jnp.where(den > _MINVAL, -num / jnp.maximum(den, _MINVAL), 0.0)
    return jnp.clip(alpha, lo, hi)         # rounding may put it a hair outside the bracket


def search_setting() -> str:
    """`SEARCH_ENV`'s value: signed on a GPU (`minimise_sorted`'s three-array sort: 1.03x a
    rollout at 16,384 robots on an H200 over the five-array "sorted", both with the chained
    contact Jacobians, session 38; "sorted" was 1.02x the pairs, session 37), pairs elsewhere
    (`minimise`: the sort is the CPU's slowest op, 1.8x slower there); sorted and argsort are
    the sort's other forms (benchmark variants)."""
    gpu = jax.default_backend() == "gpu"
    return xla.knob(SEARCH_ENV, ("pairs", *_SORTS), "signed" if gpu else "pairs")


def linesearch(m, d, ctx, mul_j=None):
    """Drop-in for `mujoco.mjx._src.solver._linesearch`: moves `ctx` (qacc, Ma, Jaref) to the
    exact minimum along `ctx.search`; `mul_j(J, v)` for J v if given (`lanes.mul_j`)."""
    from mujoco.mjx._src import support
    impl = d._impl
    mv = support.mul_m(m, d, ctx.search)
    jv = impl.efc_J @ ctx.search if mul_j is None else mul_j(impl.efc_J, ctx.search)
    always = jnp.arange(jv.shape[0]) < impl.ne + impl.nf
    gauss_lin = jnp.dot(ctx.search, ctx.Ma) - jnp.dot(ctx.search, d.qfrc_smooth)
    gauss_quad = 0.5 * jnp.dot(ctx.search, mv)
    how = search_setting()
    args = (ctx.Jaref, jv, impl.efc_D, always, gauss_lin, gauss_quad)
    alpha = (minimise(*args, materialise=True) if how == "pairs"
             else minimise_sorted(*args, form=_SORTS[how]))
    return ctx.replace(qacc=ctx.qacc + alpha * ctx.search, Ma=ctx.Ma + alpha * mv,
                       Jaref=ctx.Jaref + alpha * jv)
