"""Do the cheaper collisions with rough ground (`Config.box_contact="points"`, the torso's, and
`limb_contact="points"`, the head's, shins' and feet's) keep the walking physics? Saved walkers
(result directories, or every champion of a sweep directory) re-tried over the same perturbed
trials (each on its own terrain) on the C engine (MuJoCo's own height-field collision, the
reference), on MJX with MJX's own collisions, with the torso's by points and with every pair's by
points. Single trajectories are chaotic, so the table compares means; the paired difference of
each MJX collision from the C engine is over the same trials. Prints one table.

    python benchmarks/rough_contact.py examples/walk-h100-seed3 --height 0.03 --retrials 16
    python benchmarks/rough_contact.py SWEEP_DIR --retrials 8
"""

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
import jax  # noqa: E402

from mjx_quad import analysis, replay  # noqa: E402
from mjx_quad.cli import parse_assignments  # noqa: E402
from mjx_quad.result import Result  # noqa: E402
from mjx_quad.sweep_result import SweepResult  # noqa: E402

VARIANTS = (("C engine", "native", "mjx", "mjx"), ("MJX's collisions", "mjx", "mjx", "mjx"),
            ("MJX, torso by points", "mjx", "points", "mjx"),
            ("MJX, all by points", "mjx", "points", "points"))


def champions(paths) -> list[tuple[str, Result]]:
    out = []
    for p in map(Path, paths):
        if (p / "sweep.json").exists():
            sr = SweepResult.load(p)
            out += [(f"{p.name} {sr.point_label(q)} seed {r.config.seed}", r)
                    for r, q in zip(sr.results, sr.point_of_run)]
        else:
            out.append((p.name, Result.load(p)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("paths", nargs="+", help="result or sweep directories")
    ap.add_argument("--height", type=float, help="bumps up to this (m); default: each run's own")
    ap.add_argument("--seconds", type=float, help="trial length; default: each run's own")
    ap.add_argument("--retrials", type=int, default=16)
    ap.add_argument("--set", action="append", default=[], help="Config field=value")
    a = ap.parse_args()
    over = parse_assignments(a.set)
    if a.height is not None:
        over.update(terrain="rough", rough_height=a.height)
    if a.seconds is not None:
        over["trial_seconds"] = a.seconds
    runs = champions(a.paths)
    print(f"{len(runs)} walkers, {a.retrials} perturbed re-trials each (each its own terrain), "
          f"MJX on {jax.devices()[0].device_kind}\n")
    print("| walker | bumps (m) | " + " | ".join(f"{v[0]}: mean +- std (m)" for v in VARIANTS)
          + " | " + " | ".join(f"{v[0]} - C, +- SE" for v in VARIANTS[1:]) + " |\n|"
          + "---|" * (2 * len(VARIANTS) + 1))
    means, walls = [], np.zeros(len(VARIANTS))
    for name, r in runs:
        cfg = dataclasses.replace(r.config, **over)
        if cfg.terrain != "rough":
            sys.exit(f"{name}: not on rough ground; pass --height")
        pert = analysis.perturbations(jax.random.PRNGKey(cfg.seed + 104729), a.retrials,
                                      cfg.retrial_angle)
        d = []
        for k, (_, engine, box, limbs) in enumerate(VARIANTS):
            t0 = time.perf_counter()
            c = dataclasses.replace(cfg, box_contact=box, limb_contact=limbs)
            d.append(replay.distances(c, r.best_genome, pert, engine=engine)[0])
            walls[k] += time.perf_counter() - t0
        diffs = [(x - d[0]) for x in d[1:]]
        cells = [f"{x.mean():.3f} +- {x.std(ddof=1):.3f}" for x in d]
        cells += [f"{x.mean():+.3f} +- {x.std(ddof=1) / np.sqrt(x.size):.3f}" for x in diffs]
        print(f"| {name} | {cfg.rough_height:g} | " + " | ".join(cells) + " |", flush=True)
        means.append([x.mean() for x in d])
    m = np.mean(means, axis=0)
    print("\nmean over walkers: " + ", ".join(f"{v[0]} {x:.3f} m" for v, x in zip(VARIANTS, m))
          + "; against MJX's collisions " + ", ".join(f"{v[0]} {x / m[1]:.3f}"
                                                     for v, x in zip(VARIANTS[2:], m[2:])))
    print("wall (s, compiles included): " + ", ".join(f"{v[0]} {w:.0f}"
                                                     for v, w in zip(VARIANTS, walls)))


if __name__ == "__main__":
    main()
