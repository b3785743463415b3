"""Determinism of a batch: is a batch scored twice the same, and does a trial's result depend on
its position in the batch? One table row per MJX implementation.

A saved walker is run on `--batch` perturbed trials (the re-trial perturbation), twice in the
same order, then with the batch rolled by `--shift` places (each trial moves to another position,
its own perturbation with it). Chaos turns any rounding difference into centimetres, so the
columns are the largest |difference| in distance over the batch.

    python benchmarks/determinism.py --impls jax warp --batch 30 [--line-searches zoom exact]
        [--fused none false] [--sums none false]

(`--fused`: `Config.fused_newton` for the MJX-JAX rows; "none", the package's default, fuses the
Newton solver on a GPU at this batch; a saved result's own config is unfused. `--sums`:
`Config.static_sums` likewise; "none" is on on a GPU.)
"""

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from mjx_quad import Result, analysis, body, rollout, solver_loop, xla  # noqa: E402
from mjx_quad.cli import parse_value  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--result", default="examples/walk-h100-seed3", help="a saved Result")
    ap.add_argument("--impls", nargs="+", default=["jax"], choices=["jax", "warp"])
    ap.add_argument("--line-searches", nargs="+", default=["zoom"], choices=["zoom", "exact"],
                    help="MJX-JAX rows for each (MJX-Warp: zoom only)")
    ap.add_argument("--fused", nargs="+", default=["none"],
                    choices=["none", "false", "true", "gradient"],
                    help="Config.fused_newton for the MJX-JAX rows")
    ap.add_argument("--sums", nargs="+", default=["none"], choices=["none", "false", "true"],
                    help="Config.static_sums for the MJX-JAX rows")
    ap.add_argument("--batch", type=int, default=30)
    ap.add_argument("--shift", type=int, default=7)
    ap.add_argument("--angle", type=float, default=0.01)
    a = ap.parse_args()
    r = Result.load(a.result)
    pert = jax.tree.map(jnp.asarray, analysis.perturbations(jax.random.PRNGKey(2), a.batch, a.angle))
    genomes = jnp.broadcast_to(jnp.asarray(r.best_genome), (a.batch, r.best_genome.size))
    flags = os.environ.get("XLA_FLAGS", "")
    print(f"walker {a.result}, batch {a.batch}, device {jax.devices()[0].device_kind}, "
          f"XLA_FLAGS={flags!r}\n")
    print("| impl | line search | fused_newton | static_sums | mean distance (m) | "
          "max diff, same batch again (m) | "
          f"max diff, batch rolled by {a.shift} (m) | identical again | s |")
    print("|---|---|---|---|---|---|---|---|---|")
    rows = [(i, ls, f, su) for i in a.impls for ls in a.line_searches for f in a.fused
            for su in a.sums
            if i == "jax" or (ls == "zoom" and f in ("none", "false") and su in ("none", "false"))]
    for impl, ls, f, su in rows:
        fused = parse_value(f) if impl == "jax" else False
        sums = parse_value(su) if impl == "jax" else False
        cfg = dataclasses.replace(r.config, impl=impl, line_search=ls, fused_newton=fused,
                                  static_sums=sums)
        mx = rollout.make_mjx_model(cfg)
        phys = body.physics_from_config(cfg)
        run = xla.jit(lambda g, p, cfg=cfg, mx=mx, phys=phys:
                      rollout.simulate(cfg, mx, phys, g, p).distance)
        t0 = time.perf_counter()
        d1 = np.asarray(run(genomes, pert))
        d2 = np.asarray(run(genomes, pert))
        rolled = jax.tree.map(lambda x: jnp.roll(x, a.shift, axis=0), pert)
        d3 = np.roll(np.asarray(run(genomes, rolled)), -a.shift)
        shown = rollout.resolved(cfg, mx, a.batch).fused_newton
        sums = solver_loop.static_sums_for(mx, sums)
        print(f"| {impl} | {ls} | {shown} | {sums} | {d1.mean():.4f} | {np.abs(d2 - d1).max():.2e} | "
              f"{np.abs(d3 - d1).max():.2e} | {bool(np.array_equal(d1, d2))} | "
              f"{time.perf_counter() - t0:.0f} |", flush=True)


if __name__ == "__main__":
    main()
