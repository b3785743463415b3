"""Transfer across a sweep's values: each point's champions re-tried at every value of one swept
field, the others kept. The paper could not test whether a walker evolved on one slope walks on
another ("walkers that are evolved on a particular slope do not necessarily perform well on
alternate slopes"); this measures it, for pitch or any other field a sweep varies.

Every champion gets the same `n` perturbed re-trials (joint angles and velocities N(0,
`Config.retrial_angle`), one key for all) at each value. A cell is the mean progress over a
source point's champions and their re-trials. On the C engine (the default) the pairs whose
configs differ only in their seed are replayed in lockstep, up to `NATIVE_TRIALS` trials at a
time with one policy call a step for all (the same numbers as one champion at a time, 3.3x
faster on two CPU cores); on MJX every (champion, value) pair is one run of the sweep's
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
NATIVE_TRIALS = 64  # C-engine trials in one lockstep replay (2 cores: 6,400 robot-steps/s at 4,
                    # 28,900 at 48, 25,300 at 192)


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
    cfgs = {(i, j): dataclasses.replace(r.config, **{field: v})   # each champion at each value
            for i, r in enumerate(sr.results) for j, v in enumerate(values)}
    for (i, j), cfg in cfgs.items():
        if cfg.genome_size != sr.results[i].config.genome_size:
            raise ValueError(f"{field} changes the genome's size ({field}={values[j]!r}): a "
                             "champion of one value cannot run at another")
    cells = (_batched_means(sr, cfgs, n) if engine == "mjx"
             else _replayed_means(sr, cfgs, n, progress))
    out = np.zeros((len(sr.points), len(values)))
    for p in range(len(sr.points)):
        runs = [i for i, q in enumerate(sr.point_of_run) if q == p]
        out[p] = [np.mean([cells[i, j] for i in runs]) for j in range(len(values))]
        if progress:
            progress(f"point {p + 1}/{len(sr.points)} ({sr.point_label(p)}): "
                     + " ".join(f"{x:+.2f}" for x in out[p]))
    return values, out


def _replayed_means(sr: SweepResult, cfgs: dict, n: int, progress=None) -> dict:
    """{(run, value index): mean progress}: each champion replayed at each value on the C engine,
    over the `n` perturbations of `KEY`. Pairs whose configs (legs resolved) differ only in the
    seed share lockstep replays of up to `NATIVE_TRIALS` trials; a trial's numbers do not depend
    on the others beside it (each has its own MjData, and the policy is elementwise per robot)."""
    items = [(pair, cfg, sr.results[pair[0]].best_genome) for pair, cfg in cfgs.items()]
    done, out, perts = 0, {}, {}
    for cfg, part in replay.lockstep_slices(items, max(1, NATIVE_TRIALS // n)):
        if cfg.retrial_angle not in perts:
            perts[cfg.retrial_angle] = analysis.perturbations(jax.random.PRNGKey(KEY), n,
                                                              cfg.retrial_angle)
        genomes = np.repeat(np.stack([g for _, g in part]), n, axis=0)
        pert = jax.tree_util.tree_map(   # champion-major: trial k * n + r has perturbation r
            lambda a: np.tile(a, (len(part),) + (1,) * (np.ndim(a) - 1)), perts[cfg.retrial_angle])
        d, _ = replay.distances(cfg, genomes, pert, engine="native")
        for k, (pair, _) in enumerate(part):
            out[pair] = float(np.mean(d[k * n:(k + 1) * n]))
        done += len(part)
        if progress:
            progress(f"replayed {done}/{len(cfgs)} champion-values")
    return out


def _batched_means(sr: SweepResult, cfgs: dict, n: int) -> dict:
    """{(run, value index): mean progress} by the sweep's vmapped re-trial program, each
    (champion, value) pair a run of it. Pairs whose configs share a program (the values of an
    array field do) go in the same calls, in slices of one size (the last padded) so that each
    program compiles once."""
    from mjx_quad import sweep as sweep_mod
    groups: dict = {}
    for pair, cfg in cfgs.items():
        groups.setdefault(sweep_mod.program_key(cfg), []).append(pair)
    out = {}
    size = max(1, MAX_TRIALS // n)
    for key, members in groups.items():
        run = sweep_mod._retrial_program(dataclasses.replace(key, retrials=n))
        for s in range(0, len(members), size):
            part = members[s:s + size]
            padded = part + [part[-1]] * (min(size, len(members)) - len(part))
            genomes = np.stack([np.asarray(sr.results[i].best_genome, np.float32)
                                for i, _ in padded])
            keys = jnp.stack([jax.random.PRNGKey(KEY)] * len(padded))
            d = jax.device_get(run(*sweep_mod._retrial_inputs([cfgs[p] for p in padded],
                                                               genomes, keys)).distance)
            for pair, row in zip(part, np.asarray(d)):
                out[pair] = float(np.mean(row))
    return out


def write_csv(sr: SweepResult, field: str, values, matrix, path) -> Path:
    path = Path(path)
    lines = [",".join(["point", *(f"{field}={v}" for v in values)])]
    lines += [",".join([f'"{sr.point_label(p)}"', *(f"{x:.6g}" for x in row)])
              for p, row in enumerate(matrix)]
    path.write_text("\n".join(lines) + "\n")
    return path


def panels(sr: SweepResult, field: str) -> list[tuple[str, list[int]]]:
    """(label, points) for each combination of the sweep's other fields (one panel of the heat
    map each: a column's best is only meaningful among points that share them)."""
    out: dict = {}
    for p, point in enumerate(sr.points):
        rest = ", ".join(f"{k}={v}" for k, v in point.items() if k != field)
        out.setdefault(rest, []).append(p)
    return list(out.items())


def figure(sr: SweepResult, field: str, values, matrix, path) -> Path:
    """A heat map: source points down, target values across, each cell's mean progress; the
    best cell of each column framed. With other swept fields, one panel (its own colour scale
    and framing) for each combination of them."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    groups = panels(sr, field)
    rows = [len(points) for _, points in groups]
    fig, axes = plt.subplots(len(groups), 1, squeeze=False,
                             figsize=(1.2 * len(values) + 3, 0.45 * sum(rows) + 1.5 * len(groups)),
                             gridspec_kw={"height_ratios": rows})
    for ax, (rest, points) in zip(axes[:, 0], groups):
        m = np.asarray(matrix)[points]
        im = ax.imshow(m, cmap="viridis", aspect="auto")
        for (i, j), x in np.ndenumerate(m):
            ax.text(j, i, f"{x:.2f}", ha="center", va="center", fontsize=7,
                    color="white" if x < m.mean() else "black")
        for j, i in enumerate(m.argmax(0)):   # each value's best champions, framed
            ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, color="red", lw=1.5))
        ax.set_xticks(range(len(values)), [str(v) for v in values])
        ax.set_yticks(range(len(points)), [f"{field}={sr.points[p][field]}" if len(groups) > 1
                                           else sr.point_label(p) for p in points], fontsize=7)
        ax.set_ylabel("champions evolved at")
        fig.colorbar(im, ax=ax, label="mean re-trial progress")
        ax.set_title(f"{sr.name}: champions re-tried at each {field}" + (f" ({rest})" if rest else ""))
    axes[-1, 0].set_xlabel(f"{field} of the re-trials")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)
