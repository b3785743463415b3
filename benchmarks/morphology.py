"""A saved walker under other heads (morphology, the paper's future work): for each head mass,
its distance over the same perturbed re-trials on the C engine and on MJX, with their agreement
(`analysis.agree`). Prints one markdown table.

    python benchmarks/morphology.py [RESULT_DIR] --masses 0.25 0.5 1.0 [--n 16]
"""

import argparse
import dataclasses
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import jax  # noqa: E402

from mjx_quad import Result, analysis, replay  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("result", nargs="?", default=str(ROOT / "examples" / "walk-h100-seed3"))
    ap.add_argument("--masses", type=float, nargs="+", default=[0.125, 0.25, 0.5, 1.0])
    ap.add_argument("--n", type=int, default=replay.MJX_BATCH, help="re-trials a mass")
    args = ap.parse_args()
    r = Result.load(args.result)
    pert = analysis.perturbations(jax.random.PRNGKey(5), args.n, r.config.retrial_angle)
    print(f"{args.result}: {args.n} re-trials, joints perturbed by {r.config.retrial_angle}; "
          f"distances in {r.config.unit}, mean +- sd\n")
    print("| head (kg) | native | MJX | engines agree | unstable (native / MJX) | s |")
    print("|---|---|---|---|---|---|")
    for mass in args.masses:
        cfg = dataclasses.replace(r.config, head_mass=None if mass == 0.5 else mass)
        t = time.perf_counter()
        s = {e: analysis.summarize(*replay.distances(cfg, r.best_genome, pert, engine=e))
             for e in replay.ENGINES}
        cell = lambda e: f"{s[e]['mean']:.3f} +- {s[e]['std']:.3f}"
        print(f"| {mass:g}{' (the asset)' if mass == 0.5 else ''} | {cell('native')} | "
              f"{cell('mjx')} | {analysis.agree(s['native'], s['mjx'])} | "
              f"{s['native']['unstable']} / {s['mjx']['unstable']} | "
              f"{time.perf_counter() - t:.0f} |", flush=True)


if __name__ == "__main__":
    main()
