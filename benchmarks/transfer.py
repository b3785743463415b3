"""The transfer analysis (`mjx_quad.sweep_transfer`) on each engine: a saved walker re-tried at
each value of one field, as if it were a one-point sweep's champion (every value is then that
point's transfer row). Prints one table: wall seconds per engine (the MJX one's first call
compiles), robot-steps per second, and the row each gives.

    python benchmarks/transfer.py examples/walk-h100-seed3 --field pitch \\
        --values -0.3 -0.2 -0.1 0 0.1 0.2 --retrials 4

`--champions C` makes the point C runs of that walker (seeds 0 .. C-1), as a sweep's point has
one champion a seed: the C engine then replays them in lockstep.
"""

import argparse
import dataclasses
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import jax  # noqa: E402

from mjx_quad import sweep_transfer  # noqa: E402
from mjx_quad.result import Result  # noqa: E402
from mjx_quad.sweep_result import SweepResult  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("result")
    ap.add_argument("--field", default="pitch")
    ap.add_argument("--values", type=float, nargs="+", default=[-0.3, -0.2, -0.1, 0.0, 0.1, 0.2])
    ap.add_argument("--retrials", type=int, default=4)
    ap.add_argument("--engines", nargs="+", default=["native", "mjx"])
    ap.add_argument("--champions", type=int, default=1, help="runs of the walker in the point")
    a = ap.parse_args()
    if a.champions < 1:
        ap.error(f"--champions must be at least 1, got {a.champions}")
    r = Result.load(a.result)
    own = getattr(r.config, a.field)
    runs = [dataclasses.replace(r, config=dataclasses.replace(r.config, seed=s))
            for s in range(a.champions)] if a.champions > 1 else [r]
    sr = SweepResult(name="one", base=r.config, grid={a.field: a.values},
                     seeds=[x.config.seed for x in runs], points=[{a.field: own}],
                     point_of_run=[0] * len(runs), results=runs)
    steps = len(runs) * len(a.values) * a.retrials * r.config.steps
    print(f"{jax.devices()[0].device_kind}: {a.result}, {a.field} = {a.values}, "
          f"{len(runs)} champion(s), {a.retrials} re-trials, {steps:,} robot-steps\n")
    print("| engine | wall (s) | robot-steps/s | row |\n|---|---|---|---|")
    for engine in a.engines:
        t0 = time.perf_counter()
        _, m = sweep_transfer.transfer(sr, a.field, a.retrials, engine)
        dt = time.perf_counter() - t0
        print(f"| {engine} | {dt:.1f} | {steps / dt:,.0f} | "
              + " ".join(f"{x:+.3f}" for x in m[0]) + " |")


if __name__ == "__main__":
    main()
