"""Figures of a sweep (PNG): final fitness against the swept parameter with 95% confidence
intervals (the paper's Figures 5 and 6, with the error bars Figure 6 lacked), and fitness over
generations with a 95% CI band per point."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mjx_quad.sweep_result import SweepResult, mean_ci95, run_value  # noqa: E402

AXIS_LABELS = {"friction": "floor friction coefficient",
               "pitch": "floor pitch (rise over run; > 0 uphill)",
               "joint_strength": "joint strength (N m)",
               "carpet_friction": "carpet friction coefficient (past Config.carpet_at)",
               "rough_height": "rough ground: largest bump height (m)",
               "max_joint_speed": "joint speed at output 1 (rad/s)",
               "trial_seconds": "trial length (s)",
               "bearing": "bearing to the commanded side (rad)"}


def fitness_label(task: str, what: str) -> str:
    """`what` fitness with its unit: the squared forward distance, turn or distance along the
    bearing, or the standing fraction."""
    unit = {"walk": "m², forward distance squared",
            "turn": "rad², turn as commanded squared",
            "steer": "m², along the bearing squared"}.get(task, "0 folded, 1 standing")
    return f"{what} fitness ({unit})"


def _is_numeric(values) -> bool:
    return all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in values)


def _axes_of(sr: SweepResult) -> tuple[str | None, str | None]:
    """(x axis, series): a one-field numeric grid is drawn over its values; a two-field grid with
    a numeric field over that field's values, one line a value of the other; else (None, None),
    and points are categories."""
    keys = list(sr.grid)
    numeric = [k for k in keys if _is_numeric(sr.grid[k])]
    if len(keys) == 1 and numeric:
        return numeric[0], None
    if len(keys) == 2 and numeric:
        x = numeric[0]
        return x, next(k for k in keys if k != x)
    return None, None


def final_fitness_figure(sr: SweepResult, path) -> Path:
    stats = sr.point_stats()
    axis, series = _axes_of(sr)
    groups = ([[p for p, pt in enumerate(sr.points) if pt[series] == v] for v in sr.grid[series]]
              if series else [list(range(len(stats)))])
    x = [s[axis] for s in stats] if axis else list(range(len(stats)))
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    retrial = {"walk": "best walker, re-trial distance (m)",
               "turn": "best turner, re-trial turn as commanded (rad)",
               "steer": "best steerer, re-trial along the bearing (m)"}.get(
        sr.base.task, "best stander, forward drift over re-trials (m)")
    for ax, key, label in ((axes[0], "fitness", fitness_label(sr.base.task, "final best")),
                           (axes[1], "retrial_distance", retrial)):
        for g, points in enumerate(groups):
            name = f"{series}={sr.grid[series][g]}" if series else None
            line = ax.errorbar([x[p] for p in points], [stats[p][f"{key}_mean"] for p in points],
                               yerr=[stats[p][f"{key}_ci95"] for p in points], fmt="o-",
                               capsize=4, label=name)
            for p in points:
                vals = [run_value(r, key) for r in sr.runs_of(p)]
                ax.scatter([x[p]] * len(vals), vals, s=8, alpha=0.35,
                           color=line[0].get_color() if series else "gray")
        ax.set_ylabel(label)
        means = np.abs([s[f"{key}_mean"] for s in stats])
        typical = float(np.median(means))
        if typical > 0 and means.max() > 50 * typical:   # one point dwarfs the rest
            ax.set_yscale("symlog", linthresh=typical)
        ax.set_xlabel(AXIS_LABELS.get(axis, axis) if axis else "point")
        if series:
            ax.legend(fontsize=8)
        if not axis:
            ax.set_xticks(x, [sr.point_label(p) for p in range(len(stats))], rotation=20, fontsize=7)
    n = len(sr.seeds)
    fig.suptitle(f"{sr.name}: mean and 95% CI over {n} seeds a point" if n > 1
                 else f"{sr.name}: one seed a point (no confidence interval)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def curves_figure(sr: SweepResult, path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for p in range(len(sr.points)):
        runs = sr.runs_of(p)
        curves = np.stack([r.history["best_so_far"] for r in runs])   # (seeds, generations)
        stats = [mean_ci95(curves[:, g]) for g in range(curves.shape[1])]
        m = np.array([s[0] for s in stats])
        ci = np.array([s[1] for s in stats])
        gens = np.arange(len(m))   # generation 0 first, as history.csv counts
        ax.plot(gens, m, label=sr.point_label(p))
        ax.fill_between(gens, m - ci, m + ci, alpha=0.2)
    ax.set_xlabel("generation")
    ax.set_ylabel(fitness_label(sr.base.task, "best-so-far"))
    ax.set_title(f"{sr.name}: fitness over generations (95% CI bands)" if len(sr.seeds) > 1
                 else f"{sr.name}: fitness over generations (one seed: no CI)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def write_figures(sr: SweepResult, directory) -> list[Path]:
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    return [final_fitness_figure(sr, d / "final_fitness.png"), curves_figure(sr, d / "curves.png")]
