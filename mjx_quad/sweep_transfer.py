"""Transfer across a sweep's values: each point's champions re-tried at every value of one swept
field, the others kept. The paper could not test whether a walker evolved on one slope walks on
another ("walkers that are evolved on a particular slope do not necessarily perform well on
alternate slopes"); this measures it, for pitch or any other field a sweep varies.

Every champion gets the same `n` perturbed re-trials (joint angles and velocities N(0,
`Config.retrial_angle`), one key for all) at each value. A cell is the mean progress over a
source point's champions and their re-trials. On the C engine (the default) each champion and
value is replayed on its own; on MJX every (champion, value) pair is one run of the sweep's
vmapped re-trial program, so a whole sweep's transfer is a few batched calls, the way a GPU
wants it.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mjx_quad import analysis, replay
from mjx_quad.sweep_result import SweepResult

KEY = 7919   # the re-trials' key: the same perturbations for every champion and value
MAX_TRIALS = 4096   # robots in one call of the batched MJX program


def transfer(sr: SweepResult, field: str, n: int = 4, engine: str = "native",
             progress=None) -> tuple[list, np.ndarray]:
    """(target values, matrix (points, values)): the mean re-trial progress of each point's
    champions with `field` set to each of the sweep's values of it."""
    if field not in sr.grid:
        raise ValueError(f"{field!r} is not a field this sweep varies: one of {sorted(sr.grid)}")
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    replay.check_engine(engine)
    values = list(sr.grid[field])
    for r in sr.results:
        for v in values:
            if dataclasses.replace(r.config, **{field: v}).genome_size != r.config.genome_size:
                raise ValueError(f"{field} changes the genome's size ({field}={v!r}): a champion "
                                 "of one value cannot run at another")
    batched = _batched_means(sr, field, values, n) if engine == "mjx" else None
    out = np.zeros((len(sr.points), len(values)))
    for p in range(len(sr.points)):
        runs = [i for i, q in enumerate(sr.point_of_run) if q == p]
        for j, v in enumerate(values):
            if batched is not None:
                out[p, j] = float(np.mean([batched[i, j] for i in runs]))
                continue
            cells = []
            for r in (sr.results[i] for i in runs):
                cfg = dataclasses.replace(r.config, **{field: v})
                pert = analysis.perturbations(jax.random.PRNGKey(KEY), n, cfg.retrial_angle)
                cells.append(replay.distances(cfg, r.best_genome, pert, engine=engine)[0])
            out[p, j] = float(np.mean(cells))
        if progress:
            progress(f"point {p + 1}/{len(sr.points)} ({sr.point_label(p)}): "
                     + " ".join(f"{x:+.2f}" for x in out[p]))
    return values, out


def _batched_means(sr: SweepResult, field: str, values: list, n: int) -> np.ndarray:
    """(runs, values): each run's champion's mean progress over `n` re-trials at each value, by
    the sweep's vmapped re-trial program, each (champion, value) pair a run of it. Pairs whose
    configs share a program (the values of an array field do) go in the same calls, in slices
    of one size (the last padded) so that each program compiles once."""
    from mjx_quad import sweep as sweep_mod
    pairs = [(i, j) for i in range(len(sr.results)) for j in range(len(values))]
    cfgs = {pair: dataclasses.replace(sr.results[pair[0]].config, **{field: values[pair[1]]})
            for pair in pairs}
    groups: dict = {}
    for pair in pairs:
        groups.setdefault(sweep_mod.program_key(cfgs[pair]), []).append(pair)
    out = np.zeros((len(sr.results), len(values)))
    size = max(1, MAX_TRIALS // n)
    for key, members in groups.items():
        base = dataclasses.replace(key, retrials=n)
        run = sweep_mod._retrial_program(base)
        for s in range(0, len(members), size):
            part = members[s:s + size]
            padded = part + [part[-1]] * (min(size, len(members)) - len(part))
            genomes = np.stack([np.asarray(sr.results[i].best_genome, np.float32)
                                for i, _ in padded])
            keys = jnp.stack([jax.random.PRNGKey(KEY)] * len(padded))
            d = jax.device_get(run(*sweep_mod._retrial_inputs([cfgs[p] for p in padded],
                                                               genomes, keys)).distance)
            for (i, j), row in zip(part, np.asarray(d)):
                out[i, j] = float(np.mean(row))
    return out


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
