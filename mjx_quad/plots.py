"""Pictures of a result (matplotlib, Agg backend; each function returns a Figure and writes a PNG
when given a path). Paper sections: "Evolution of Walking" (Figure 4 traces, the period
experiment, the founder effect) and the gait figures.
"""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mjx_quad.config import RHYTHM_GENES  # noqa: E402

LEG_NAMES = ("front left", "front right", "rear left", "rear right")


def _save(fig, path):
    """Write `fig` to `path`, if given, and then release it from pyplot, so that analysing many
    results in one process does not pile up open figures; the returned figure still displays
    and saves."""
    if path is not None:
        fig.savefig(os.fspath(path), dpi=110, bbox_inches="tight")
        plt.close(fig)
    return fig


def footfall(traj, path=None, seconds: float | None = 4.0, title: str = ""):
    """Which foot (and which shin) is on the ground when: one row per leg, the last `seconds`."""
    t, c, s = traj.time, traj.contacts, traj.shin_contacts
    if seconds is not None:
        keep = t >= t[-1] - seconds
        t, c, s = t[keep], c[keep], s[keep]
    dt = t[1] - t[0] if len(t) > 1 else 1.0
    fig, ax = plt.subplots(figsize=(9, 2.6))
    for j in range(4):
        y = 3 - j
        for mask, color, h in ((c[:, j], "black", 0.7), (s[:, j] & ~c[:, j], "tab:orange", 0.35)):
            on = np.flatnonzero(mask)
            if len(on):
                ax.broken_barh([(t[i], dt) for i in on], (y - h / 2, h), color=color, lw=0)
    ax.set_yticks(range(4), LEG_NAMES[::-1])
    ax.set_xlabel("time (s)")
    ax.set_title(title or "footfalls (black: foot on the floor, orange: only the shin)")
    ax.set_xlim(t[0], t[-1] + dt)
    return _save(fig, path)


def neural_traces(traj, cfg, path=None, seconds: float = 3.0):
    """Figure 4 of the paper: oscillator input, network outputs (hip, knee) and joint angles of
    the front-left and rear-left legs over the last `seconds`, so the lag can be seen."""
    keep = traj.time >= traj.time[-1] - seconds
    t = traj.time[keep]
    out = traj.outputs[keep]
    fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    neural = cfg.rhythm == "neural"
    for ax, leg in zip(axes, (0, 2)):
        if neural:   # no imposed wave: the CPG's own rhythm, its first hidden unit
            ax.plot(t, traj.osc[keep, leg], color="black", lw=1.2, label="hidden unit 1")
        else:
            ax.step(t, traj.osc[keep, leg], where="post", color="black", lw=1.2,
                    label="oscillator")
        hip_out, knee_out = leg_outputs(out, cfg.symmetry, leg)
        ax.plot(t, hip_out, color="tab:blue", label="hip output")
        ax.plot(t, knee_out, color="tab:green", label="knee output")
        ax.plot(t, traj.joint_pos[keep, 2 * leg], "--", color="tab:blue", label="hip angle (rad)")
        ax.plot(t, traj.joint_pos[keep, 2 * leg + 1], "--", color="tab:green",
                label="knee angle (rad)")
        ax.set_ylabel(f"{LEG_NAMES[leg]}\nsignal (-1..1), angle (rad)")
        ax.axhline(0, color="grey", lw=0.5)
    axes[0].legend(loc="upper right", fontsize=7, ncol=5)
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title("neural traces of the neural CPG: its first hidden unit, outputs, angles"
                      if neural else
                      "neural traces (paper Figure 4): outputs lag the oscillator, angles lag more")
    return _save(fig, path)


def leg_outputs(outputs, symmetry: str, leg: int):
    """The (hip, knee) output series of `leg` from a trajectory's recorded network outputs:
    (T, 4, 2) for two networks, (T, 8) for one net, (T, 4) when the pairs share outputs."""
    if symmetry == "two_networks":
        return outputs[:, leg, 0], outputs[:, leg, 1]
    idx = (0, 1, 0, 1, 2, 3, 2, 3) if symmetry == "shared_outputs" else tuple(range(8))
    return outputs[:, idx[2 * leg]], outputs[:, idx[2 * leg + 1]]


