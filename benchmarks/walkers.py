"""Walker quality over seeds: evolve a preset for N seeds (times an optional grid of Config values)
in one vmapped program and print, per run, the best walker's distance and its distance over
perturbed re-trials, and per grid point how many seeds pass.

    python benchmarks/walkers.py --preset walk --seeds 8 --generations 100 [--out DIR]
    python benchmarks/walkers.py --preset walk --grid mutation_scale=0.2,0.4 --set trials=1
    python benchmarks/walkers.py --preset walk --load DIR --judge-set ls_iterations=6 --gait --engines

Criterion (core issue): a best walker covering >= 4 torso lengths (1.2 m) in 10 s, and >= 3 torso
lengths (0.9 m) on average over 16 perturbed re-trials, on at least 7 of 8 seeds. The walker judged
is each run's champion (`sweep.champions`): of the best-scored genome and the final population
(or its `--candidates` fittest), the one with the longest mean over 16 selection re-trials; it is
then judged on 16 held-out re-trials, and its distance is its unperturbed trial.
"""

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from mjx_quad import Result, analysis, preset, replay  # noqa: E402
from mjx_quad.cli import parse_assignments, parse_value  # noqa: E402
from mjx_quad.sweep import champions, evolve_runs, grid_points, run_configs  # noqa: E402

