"""A saved walker under other bodies (morphology, the paper's future work): for each head mass
(`--masses`) or leg length (`--legs`, times the asset's), its distance over the same perturbed
re-trials on the C engine and on MJX, with their agreement (`analysis.agree`). Prints one
markdown table a knob.

    python benchmarks/morphology.py [RESULT_DIR] --masses 0.25 0.5 1.0 --legs 0.75 1.25 [--n 16]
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

# knob -> (Config field, the asset's value, the table's first column)
KNOBS = {"masses": ("head_mass", 0.5, "head (kg)"), "legs": ("leg_scale", 1.0, "legs (x the asset's)")}


def table(r: Result, pert, knob: str, values) -> None:
    """One row a value of `knob`: the walker's distance on each engine over `pert`."""
    field, asset, title = KNOBS[knob]
    print(f"| {title} | native | MJX | engines agree | unstable (native / MJX) | s |")
    print("|---|---|---|---|---|---|")
    for v in values:
        cfg = dataclasses.replace(r.config, **{field: None if v == asset else v})
        t = time.perf_counter()
        s = analysis.engine_summaries(cfg, r.best_genome, pert)
        cell = lambda e: f"{s[e]['mean']:.3f} +- {s[e]['std']:.3f}"
        print(f"| {v:g}{' (the asset)' if v == asset else ''} | {cell('native')} | "
              f"{cell('mjx')} | {analysis.agree(s['native'], s['mjx'])} | "
              f"{s['native']['unstable']} / {s['mjx']['unstable']} | "
              f"{time.perf_counter() - t:.0f} |", flush=True)
    print()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("result", nargs="?", default=str(ROOT / "examples" / "walk-h100-seed3"))
    ap.add_argument("--masses", type=float, nargs="*", default=[0.125, 0.25, 0.5, 1.0])
    ap.add_argument("--legs", type=float, nargs="*", default=[0.75, 1.0, 1.25, 1.5])
    ap.add_argument("--n", type=int, default=replay.MJX_BATCH, help="re-trials a body")
    args = ap.parse_args()
    r = Result.load(args.result)
    pert = analysis.perturbations(jax.random.PRNGKey(5), args.n, r.config.retrial_angle)
    print(f"{args.result}: {args.n} re-trials, joints perturbed by {r.config.retrial_angle}; "
          f"distances in {r.config.unit}, mean +- sd\n")
    for knob in KNOBS:
        if getattr(args, knob):
            table(r, pert, knob, getattr(args, knob))


if __name__ == "__main__":
    main()