def lag_stats(traj, symmetry: str, leg: int = 0) -> dict[str, float]:
    """Median delay (s) from each sign change of `leg`'s rhythm (the oscillator, or the neural
    CPG's first hidden unit) to the next sign change of its hip output and of its hip velocity
    (the leg reversing), over the second half of the trial."""
    half = len(traj.time) // 2
    t = traj.time[half:]
    osc = traj.osc[half:, leg]
    out = leg_outputs(traj.outputs[half:], symmetry, leg)[0]
    vel = traj.joint_vel[half:, 2 * leg]
    switches = np.flatnonzero(np.diff(np.sign(osc)) != 0) + 1

    def delay(x):
        flips = np.flatnonzero(np.diff(np.sign(x)) != 0) + 1
        d = [t[flips[np.searchsorted(flips, i)]] - t[i] for i in switches
             if np.searchsorted(flips, i) < len(flips)]
        return float(np.median(d)) if d else float("nan")

    return {"output_lag_s": delay(out), "hip_reversal_lag_s": delay(vel)}


def progress_label(unit: str = "m") -> str:
    """The axis label of a task's progress: metres walked forward, or radians turned as asked."""
    return "forward distance (m)" if unit == "m" else f"turned as commanded ({unit})"


def _experiment(x, distances, color, label):
    """A figure of distance (len(x), n re-trials) against an experiment's variable: the
    min..max band over the re-trials and their mean."""
    d = np.asarray(distances)
    fig, ax = plt.subplots(figsize=(6, 3.8))
    ax.fill_between(x, d.min(axis=1), d.max(axis=1), color=color, alpha=0.2,
                    label="min..max over re-trials")
    ax.plot(x, d.mean(axis=1), "o-", color=color, label=label)
    return fig, ax


def period_experiment(factors, distances, path=None, unit="m", gene="period"):
    """Distance against the scale of the period gene, or of `gene` (the neural rhythm's tau),
    (mean and spread over re-trials)."""
    fig, ax = _experiment(factors, distances, "tab:blue", "mean")
    ax.axvline(1.0, color="grey", ls=":")
    ax.axhline(0.0, color="black", lw=0.5)
    ax.set_xscale("log", base=2)
    ax.set_xticks(factors, [f"{f:g}" for f in np.round(factors, 2)])
    ax.set_xlabel(f"{gene} gene x factor")
    ax.set_ylabel(progress_label(unit))
    ax.set_title("oscillator-period perturbation" if gene == "period"
                 else f"time-scale ({gene}) perturbation")
    ax.legend(fontsize=8)
    return _save(fig, path)


def carpet_experiment(frictions, distances, at, floor_friction, own=None, path=None, unit="m"):
    """Distance against the friction of a carpet from x = `at` on (mean and spread over
    re-trials), with the walker's distance on its own floor and the carpet's start marked."""
    fig, ax = _experiment(frictions, distances, "tab:brown", "mean, carpet")
    if own is not None:
        ax.axhline(float(np.mean(own)), color="tab:blue", ls="--",
                   label=f"mean, no carpet (floor {floor_friction:g})")
    if unit == "m":   # the carpet's start as a distance walked
        ax.axhline(at, color="grey", ls=":", label=f"carpet starts ({at:.2f} m)")
    if floor_friction > 0:                      # the axis is logarithmic
        ax.axvline(floor_friction, color="tab:blue", ls=":", lw=0.8)
    ax.set_xscale("log")
    ax.set_xticks(frictions, [f"{f:g}" for f in frictions])
    ax.minorticks_off()
    ax.set_xlabel("carpet friction coefficient")
    ax.set_ylabel(progress_label(unit))
    ax.set_title("floor, then carpet: a change of terrain")
    ax.legend(fontsize=8)
    return _save(fig, path)


