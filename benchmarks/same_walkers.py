"""The same evolved walkers under two values of one Config setting: each champion of a
`walkers.py --out DIR` run (its `champions.npz`) scored over the same perturbed re-trials with
the setting off and on. A setting that changes only rounding (e.g. `static_sums`) must leave
each walker's mean distance unchanged within the re-trials' noise; single trajectories are
chaotic, so means are compared. Both values run the same perturbed re-trials, so the test is
paired: the mean of the per-trial differences within 3 of its standard errors. Each champion is
re-tried under its own run's config (seed, physics, grid point), which `walkers.py` saves beside
it; a file without them (before session 18) is taken to hold seeds 0, 1, ... of `--preset`.
`--set` overrides fields of those configs. With `--env` the setting is an environment variable
(a benchmark knob read at trace time, e.g. `MJX_QUAD_LANES_HESSIAN`), set for each value in turn
with the compiled programs dropped between them.

    python benchmarks/same_walkers.py CHAMPIONS.npz --setting static_sums --values false true
    python benchmarks/same_walkers.py CHAMPIONS.npz --env --setting MJX_QUAD_LANES_HESSIAN \
        --values mjx rows --set lanes=true --set line_search=exact
"""

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from mjx_quad import Config, preset  # noqa: E402
from mjx_quad.cli import parse_assignments, parse_value  # noqa: E402
from mjx_quad import evolution  # noqa: E402
from mjx_quad.evolution import retrial  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("champions", help="champions.npz written by benchmarks/walkers.py --out")
    ap.add_argument("--preset", default="walk", help="the preset the champions were evolved in")
    ap.add_argument("--setting", required=True, help="the Config field to compare")
    ap.add_argument("--values", nargs=2, required=True, help="its two values")
    ap.add_argument("--env", action="store_true",
                    help="the setting is an environment variable, not a Config field")
    ap.add_argument("--retrials", type=int, default=32)
    ap.add_argument("--set", action="append", default=[], help="Config field=value of the run")
    a = ap.parse_args()
    over = parse_assignments(a.set)
    data = np.load(a.champions)
    genomes = data["genome"]
    if "config" in data:
        configs = [Config.from_dict(json.loads(str(c))) for c in data["config"]]
        if len(configs) != len(genomes):
            sys.exit(f"{a.champions}: {len(genomes)} champions but {len(configs)} configs")
    else:
        print(f"{a.champions} holds no configs: champion i is taken as seed i of --preset {a.preset}")
        configs = [preset(a.preset, seed=i) for i in range(len(genomes))]
    values = list(a.values) if a.env else [parse_value(v) for v in a.values]
    import jax
    print(f"{len(genomes)} champions of {a.champions}, {a.retrials} re-trials each, "
          f"{a.setting} = {values[0]!r} against {values[1]!r}, device "
          f"{jax.devices()[0].device_kind}\n")
    heads = [f"{a.setting}={v}: mean +- std (m)" for v in values]
    print("| seed | " + " | ".join(heads) + " | paired difference +- SE (m) | agree |\n|"
          + "---|" * 5)
    t0, rows = time.perf_counter(), []
    scores = [[] for _ in values]                      # scores[value][champion]
    for i, v in enumerate(values):
        if a.env:                                      # a knob read when a program is traced
            os.environ[a.setting] = v
            evolution._retrial_for.cache_clear()
            jax.clear_caches()
        for c, genome in zip(configs, genomes):
            cfg = dataclasses.replace(c, **over) if a.env else \
                dataclasses.replace(c, **{**over, a.setting: v})
            scores[i].append(retrial(cfg, genome, a.retrials))
    for k, c in enumerate(configs):
        s = [scores[0][k], scores[1][k]]
        diff = np.asarray(s[1]["distances"]) - np.asarray(s[0]["distances"])
        se = diff.std(ddof=1) / np.sqrt(diff.size)
        rows.append((s[0]["mean"], s[1]["mean"], abs(diff.mean()) <= 3 * se))
        print(f"| {c.seed} | " + " | ".join(f"{x['mean']:.3f} +- {x['std']:.3f}" for x in s)
              + f" | {diff.mean():+.3f} +- {se:.3f} | {'yes' if rows[-1][2] else 'no'} |")
    moved = sum(int(np.sum(np.asarray(x["distances"]) != np.asarray(y["distances"])))
                for x, y in zip(*scores))
    print(f"\n{moved} of {len(configs) * a.retrials} re-trials moved (0: the two values ran the "
          "same program)")
    m0, m1 = (np.mean([r[i] for r in rows]) for i in (0, 1))
    print(f"\nmean over champions: {m0:.3f} m against {m1:.3f} m (ratio {m1 / m0:.3f}); "
          f"{sum(r[2] for r in rows)}/{len(rows)} agree; {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
