"""A sweep's results: per-run Results plus the grid, with statistics over seeds (mean and 95%
confidence interval, as in the paper's Figure 5), saved as one directory:

  sweep.json          name, base config, grid, seeds, which point each run belongs to
  summary.csv         one row per run: point values, seed, final fitness, re-trial distance
                      (0 for a run that found no stable genome: best_generation -1)
  points.csv          one row per point: mean and 95% CI over seeds, plateau generation
  runs/NNNN/          each run's Result directory (Result.load reads it)
  *.png               figures (mjx_quad.sweep_figures)
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from mjx_quad.config import Config
from mjx_quad.result import Result, ResultError, write_atomic

# two-sided 95% Student t quantiles t_{0.975, df} for df = 1..30 (above: `_t975`'s expansion)
_T975 = [12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179,
         2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064,
         2.060, 2.056, 2.052, 2.048, 2.045, 2.042]


STAND_SUCCESS = 0.8   # standing fitness that counts as a stable stand (0 folded, 1 standing)


def mean_ci95(x) -> tuple[float, float]:
    """Mean and half-width of its 95% confidence interval (Student t; NaN for one sample: a
    single seed says nothing about the spread)."""
    x = np.asarray(x, float)
    n = len(x)
    if n < 2:
        return float(x.mean()) if n else math.nan, math.nan
    return float(x.mean()), float(_t975(n - 1) * x.std(ddof=1) / math.sqrt(n))


def _t975(df: int) -> float:
    """t_{0.975, df}: the table to df 30, then the Cornish-Fisher expansion about the normal
    quantile (within 1e-4 above df 30: 2.0395 at 31, 2.0086 at 50, 1.9840 at 100)."""
    if df <= 30:
        return _T975[df - 1]
    z = 1.959964
    return (z + (z**3 + z) / (4 * df) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * df**2)
            + (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / (384 * df**3))


def plateau_generation(best_so_far: np.ndarray, fraction: float = 0.95) -> float:
    """First generation whose best-so-far reaches `fraction` of the run's final best; NaN for a
    run whose best stayed at 0 (it has no plateau to reach)."""
    final = best_so_far[-1]
    if final <= 0:
        return math.nan
    return float(np.argmax(best_so_far >= fraction * final))


def run_value(r: Result, key: str) -> float:
    """A run's final best fitness (`key` "fitness"), or its best genome's re-trial distance mean
    ("retrial_distance") or standard deviation ("retrial_std"); 0 for a run that never scored a
    stable genome (`best_generation` -1): it found no walker (its own record keeps a placeholder
    genome of generation 0)."""
    if r.best_generation < 0:
        return 0.0
    return {"fitness": r.best_fitness, "retrial_distance": r.fragility["mean"],
            "retrial_std": r.fragility["std"]}[key]


@dataclasses.dataclass
class SweepResult:
    name: str
    base: Config
    grid: dict[str, list[Any]]
    seeds: list[int]
    points: list[dict[str, Any]]
    point_of_run: list[int]
    results: list[Result]
    wall_s: float = 0.0

    def runs_of(self, point: int) -> list[Result]:
        return [r for r, p in zip(self.results, self.point_of_run) if p == point]

    def point_label(self, point: int) -> str:
        return ", ".join(f"{k}={v}" for k, v in self.points[point].items()) or "base"

    def point_stats(self) -> list[dict[str, Any]]:
        """Per point: final best fitness and re-trial distance, mean and 95% CI over seeds, and
        the mean generation at which runs reached 95% of their final best (over the runs whose
        best rose above 0; NaN when none did). A run that never scored a stable genome counts
        as fitness 0 and distance 0 (`run_value`). With co-evolved legs, also the mean leg scale
        the runs' champions chose."""
        rows = []
        for p, values in enumerate(self.points):
            runs = self.runs_of(p)
            fit_m, fit_ci = mean_ci95([run_value(r, "fitness") for r in runs])
            dist_m, dist_ci = mean_ci95([run_value(r, "retrial_distance") for r in runs])
            plateau = [g for r in runs
                       if not math.isnan(g := plateau_generation(r.history["best_so_far"]))]
            row = {**values, "runs": len(runs), "fitness_mean": fit_m, "fitness_ci95": fit_ci,
                   "retrial_distance_mean": dist_m, "retrial_distance_ci95": dist_ci,
                   "plateau_generation_mean": float(np.mean(plateau)) if plateau else math.nan,
                   "runs_without_stable_genome": sum(r.best_generation < 0 for r in runs)}
            if self.base.task == "stand":
                row["stand_fraction"] = float(np.mean([r.best_fitness >= STAND_SUCCESS for r in runs]))
            if runs and runs[0].config.leg_choices is not None:   # co-evolved legs: the champions'
                from mjx_quad import morphology
                row["legs_mean"] = float(np.mean([morphology.choice(r.config, r.best_genome)
                                                  for r in runs]))
            rows.append(row)
        return rows

    def save(self, path) -> Path:
        path = Path(path)
        (path / "runs").mkdir(parents=True, exist_ok=True)
        meta = {"name": self.name, "base": self.base.to_dict(), "grid": self.grid,
                "seeds": self.seeds, "points": self.points, "point_of_run": self.point_of_run,
                "wall_s": self.wall_s}
        for i, r in enumerate(self.results):
            r.save(path / "runs" / f"{i:04d}")
        rows = [["run", "point", "seed", *self.grid, "best_fitness", "retrial_mean",
                 "retrial_std", "best_generation"]]
        for i, (r, p) in enumerate(zip(self.results, self.point_of_run)):
            vals = [str(self.points[p][k]) for k in self.grid]
            rows.append([str(i), str(p), str(r.config.seed), *vals,
                         *(f"{run_value(r, k):.6g}"
                           for k in ("fitness", "retrial_distance", "retrial_std")),
                         str(r.best_generation)])
        _write_csv(path / "summary.csv", rows)
        stats = self.point_stats()
        cols = list(stats[0]) if stats else []
        _write_csv(path / "points.csv", [cols] + [[str(s[c]) for c in cols] for s in stats])
        write_atomic(path / "sweep.json", json.dumps(meta, indent=2, default=str))
        return path

    @classmethod
    def load(cls, path) -> "SweepResult":
        path = Path(path)
        if not (path / "sweep.json").is_file():
            raise ResultError(f"{path} is not a sweep directory: sweep.json is missing")
        try:
            meta = json.loads((path / "sweep.json").read_text())
            fields = {k: meta[k] for k in ("name", "grid", "seeds", "points", "point_of_run")}
            fields.update(base=Config.from_dict(meta["base"]), wall_s=meta.get("wall_s", 0.0))
            n_runs = len(fields["point_of_run"])
        except (ValueError, KeyError, TypeError, AttributeError) as e:
            raise ResultError(f"cannot read sweep {path}: sweep.json: {e}") from None
        if n_runs and not (path / "runs").is_dir():
            raise ResultError(f"{path} holds a sweep's summary but not its runs (runs/ is missing, "
                              "as in the copies under examples/): use the directory that "
                              "`mjx-quad sweep` wrote")
        results = [Result.load(path / "runs" / f"{i:04d}") for i in range(n_runs)]
        return cls(results=results, **fields)


def _write_csv(path: Path, rows: list[list[str]]) -> None:
    """RFC 4180 CSV: a value holding a comma (a tuple-valued grid field) is quoted."""
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    write_atomic(path, buf.getvalue())