def rough_experiment(heights, distances, flat=None, evolved_on=None, path=None, unit="m"):
    """Distance against the bump height of rough ground (mean and spread over re-trials), with
    the walker's distance on the flat floor and the height it evolved on, if any, marked."""
    fig, ax = _experiment(heights, distances, "tab:olive", "mean, rough ground")
    if flat is not None:
        ax.axhline(float(np.mean(flat)), color="tab:blue", ls="--", label="mean, flat floor")
    if evolved_on is not None:
        ax.axvline(evolved_on, color="grey", ls=":", label=f"evolved on {evolved_on:g} m")
    ax.set_xlabel("largest bump height (m)")
    ax.set_ylabel(progress_label(unit))
    ax.set_title("rough ground: a new terrain each re-trial")
    ax.legend(fontsize=8)
    return _save(fig, path)


def gene_drift(best_genome_history, path=None, rhythm: str = "square"):
    """The best genome of each generation, gene by gene (weights as colours; the period and the
    two phase offsets below, or the neural rhythm's tau and couplings): few founders, then small
    changes (the paper's founder effect)."""
    h = np.asarray(best_genome_history)
    neural = rhythm == "neural"
    names = RHYTHM_GENES[rhythm]
    gens = np.arange(len(h))
    fig, (ax0, ax1, ax2) = plt.subplots(3, 1, figsize=(8, 6.5), sharex=True,
                                        gridspec_kw={"height_ratios": [2, 1, 1]})
    im = ax0.imshow(h[:, :-3].T, aspect="auto", cmap="coolwarm", interpolation="nearest",
                    vmin=-np.abs(h[:, :-3]).max(), vmax=np.abs(h[:, :-3]).max(),
                    extent=(-0.5, len(h) - 0.5, h.shape[1] - 3.5, -0.5))
    # an inset colour bar takes no width from the panel, so the three panels line up
    fig.colorbar(im, cax=ax0.inset_axes([1.02, 0.0, 0.025, 1.0]), label="weight")
    ax0.set_ylabel("weight gene")
    ax0.set_title("gene drift of the best genome of each generation")
    ax1.plot(gens, h[:, -3], "o-", ms=3, color="tab:red")
    ax1.set_ylabel(f"{names[0]} (s)")
    for k, color in ((1, "tab:green"), (2, "tab:purple")):
        # offsets wrap at 1: unwrapped, a drift across 0 is a line, not a jump of 1
        v = h[:, -3 + k] if neural else np.unwrap(h[:, -3 + k], period=1.0)
        ax2.plot(gens, v, "o-", ms=3, color=color, label=names[k])
    ax2.set_ylabel("coupling weight" if neural else "offset (periods,\nunwrapped)")
    ax2.set_xlabel("generation")
    ax2.legend(fontsize=8, ncol=2)
    return _save(fig, path)


def legs(series: dict, choices, path=None, shares=None):
    """Co-evolved legs: the leg scale the best genome of each generation chose, for each run
    (label -> scales by generation), drawn a little apart where they coincide; with `shares`
    ((generations, K), `morphology.shares_by_generation`), a second panel of the population's
    share on each choice's legs, stacked."""
    from matplotlib.ticker import MaxNLocator
    rows = 1 if shares is None else 2
    fig, axes = plt.subplots(rows, 1, figsize=(6, 2.8 * rows), squeeze=False, sharex=True)
    ax = axes[0][0]
    step = 0.02 * (max(choices) - min(choices))
    for k, (label, scales) in enumerate(series.items()):
        shift = (k - (len(series) - 1) / 2) * step
        ax.step(np.arange(len(scales)), np.asarray(scales) + shift, where="mid", label=label)
    if len(series) > 1:
        ax.legend(fontsize=8)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_yticks(list(choices))
    ax.set_ylim(min(choices) - 0.1, max(choices) + 0.1)
    ax.set_ylabel("legs (x the asset's)")
    ax.set_title("the legs of the best genome of each generation")
    if shares is not None:
        ax = axes[1][0]
        shares = np.asarray(shares)
        ax.stackplot(np.arange(len(shares)), shares.T, labels=[f"{k:g}x" for k in choices],
                     step="mid", alpha=0.85)
        ax.set_ylim(0, 1)
        ax.set_ylabel("share of the population")
        ax.set_title("the legs of the whole population")
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), title="legs")
    axes[-1][0].set_xlabel("generation")
    return _save(fig, path)