TORSO = 0.30


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="walk")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--generations", type=int, default=100)
    ap.add_argument("--set", action="append", default=[], help="Config field=value")
    ap.add_argument("--grid", action="append", default=[], help="Config field=v1,v2,...")
    ap.add_argument("--out", help="save every run's Result, and the champions, under DIR")
    ap.add_argument("--checkpoint", help="checkpoint directory (resumable with --resume)")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--load", help="judge the Results saved under DIR by --out instead of evolving")
    ap.add_argument("--candidates", type=int, help="judge only the best-scored genome and this "
                    "many of the fittest of the last generation (default: all of it)")
    ap.add_argument("--judge-set", action="append", default=[], help="judge the champions under "
                    "this Config field=value instead of the run's (e.g. the untuned solver)")
    ap.add_argument("--gait", action="store_true", help="replay each champion on the C engine "
                    "and report its gait and how much of the time its feet are on the ground")
    ap.add_argument("--engines", action="store_true", help="compare each champion's mean "
                    "distance on MJX and on the C engine over the same 32 perturbed re-trials")
    a = ap.parse_args()
    over = parse_assignments(a.set)
    grid = {k: [parse_value(x) for x in v.split(",")] for k, v in (g.split("=", 1) for g in a.grid)}
    cfg = preset(a.preset, generations=a.generations, **over)
    configs = run_configs(cfg, range(a.seeds), grid)
    t0 = time.perf_counter()
    if a.load:
        results = [Result.load(d) for d in sorted(Path(a.load).iterdir()) if d.is_dir()]
        if [r.config for r in results] != configs:
            sys.exit(f"{a.load} does not hold the runs of these arguments")
    else:
        results = evolve_runs(configs, checkpoint_dir=a.checkpoint, resume=a.resume)
    wall = time.perf_counter() - t0
    if a.out and not a.load:
        for i, r in enumerate(results):
            r.save(Path(a.out) / f"run{i:03d}-seed{r.config.seed}")
    judge = parse_assignments(a.judge_set)
    if judge:
        results = [dataclasses.replace(r, config=dataclasses.replace(r.config, **judge))
                   for r in results]
    champs = champions(results, a.candidates)
    if a.out:
        Path(a.out).mkdir(parents=True, exist_ok=True)
        np.savez(Path(a.out) / ("champions" + "".join(f"-{k}={v}" for k, v in judge.items())
                                + ".npz"),
                 genome=np.stack([c["genome"] for c in champs]),
                 distance=np.array([c["distance"] for c in champs]),
                 retrial_mean=np.array([c["retrial"]["mean"] for c in champs]),
                 candidate=np.array([c["candidate"] for c in champs]),
                 config=np.array([json.dumps(r.config.to_dict()) for r in results]))
    print(f"\n{a.preset} preset {over} grid {grid}, {a.seeds} seeds x {a.generations} generations, "
          f"{len(configs)} runs, judged under {judge or 'the run config'}, device {jax.devices()[0].device_kind}, wall {wall:.0f} s")
    for p_i, point in enumerate(grid_points(grid)):
        runs = range(p_i * a.seeds, (p_i + 1) * a.seeds)
        print(f"\n### {point or 'preset'}\n")
        extra = [h for on, h in ((a.gait, GAIT_COLUMNS), (a.engines, ENGINE_COLUMNS)) if on]
        # the best genome's re-trials are the run's own, under the run's config even when judged
        its = "its re-trials mean +- std (m)" + (", as run" if judge else "")
        heads = ["seed", "best fitness", its, "champion: distance (m)",
                 "champion re-trials mean +- std (m)", "min (m)", "chosen", "pass"]
        heads += [h for cols in extra for h in cols]
        print("| " + " | ".join(heads) + " |\n|" + "---|" * len(heads))
        passed = 0
        for i in runs:
            r, c = results[i], champs[i]
            f, cf = r.fragility, c["retrial"]
            ok = c["distance"] >= 4 * TORSO and cf["mean"] >= 3 * TORSO
            passed += ok
            print(f"| {r.config.seed} | {r.best_fitness:.3f} | {f['mean']:.3f} +- {f['std']:.3f} | "
                  f"{c['distance']:.3f} | {cf['mean']:.3f} +- {cf['std']:.3f} | {cf['min']:.3f} | "
                  f"{'best' if c['candidate'] == 0 else 'rank ' + str(c['candidate'])} | "
                  f"{'yes' if ok else 'no'} |" + (_gait(r.config, c["genome"]) if a.gait else "")
                  + (_engines(r.config, c["genome"]) if a.engines else ""))
        means = np.mean([results[i].history["mean"] for i in runs], axis=0)
        marks = sorted({max(0, len(means) * q // 4 - 1) for q in (1, 2, 3, 4)})
        print(f"\npassed {passed}/{len(runs)}; champion re-trial means: median "
              f"{np.median([champs[i]['retrial']['mean'] for i in runs]):.3f} m; population mean "
              "fitness over seeds at generations "
              + ", ".join(f"{m + 1}: {means[m]:.3f}" for m in marks))


GAIT_COLUMNS = ("gait (feet; legs)", "time each foot is down", "torso height mean (m)",
                "time belly within 1 cm")
ENGINE_COLUMNS = ("MJX / native, 32 re-trials (m)", "engines agree")


def _engines(cfg, genome) -> str:
    """Mean distance on both engines over the same re-trials; agreement within 3 standard
    errors of the difference (`analysis.agree`)."""
    e = analysis.engine_comparison(cfg, genome, engines=("mjx", "native"))
    return (f" {e['mjx']['mean']:.3f} / {e['native']['mean']:.3f} | "
            f"{'yes' if analysis.agree(e['mjx'], e['native']) else 'no'} |")


def _gait(cfg, genome) -> str:
    """The champion's unperturbed trial on the C engine: gait classes, per-foot duty, and how
    low the torso is carried (its centre below 0.05 m puts the 0.08 m tall box's belly within
    1 cm of a level floor)."""
    traj = replay.replay(cfg, genome, engine="native")
    g = analysis.gait_of(traj, cfg.leg_scale)
    duty = traj.contacts.mean(axis=0)
    z = traj.qpos[:, 2]
    return (f" {g['feet']}; {g['legs']} | {', '.join(f'{x:.2f}' for x in duty)} | "
            f"{z.mean():.3f} | {np.mean(z < 0.05):.2f} |")


if __name__ == "__main__":
    main()
