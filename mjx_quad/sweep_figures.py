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


def _numeric_axis(sr: SweepResult) -> str | None:
    """The single numeric grid field, if there is one (else points are categories)."""
    numeric = [k for k, v in sr.grid.items() if all(isinstance(x, (int, float)) for x in v)]
    return numeric[0] if len(sr.grid) == 1 and numeric else None


def final_fitness_figure(sr: SweepResult, path) -> Path:
    stats = sr.point_stats()
    axis = _numeric_axis(sr)
    x = [s[axis] for s in stats] if axis else list(range(len(stats)))
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    retrial = {"walk": "best walker, re-trial distance (m)",
               "turn": "best turner, re-trial turn as commanded (rad)",
               "steer": "best steerer, re-trial along the bearing (m)"}.get(
        sr.base.task, "best stander, forward drift over re-trials (m)")
    for ax, key, label in ((axes[0], "fitness", fitness_label(sr.base.task, "final best")),
                           (axes[1], "retrial_distance", retrial)):
        ax.errorbar(x, [s[f"{key}_mean"] for s in stats], yerr=[s[f"{key}_ci95"] for s in stats],
                    fmt="o-", capsize=4)
        for p in range(len(stats)):
            vals = [run_value(r, key) for r in sr.runs_of(p)]
            ax.scatter([x[p]] * len(vals), vals, s=8, alpha=0.35, color="gray")
        ax.set_ylabel(label)
        ax.set_xlabel(AXIS_LABELS.get(axis, axis) if axis else "point")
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