def fitness(history, path=None):
    """Best, mean and best-so-far fitness over generations."""
    fig, ax = plt.subplots(figsize=(6, 3.8))
    g = np.arange(len(history["best"]))
    ax.plot(g, history["best_so_far"], color="black", label="best so far")
    ax.plot(g, history["best"], color="tab:blue", label="best of generation")
    ax.plot(g, history["mean"], color="tab:orange", label="mean")
    ax.set_xlabel("generation")
    ax.set_ylabel("fitness")
    ax.legend(fontsize=8)
    ax.set_title("fitness over generations")
    return _save(fig, path)


def fragility(groups: dict[str, np.ndarray], path=None, recorded: float | None = None,
              unit="m"):
    """Histograms of distance over perturbed re-trials, one panel per kind of perturbation."""
    fig, axes = plt.subplots(1, len(groups), figsize=(4 * len(groups), 3.4), squeeze=False)
    for ax, (name, d) in zip(axes[0], groups.items()):
        d = np.asarray(d).ravel()
        ax.hist(d, bins=min(20, max(5, len(d) // 3)), color="tab:blue", alpha=0.8)
        ax.axvline(d.mean(), color="black", label=f"mean {d.mean():.2f} {unit}")
        if recorded is not None:
            ax.axvline(recorded, color="tab:red", ls="--",
                       label=f"evolved trial {recorded:.2f} {unit}")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel(progress_label(unit))
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel("re-trials")
    return _save(fig, path)


def engines(groups: dict[str, np.ndarray], path=None, unit="m"):
    """Distance over the same perturbed re-trials on each engine (box plots)."""
    fig, ax = plt.subplots(figsize=(6, 3.6))
    names = list(groups)
    ax.boxplot([np.asarray(groups[n]) for n in names], showmeans=True)
    ax.set_xticks(range(1, len(names) + 1), names)
    ax.set_ylabel(progress_label(unit))
    ax.set_title("engines over the same perturbed re-trials")
    return _save(fig, path)


def turn_paths(trajs: dict, path=None):
    """The torso's path seen from above in trials of each command (name -> Trajectory), with its
    heading at the end: does the walker turn the way it is asked? A steer trial's bearing is
    drawn as a dotted line from the start, and its label gives the distance along it."""
    fig, ax = plt.subplots(figsize=(5.5, 5.0))
    for (name, t), color in zip(trajs.items(), ("tab:blue", "tab:red", "tab:green")):
        xy = np.concatenate([t.torso_pos[:, :2], t.final_qpos[None, :2]])
        label = f"{name}: turned {np.degrees(t.turn):+.0f} deg"
        if t.bearing is not None:
            label += (f", progress {t.distance:+.2f} m, facing {t.mean_facing:.2f}"
                      if t.facing else f", {t.distance:+.2f} m along the bearing")
            reach = max(1.0, float(np.abs(xy).max()))
            b = t.steer * t.bearing
            ax.plot([0, reach * np.cos(b)], [0, reach * np.sin(b)], ":", color=color, lw=1)
        ax.plot(xy[:, 0], xy[:, 1], color=color, label=label)
        h = t.heading[-1]
        ax.annotate("", xy=xy[-1] + 0.15 * np.array([np.cos(h), np.sin(h)]), xytext=xy[-1],
                    arrowprops={"arrowstyle": "->", "color": color})
    ax.plot(0, 0, "ko", ms=4, label="start (facing +x)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m), left is +")
    steer = any(t.bearing is not None for t in trajs.values())
    ax.set_title("walking towards a commanded bearing: the torso's path" if steer
                 else "turning on command: the torso's path")
    ax.legend(fontsize=8)
    return _save(fig, path)


__all__ = ["footfall", "neural_traces", "leg_outputs", "lag_stats", "period_experiment",
           "carpet_experiment", "rough_experiment", "gene_drift", "fitness", "fragility", "engines",
           "progress_label", "turn_paths"]
