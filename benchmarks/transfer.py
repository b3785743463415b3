"""The transfer analysis (`mjx_quad.sweep_transfer`) on each engine: a saved walker re-tried at
each value of one field, as if it were a one-point sweep's champion (every value is then that
point's transfer row). Prints one table: wall seconds per engine (the MJX one's first call
compiles), robot-steps per second, and the row each gives.

    python benchmarks/transfer.py examples/walk-h100-seed3 --field pitch \\
        --values -0.3 -0.2 -0.1 0 0.1 0.2 --retrials 4
"""

import argparse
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
    a = ap.parse_args()
    r = Result.load(a.result)
    own = getattr(r.config, a.field)
    sr = SweepResult(name="one", base=r.config, grid={a.field: a.values}, seeds=[r.config.seed],
                     points=[{a.field: own}], point_of_run=[0], results=[r])
    steps = len(a.values) * a.retrials * r.config.steps
    print(f"{jax.devices()[0].device_kind}: {a.result}, {a.field} = {a.values}, "
          f"{a.retrials} re-trials, {steps:,} robot-steps\n")
    print("| engine | wall (s) | robot-steps/s | row |\n|---|---|---|---|")
    for engine in a.engines:
        t0 = time.perf_counter()
        _, m = sweep_transfer.transfer(sr, a.field, a.retrials, engine)
        dt = time.perf_counter() - t0
        print(f"| {engine} | {dt:.1f} | {steps / dt:,.0f} | "
              + " ".join(f"{x:+.3f}" for x in m[0]) + " |")


if __name__ == "__main__":
    main()
