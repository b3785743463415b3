"""Walker quality over seeds: evolve a preset for N seeds in one vmapped program and print, per
seed, the best walker's recorded distance and its distance over perturbed re-trials.

    python benchmarks/walkers.py --preset walk --seeds 8 --generations 100 [--out DIR]

Criterion (core issue): a best walker covering >= 4 torso lengths (1.2 m) in 10 s, and >= 3 torso
lengths (0.9 m) on average over 16 perturbed re-trials, on at least 7 of 8 seeds. The walker judged
is each run's champion (`sweep.champions`): the most robust, by re-trials, of the best-scored
genome and the final elites; its distance is its unperturbed trial.
"""

import argparse
import sys
import time
from pathlib import Path

import jax

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from mjx_quad import preset  # noqa: E402
from mjx_quad.sweep import champions, evolve_runs, run_configs  # noqa: E402

TORSO = 0.30


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="walk")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--generations", type=int, default=100)
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--out")
    a = ap.parse_args()
    over = {k: float(v) if "." in v else int(v) for k, v in (s.split("=") for s in a.set)}
    cfg = preset(a.preset, generations=a.generations, **over)
    t0 = time.perf_counter()
    results = evolve_runs(run_configs(cfg, range(a.seeds)))
    wall = time.perf_counter() - t0
    print(f"\n{a.preset} preset {over}, {a.seeds} seeds x {a.generations} generations, "
          f"device {jax.devices()[0].device_kind}, wall {wall:.0f} s")
    champs = champions(results)
    print("| seed | best fitness | its re-trials mean +- std (m) | champion: distance (m) | "
          "champion re-trials mean +- std (m) | min (m) | pass |")
    print("|---|---|---|---|---|---|---|")
    passed = 0
    for r, c in zip(results, champs):
        f, cf = r.fragility, c["retrial"]
        ok = c["distance"] >= 4 * TORSO and cf["mean"] >= 3 * TORSO
        passed += ok
        print(f"| {r.config.seed} | {r.best_fitness:.3f} | {f['mean']:.3f} +- {f['std']:.3f} | "
              f"{c['distance']:.3f} | {cf['mean']:.3f} +- {cf['std']:.3f} | {cf['min']:.3f} | "
              f"{'yes' if ok else 'no'} |")
        if a.out:
            r.save(Path(a.out) / f"seed{r.config.seed}")
    print(f"passed {passed}/{len(results)}")


if __name__ == "__main__":
    main()
