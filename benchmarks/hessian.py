"""The Newton Hessian and its solve alone (issue 4; `mjx_quad.lanes`): MJX's dense product
`M + J' diag(D) J` against `lanes.hessian` by constraint rows, one by one (`rows`) and grouped
by shared dofs (`groups`), each followed by `lanes`' unrolled Cholesky factorisation and
substitutions, vmapped over `--batch` robots dropped into the floor. Prints one table: compile
seconds, best and median milliseconds of `--calls` calls. The first form runs again last, to show
the machine's drift.

    python benchmarks/hessian.py --batch 1024 --calls 30
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from mjx_quad import Config, lanes, rollout  # noqa: E402
from mjx_quad.mjx_import import mjx  # noqa: E402

import timing  # noqa: E402  (benchmarks/timing.py)


def inputs(mx, batch: int, seed: int = 0):
    """(M, J, D, gradient) of `batch` robots dropped into the floor with N(0, 3) velocities."""
    from mujoco.mjx._src import support
    d = mjx.make_data(mx)
    qvel = jnp.asarray(np.random.default_rng(seed).normal(0, 3, (batch, mx.nv)), jnp.float32)
    ds = jax.vmap(lambda v: d.replace(qvel=v, qpos=d.qpos.at[2].set(0.12)))(qvel)
    ds = jax.jit(jax.vmap(lambda s: mjx.forward(mx, s)))(ds)
    mass = jax.jit(jax.vmap(lambda s: support.full_m(mx, s)))(ds)
    return mass, ds._impl.efc_J, ds._impl.efc_D, jnp.ones((batch, mx.nv), jnp.float32)


def forms(rows) -> dict:
    def dense(m, j, w, g):
        h = m + (j.T * w) @ j
        return lanes.cho_solve(0.5 * (h + h.T), g)

    def by_rows(grouped):
        return lambda m, j, w, g: lanes.substitute(
            lanes.cholesky(lanes.hessian(m, j, w, rows, grouped)), g)
    return {"mjx": dense, "rows": by_rows(False), "groups": by_rows(True)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--calls", type=int, default=30)
    a = ap.parse_args()
    if a.batch < 1 or a.calls < 1:
        sys.exit("--batch and --calls must be positive")
    mx = rollout.make_mjx_model(Config())
    rows = lanes.row_dofs(mx)
    args = inputs(mx, a.batch)
    if rows is None or len(rows) != args[1].shape[1]:
        sys.exit("this MJX's constraint rows are not mapped by lanes.row_dofs")
    print(f"{a.batch} robots, {len(rows)} constraint rows, {a.calls} calls, device "
          f"{jax.devices()[0].device_kind}\n\n| Hessian | compile (s) | best (ms) | median (ms) |\n"
          "|---|---|---|---|")
    table = forms(rows)
    for name in [*table, "mjx"]:
        _, compile_s, best, median = timing.piece(table[name], args, a.calls)
        print(f"| {name} | {compile_s:.2f} | {best:.3f} | {median:.3f} |", flush=True)


if __name__ == "__main__":
    main()
