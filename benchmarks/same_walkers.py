"""The same evolved walkers under two values of one Config setting: each champion of a
`walkers.py --out DIR` run (its `champions.npz`) scored over the same perturbed re-trials with
the setting off and on. A setting that changes only rounding (e.g. `static_sums`) must leave
each walker's mean distance unchanged within the re-trials' noise; single trajectories are
chaotic, so means are compared, within 3 standard errors (`analysis.agree`).

    python benchmarks/same_walkers.py CHAMPIONS.npz --setting static_sums --values false true
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from mjx_quad import analysis, preset  # noqa: E402
from mjx_quad.cli import parse_value  # noqa: E402
from mjx_quad.evolution import retrial  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("champions", help="champions.npz written by benchmarks/walkers.py --out")
    ap.add_argument("--preset", default="walk", help="the preset the champions were evolved in")
    ap.add_argument("--setting", required=True, help="the Config field to compare")
    ap.add_argument("--values", nargs=2, required=True, help="its two values")
    ap.add_argument("--retrials", type=int, default=32)
    a = ap.parse_args()
    genomes = np.load(a.champions)["genome"]
    values = [parse_value(v) for v in a.values]
    import jax
    print(f"{len(genomes)} champions of {a.champions}, {a.retrials} re-trials each, "
          f"{a.setting} = {values[0]!r} against {values[1]!r}, device "
          f"{jax.devices()[0].device_kind}\n")
    heads = [f"{a.setting}={v}: mean +- std (m)" for v in values]
    print("| seed | " + " | ".join(heads) + " | difference (m) | agree |\n|" + "---|" * 5)
    t0, rows = time.perf_counter(), []
    for seed, genome in enumerate(genomes):
        s = [retrial(preset(a.preset, seed=seed, **{a.setting: v}), genome, a.retrials)
             for v in values]
        for x in s:
            x["se"] = x["std"] / np.sqrt(a.retrials)
        rows.append((s[0]["mean"], s[1]["mean"], analysis.agree(s[0], s[1])))
        print(f"| {seed} | " + " | ".join(f"{x['mean']:.3f} +- {x['std']:.3f}" for x in s)
              + f" | {s[1]['mean'] - s[0]['mean']:+.3f} | {'yes' if rows[-1][2] else 'no'} |")
    m0, m1 = (np.mean([r[i] for r in rows]) for i in (0, 1))
    print(f"\nmean over champions: {m0:.3f} m against {m1:.3f} m (ratio {m1 / m0:.3f}); "
          f"{sum(r[2] for r in rows)}/{len(rows)} agree; {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
