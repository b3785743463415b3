"""Solver faithfulness: does a cheaper solver setting keep a walker walking?

Replays a saved walker on perturbed re-trials under each solver setting (iterations /
line-search iterations) on the chosen engines, and a silent robot (all-zero genome) for the
setting's drift, and prints one markdown table. The reference is the converged solver
(100/50 on the C engine): a setting is faithful when the walker's mean distance matches it.

    python benchmarks/solver.py --result examples/walk-h100-seed3 --settings 100/50 4/6 4/3 3/4
"""

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from mjx_quad import Result, analysis, replay  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--result", default="examples/walk-h100-seed3", help="a saved Result")
    ap.add_argument("--settings", nargs="+", default=["100/50", "4/6", "4/4", "4/3", "3/4",
                                                      "2/4", "1/4"])
    ap.add_argument("--engines", nargs="+", default=["native", "mjx"], choices=replay.ENGINES)
    ap.add_argument("--impls", nargs="+", default=["jax"], choices=["jax", "warp"],
                    help="MJX implementations for the mjx engine")
    ap.add_argument("--trials", type=int, default=16)
    ap.add_argument("--angle", type=float, default=0.01, help="re-trial perturbation (rad, rad/s)")
    a = ap.parse_args()
    r = Result.load(a.result)
    pert = analysis.perturbations(jax.random.PRNGKey(1), a.trials, a.angle)
    silent = np.zeros_like(r.best_genome)
    print(f"walker {a.result} (recorded best fitness {r.best_fitness:.3f}), {a.trials} re-trials "
          f"perturbed by N(0, {a.angle}), device {jax.devices()[0].device_kind}\n")
    print("| solver | engine | walker mean +- std (m) | min (m) | unstable | silent robot x drift "
          "(m) | s |")
    print("|---|---|---|---|---|---|---|")
    for s in a.settings:
        it, ls = (int(x) for x in s.split("/"))
        cfg = dataclasses.replace(r.config, solver_iterations=it, ls_iterations=ls)
        runs = [("native", "jax")] if "native" in a.engines else []
        runs += [("mjx", impl) for impl in a.impls if "mjx" in a.engines and it <= 20]
        # (the converged reference is taken on the C engine only: fast there)
        for engine, impl in runs:
            c = dataclasses.replace(cfg, impl=impl)
            t0 = time.perf_counter()
            d, bad = replay.distances(c, r.best_genome, pert, engine=engine)
            tr = replay.replay(c, silent, engine=engine)
            drift = tr.qpos[-1, 0] - tr.qpos[0, 0]
            name = engine if engine == "native" else f"mjx-{impl}"
            print(f"| {it}/{ls} | {name} | {d.mean():.3f} +- {d.std():.3f} | {d.min():.3f} | "
                  f"{int(bad.sum())} | {drift:+.4f} | {time.perf_counter() - t0:.0f} |", flush=True)


if __name__ == "__main__":
    main()
