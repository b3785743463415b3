"""Transfer across a sweep's values: each point's champions re-tried at every value of one swept
field, the others kept. The paper could not test whether a walker evolved on one slope walks on
another ("walkers that are evolved on a particular slope do not necessarily perform well on
alternate slopes"); this measures it, for pitch or any other field a sweep varies.

Every champion gets the same `n` perturbed re-trials (joint angles and velocities N(0,
`Config.retrial_angle`), one key for all) at each value, on the C engine by default. A cell is
the mean progress over a source point's champions and their re-trials.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import numpy as np

from mjx_quad import analysis, replay
from mjx_quad.sweep_result import SweepResult

KEY = 7919   # the re-trials' key: the same perturbations for every champion and value


def transfer(sr: SweepResult, field: str, n: int = 4, engine: str = "native",
             progress=None) -> tuple[list, np.ndarray]:
    """(target values, matrix (points, values)): the mean re-trial progress of each point's
    champions with `field` set to each of the sweep's values of it."""
    if field not in sr.grid:
        raise ValueError(f"{field!r} is not a field this sweep varies: one of {sorted(sr.grid)}")
    if not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    replay.check_engine(engine)
    values = list(sr.grid[field])
    out = np.zeros((len(sr.points), len(values)))
    for p in range(len(sr.points)):
        runs = sr.runs_of(p)
        for j, v in enumerate(values):
            cells = []
            for r in runs:
                cfg = dataclasses.replace(r.config, **{field: v})
                pert = analysis.perturbations(jax.random.PRNGKey(KEY), n, cfg.retrial_angle)
                cells.append(replay.distances(cfg, r.best_genome, pert, engine=engine)[0])
            out[p, j] = float(np.mean(cells))
        if progress:
            progress(f"point {p + 1}/{len(sr.points)} ({sr.point_label(p)}): "
                     + " ".join(f"{x:+.2f}" for x in out[p]))
    return values, out


def write_csv(sr: SweepResult, field: str, values, matrix, path) -> Path:
    path = Path(path)
    lines = [",".join(["point", *(f"{field}={v}" for v in values)])]
    lines += [",".join([f'"{sr.point_label(p)}"', *(f"{x:.6g}" for x in row)])
              for p, row in enumerate(matrix)]
    path.write_text("\n".join(lines) + "\n")
    return path


def figure(sr: SweepResult, field: str, values, matrix, path) -> Path:
    """A heat map: source points down, target values across, each cell's mean progress; the
    best cell of each column framed."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(1.2 * len(values) + 3, 0.45 * len(matrix) + 1.8))
    im = ax.imshow(matrix, cmap="viridis", aspect="auto")
    for (i, j), x in np.ndenumerate(matrix):
        ax.text(j, i, f"{x:.2f}", ha="center", va="center", fontsize=7,
                color="white" if x < matrix.mean() else "black")
    for j, i in enumerate(matrix.argmax(0)):   # each value's best champions, framed
        ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, color="red", lw=1.5))
    ax.set_xticks(range(len(values)), [str(v) for v in values])
    ax.set_yticks(range(len(matrix)), [sr.point_label(p) for p in range(len(matrix))], fontsize=7)
    ax.set_xlabel(f"{field} of the re-trials")
    ax.set_ylabel("champions evolved at")
    fig.colorbar(im, ax=ax, label="mean re-trial progress")
    ax.set_title(f"{sr.name}: champions re-tried at each {field}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)
