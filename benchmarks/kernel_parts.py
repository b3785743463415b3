"""Where the fused Newton solver kernel's time goes (issue 4; `mjx_quad.newton`): the kernel alone
at one batch, on contact-rich states (the robot dropped into the floor, then stepped), called
`--calls` times in one `lax.scan` with each call's warm start the previous call's answer (so XLA
can hoist nothing but the padding of the unchanging inputs), with parts of it cut out:

  full        the kernel as a step runs it
  iters=K     K solver iterations instead of the model's
  no_search   each iteration's line search replaced by a step of 1 (none of its reductions)
  no_solve    each linear solve (the Cholesky factorisation and both substitutions) replaced by
              the identity
  warps=W     the Triton program on W warps (`newton.WARPS_ENV`; default 4)
  block=B     the line search brackets B kinks at a time (`newton.BLOCK_ENV`; default all)

Settings combine with commas, e.g. `warps=1,block=16,iters=2`.

Prints one table: microseconds a call for each variant. The differences say what each part
costs; the cut variants are not the physics (a diagnostic, nothing else).

    python benchmarks/kernel_parts.py --batch 30 --variants full iters=0 iters=1 no_search no_solve
"""

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from mjx_quad import Config, line_search, newton, rollout, solver_loop  # noqa: E402
from mjx_quad.mjx_import import mjx  # noqa: E402


def states(mx, batch: int, seed: int = 0, steps: int = 3):
    """Contact-rich Data: dropped into the floor with N(0, 3) joint velocities, `steps` steps on
    (so that the constraint rows, the smooth forces and the warm start are a step's)."""
    d = mjx.make_data(mx)
    qvel = jnp.asarray(np.random.default_rng(seed).normal(0, 3, (batch, mx.nv)), jnp.float32)
    ds = jax.vmap(lambda v: d.replace(qvel=v, qpos=d.qpos.at[2].set(0.12)))(qvel)
    step = jax.jit(jax.vmap(lambda s: solver_loop.step(mx, s, False, "exact", False)))
    for _ in range(steps):
        ds = step(ds)
    return ds


def program(mx, calls: int):
    def many(ds):
        def call(ds, _):
            out = jax.vmap(lambda d: newton.solve_constraints(mx, d))(ds)
            return ds.replace(qacc_warmstart=out.qacc), None
        return jax.lax.scan(call, ds, None, length=calls)[0].qacc_warmstart
    return jax.jit(many)


def variant(mx, ds, name: str, calls: int, repeats: int) -> dict:
    m = mx
    patches, env = [], {}
    for part in name.split(","):
        if part.startswith("iters="):
            m = m.replace(opt=m.opt.replace(iterations=int(part.split("=")[1])))
        elif part.startswith("warps="):
            env[newton.WARPS_ENV] = part.split("=")[1]
        elif part.startswith("block="):
            env[newton.BLOCK_ENV] = part.split("=")[1]
        elif part == "no_search":
            patches.append((line_search, "minimise", lambda *a, **k: jnp.float32(1.0)))
        elif part == "no_solve":
            patches.append((newton, "_cho_solve", lambda a, g, n: g))
        elif part != "full":
            raise SystemExit(f"unknown variant {part!r}")
    saved = [(mod, attr, getattr(mod, attr)) for mod, attr, _ in patches]
    for mod, attr, new in patches:
        setattr(mod, attr, new)
    old_env = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        t0 = time.perf_counter()
        fn = program(m, calls).lower(ds).compile()
        compile_s = time.perf_counter() - t0
    finally:
        for mod, attr, old in saved:
            setattr(mod, attr, old)
        for k, v in old_env.items():
            os.environ.pop(k) if v is None else os.environ.__setitem__(k, v)
    out = jax.block_until_ready(fn(ds))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(ds))
        times.append(time.perf_counter() - t0)
    return {"variant": name, "iterations": int(m.opt.iterations), "compile (s)": compile_s,
            "us/call": 1e6 * float(np.median(times)) / calls,
            "mean |qacc|": float(np.mean(np.abs(np.asarray(out)))),
            "finite": bool(np.all(np.isfinite(np.asarray(out))))}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=30)
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--variants", nargs="+", default=["full", "iters=0", "iters=1", "no_search",
                                                      "no_solve"])
    a = ap.parse_args()
    mx = rollout.make_mjx_model(Config())
    ds = states(mx, a.batch)
    dev = jax.devices()[0]
    print(f"{dev.device_kind} ({dev.platform}), batch {a.batch}, {a.calls} calls, "
          f"constraint rows {ds._impl.efc_J.shape[-2]}, dofs {mx.nv}\n", flush=True)
    rows = []
    for name in a.variants:
        rows.append(variant(mx, ds, name, a.calls, a.repeats))
        print(rows[-1], flush=True)
    cols = list(rows[0])
    print("\n| " + " | ".join(cols) + " |\n|" + "---|" * len(cols))
    for r in rows:
        print("| " + " | ".join(f"{r[k]:.3g}" if isinstance(r[k], float) else str(r[k])
                                for k in cols) + " |")


if __name__ == "__main__":
    main()
