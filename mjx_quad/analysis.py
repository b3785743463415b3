"""Experiments on an evolved genome and the `analyze` report of a result directory (paper:
"Evolution of Walking": the period experiment and the founder effect; "Future Work": a walker
meeting a change of terrain, floor then carpet, rough ground, and turning on command; README
"Determinism": a walker is judged by its distance over perturbed re-trials, never by one
trajectory). A "distance" is the task's progress (`rollout.Outcome.distance`): metres forward,
or for a turner the radians turned as commanded, alternately left and right over re-trials.

Engines are compared over the *same* perturbed re-trials: their means agree when
|mean_a - mean_b| <= 3 * sqrt(s_a^2 / n + s_b^2 / n) (`agree`), the three-standard-error bound of
a difference of two sample means (a false alarm in about 0.3 % of comparisons of equal engines;
pairing the perturbations only makes the true spread of the difference smaller).
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
import os
from pathlib import Path

import jax
import numpy as np

from mjx_quad import evolution, gait, morphology, plots, replay, rollout
from mjx_quad.config import CARPET_FRICTION, RHYTHM_GENES, ROUGH_HEIGHT, TIMESTEP
from mjx_quad.result import write_atomic

PERIOD_FACTORS = tuple(float(f) for f in np.round(2.0 ** np.linspace(-1, 1, 9), 3))
CARPET_FRICTIONS = (0.05, 0.1, 0.2, 0.4, 0.6, 1.0, 1.5)
CARPET_MIN_AT = 0.25  # m: past every geom at the start (front feet x = 0.11, head 0.20)
ROUGH_HEIGHTS = (0.0, 0.005, 0.01, 0.02, 0.03, 0.05)   # m: the rough experiment's bumps


def perturbations(key, n: int, angle: float, velocity: float | None = None,
                  friction: float = 0.0) -> rollout.Perturbation:
    """n start perturbations drawn as the GA and `evolution.retrial` draw them."""
    velocity = angle if velocity is None else velocity
    return jax.device_get(rollout.sample_perturbation(key, n, angle, velocity, friction))


def summarize(d: np.ndarray, unstable: np.ndarray | None = None) -> dict:
    d = np.asarray(d, float)
    return {"mean": float(d.mean()), "std": float(d.std(ddof=1)) if len(d) > 1 else 0.0,
            "se": float(d.std(ddof=1) / math.sqrt(len(d))) if len(d) > 1 else 0.0,
            "min": float(d.min()), "max": float(d.max()), "n": int(len(d)),
            "unstable": int(np.sum(unstable)) if unstable is not None else 0,
            "distances": d.tolist()}


def agree(a: dict, b: dict, k: float = 3.0) -> bool:
    """Whether two summaries' means agree within k standard errors of their difference."""
    return abs(a["mean"] - b["mean"]) <= k * math.hypot(a["se"], b["se"])


def engine_comparison(cfg, genome, n: int = 32, angle: float | None = None, key=None,
                      engines=replay.ENGINES) -> dict[str, dict]:
    """Distance summary of `genome` on each engine over the same n perturbed re-trials."""
    angle = cfg.retrial_angle if angle is None else angle
    key = jax.random.PRNGKey(cfg.seed + 104729) if key is None else key
    return engine_summaries(cfg, genome, perturbations(key, n, angle), engines)


def engine_summaries(cfg, genome, pert: rollout.Perturbation,
                     engines=replay.ENGINES) -> dict[str, dict]:
    """Distance summary of `genome` on each engine over the perturbed re-trials `pert`."""
    return {e: summarize(*replay.distances(cfg, genome, pert, engine=e)) for e in engines}


def fragility(cfg, genome, engine: str = "native", n: int = 64, angle: float | None = None,
              friction: float = 0.05, pose: float = 0.05, key=None) -> dict[str, dict]:
    """Distance over n re-trials under three kinds of small change: the re-trial perturbation
    (joint angles and velocities N(0, angle)), the floor friction (x 1 + N(0, friction)), and
    the initial pose (joint angles N(0, pose) rad)."""
    angle = cfg.retrial_angle if angle is None else angle
    key = evolution.retrial_key(cfg.seed) if key is None else key
    k1, k2, k3 = jax.random.split(key, 3)
    groups = {
        f"joints N(0, {angle:g}) rad, rad/s": perturbations(k1, n, angle),
        f"friction x (1 + N(0, {friction:g}))": perturbations(k2, n, 0.0, 0.0, friction),
        f"initial pose: joints N(0, {pose:g}) rad": perturbations(k3, n, pose, 0.0),
    }
    return {name: summarize(*replay.distances(cfg, genome, p, engine=engine))
            for name, p in groups.items()}


def _experiment_perturbations(cfg, n: int, angle: float | None, key) -> rollout.Perturbation:
    """The n re-trials the period and carpet experiments share: `angle` (default the config's
    re-trial angle) from `key` (default one derived from the config's seed)."""
    angle = cfg.retrial_angle if angle is None else angle
    key = jax.random.PRNGKey(cfg.seed + 15485863) if key is None else key
    return perturbations(key, n, angle)


def period_experiment(cfg, genome, factors=PERIOD_FACTORS, engine: str = "native", n: int = 8,
                      angle: float | None = None, key=None) -> np.ndarray:
    """(len(factors), n) distances with the period gene (the neural rhythm: tau) scaled by each
    factor, each on the same n perturbed re-trials (the paper: a walker with a changed period
    stops walking)."""
    pert = _experiment_perturbations(cfg, n, angle, key)
    g = np.asarray(genome, np.float32)
    out = []
    for f in factors:
        h = g.copy()
        h[cfg.num_weights] *= f
        out.append(replay.distances(cfg, h, pert, engine=engine)[0])
    return np.array(out)


def carpet_experiment(cfg, genome, frictions=CARPET_FRICTIONS, at: float | None = None,
                      engine: str = "native", n: int = 8, angle: float | None = None,
                      key=None) -> tuple[float, np.ndarray, np.ndarray]:
    """The walker meets carpet (the paper's future work: "effectively dieing the instant the
    terrain changes"): the config's floor up to x = `at`, carpet of each friction from there
    (in place of any carpet the config lays), on the same n perturbed re-trials as the period
    experiment. `at` None: where the config lays its carpet, else halfway along the walker's mean
    distance on the floor alone (at least CARPET_MIN_AT). Returns `at`, the (n,) distances on the
    floor alone (no carpet) and the (len(frictions), n) distances."""
    pert = _experiment_perturbations(cfg, n, angle, key)
    g = np.asarray(genome, np.float32)
    floor = dataclasses.replace(cfg, carpet_at=None, carpet_friction=CARPET_FRICTION)
    own = replay.distances(floor, g, pert, engine=engine)[0]
    if at is None:
        half = 0.5 * float(own.mean()) if cfg.task != "turn" else 0.0   # radians are no guide
        at = cfg.carpet_at if cfg.carpet_at is not None else max(CARPET_MIN_AT, half)
    out = [replay.distances(dataclasses.replace(cfg, carpet_at=float(at), carpet_friction=mu),
                            g, pert, engine=engine)[0] for mu in map(float, frictions)]
    return float(at), own, np.array(out)


def rough_experiment(cfg, genome, heights=ROUGH_HEIGHTS, engine: str = "native", n: int = 8,
                     angle: float | None = None, key=None) -> tuple[np.ndarray, np.ndarray]:
    """The walker on rough ground (the paper's future work), bumps up to each height, on the
    same n perturbed re-trials as the period experiment, each re-trial on its own terrain (the
    same terrain at every height, scaled). Returns the (n,) distances on the flat floor and the
    (len(heights), n) distances; a height of 0 is the height field laid flat, whose contacts
    MuJoCo makes another way than the plane's."""
    pert = _experiment_perturbations(cfg, n, angle, key)
    g = np.asarray(genome, np.float32)
    flat = dataclasses.replace(cfg, terrain="flat", rough_height=ROUGH_HEIGHT)
    own = replay.distances(flat, g, pert, engine=engine)[0]
    out = [replay.distances(dataclasses.replace(cfg, terrain="rough", rough_height=h), g, pert,
                            engine=engine)[0] for h in map(float, heights)]
    return own, np.array(out)


def gaits_of(traj: replay.Trajectory, leg_scale: float | None = None
             ) -> tuple[gait.Gait, gait.Gait]:
    """The gait from the feet, and from feet-or-shins (a robot walking on its knees), of a
    body whose legs are `leg_scale` times the asset's (`Config.leg_scale`)."""
    z, low = traj.torso_pos[:, 2], gait.lying_height(leg_scale)
    feet = gait.classify(traj.contacts, TIMESTEP, torso_height=z, lying=low)
    legs = gait.classify(traj.contacts | traj.shin_contacts, TIMESTEP, torso_height=z, lying=low)
    return feet, legs


def gait_of(traj: replay.Trajectory, leg_scale: float | None = None) -> dict:
    """`gaits_of`'s classes and descriptions."""
    feet, legs = gaits_of(traj, leg_scale)
    return {"feet": feet.name, "feet_detail": feet.describe(), "legs": legs.name,
            "legs_detail": legs.describe()}


def analyze(result, out_dir: str | os.PathLike, engine: str = "native",
            compare=replay.ENGINES, n: int = 32, period_n: int = 8,
            log=print) -> dict:
    """Write every picture of a result into `out_dir` and return (and write) the summary."""
    # co-evolved legs: the champion's body as a fixed leg_scale (`morphology.fixed`)
    cfg, genome = morphology.fixed(result.config, np.asarray(result.best_genome, np.float32))
    for e in (engine, *compare):
        replay.check_engine(e)
    for name, v in (("n", n), ("period_n", period_n)):
        if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < 1:
            raise ValueError(f"{name} (re-trials) must be a positive integer, got {v!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # summary.json is written last and removed first: pictures beside it are of its analysis
    (out / "summary.json").unlink(missing_ok=True)
    say = log or (lambda _: None)
    traj = replay.replay(cfg, genome, engine=engine)
    unit = traj.unit
    say(f"replayed the best genome on {engine}: {traj.distance:+.3f} {unit}")
    turns = None
    if cfg.steered:
        right = replay.replay(cfg, genome, engine=engine,
                              perturb=replay.single_perturbation(steer=-1.0))
        plots.turn_paths({"asked left (+1)": traj, "asked right (-1)": right},
                         out / "turn_paths.png")
        turns = {"left_rad": traj.turn, "right_rad": right.turn,
                 "left_xy_m": traj.final_qpos[:2].tolist(),
                 "right_xy_m": right.final_qpos[:2].tolist()}
        said = (f"asked left it turned {np.degrees(traj.turn):+.0f} deg, asked right "
                f"{np.degrees(right.turn):+.0f} deg")
        if cfg.task == "steer":
            turns.update(left_m=traj.distance, right_m=right.distance,
                         left_facing=traj.mean_facing, right_facing=right.mean_facing)
            said += (f"; progress {traj.distance:+.2f} m left, {right.distance:+.2f} m right "
                     f"(mean facing {traj.mean_facing:.2f}, {right.mean_facing:.2f}"
                     f"{'' if cfg.facing else ', not counted'})")
        say(said)
    plots.footfall(traj, out / "footfall.png")
    plots.neural_traces(traj, cfg, out / "neural_traces.png")
    lags = {name: plots.lag_stats(traj, cfg.symmetry, leg)
            for name, leg in (("front_left", 0), ("rear_left", 2))}
    frag = fragility(cfg, genome, engine, n=2 * n)
    plots.fragility({k: v["distances"] for k, v in frag.items()}, out / "fragility.png",
                    recorded=_recorded_distance(result), unit=unit)
    say("fragility: " + "; ".join(f"{k}: {v['mean']:+.3f} +- {v['std']:.3f} {unit}"
                                  for k, v in frag.items()))
    if turns is not None:   # the first group's re-trials alternate the commands, left first
        d = np.asarray(next(iter(frag.values()))["distances"])
        turns.update({f"retrials_left_{unit}": float(d[0::2].mean()),   # rad, or m (steer)
                      f"retrials_right_{unit}": float(d[1::2].mean())})
        what = "turned as asked" if cfg.task == "turn" else "along the bearing asked"
        say(f"re-trials {what}: left {turns[f'retrials_left_{unit}']:+.2f} {unit}, right "
            f"{turns[f'retrials_right_{unit}']:+.2f} {unit} (means of {len(d[0::2])} and "
            f"{len(d[1::2])})")
    periods = period_experiment(cfg, genome, engine=engine, n=period_n)
    genes = RHYTHM_GENES[cfg.rhythm]
    plots.period_experiment(PERIOD_FACTORS, periods, out / "period_experiment.png", unit=unit,
                            gene=genes[0])
    at, own, carpet = carpet_experiment(cfg, genome, engine=engine, n=period_n)
    plots.carpet_experiment(CARPET_FRICTIONS, carpet, at, cfg.friction, own,
                            out / "carpet_experiment.png", unit=unit)
    say(f"carpet from x = {at:.2f} m: " + ", ".join(
        f"{mu:g}: {d:+.2f} {unit}" for mu, d in zip(CARPET_FRICTIONS, carpet.mean(1))))
    flat, rough = rough_experiment(cfg, genome, engine=engine, n=period_n)
    plots.rough_experiment(ROUGH_HEIGHTS, rough, flat, cfg.rough_height if cfg.terrain == "rough"
                           else None, out / "rough_experiment.png", unit=unit)
    say("rough ground: " + ", ".join(f"{h:g} m: {d:+.2f} {unit}"
                                     for h, d in zip(ROUGH_HEIGHTS, rough.mean(1))))
    # the controller's genes of each generation's best (the legs' gene, if any, dropped)
    drift = np.asarray(result.history["best_genome"])[:, :cfg.controller_size]
    plots.gene_drift(drift, out / "gene_drift.png", cfg.rhythm)
    legs = None
    if result.config.leg_choices is not None:   # co-evolved legs, generation by generation
        legs = legs_by_generation(result)
        plots.legs({"best genome": legs}, result.config.leg_choices, out / "legs.png",
                   shares=morphology.shares_by_generation(result.config, result.history))
    plots.fitness(result.history, out / "fitness.png")
    engines = engine_comparison(cfg, genome, n=n, engines=tuple(compare)) if compare else {}
    if engines:
        plots.engines({k: v["distances"] for k, v in engines.items()}, out / "engines.png",
                      unit=unit)
        say("engines: " + "; ".join(f"{k} {v['mean']:+.3f} +- {v['std']:.3f} {unit}"
                                    for k, v in engines.items()))
    summary = {
        "engine": engine, "task": cfg.task, "unit": unit, "distance": traj.distance,
        "speed": traj.speed, "turn": turns,
        "unstable": traj.unstable, "gait": gait_of(traj, cfg.leg_scale), "lags": lags,
        "best_fitness": result.best_fitness, "recorded_distance": _recorded_distance(result),
        "best_generation": result.best_generation,
        "fragility": frag, "engines": engines,
        "agree_with_mjx": {e: agree(v, engines["mjx"]) for e, v in engines.items()
                           if e != "mjx" and "mjx" in engines},
        "period_experiment": {"factors": list(PERIOD_FACTORS), "mean": periods.mean(1).tolist(),
                              "distances": periods.tolist()},
        "carpet_experiment": {"at": at, "frictions": list(CARPET_FRICTIONS),
                              "mean": carpet.mean(1).tolist(), "distances": carpet.tolist(),
                              "own_floor_mean": float(own.mean())},
        "rough_experiment": {"heights": list(ROUGH_HEIGHTS), "mean": rough.mean(1).tolist(),
                             "distances": rough.tolist(), "flat_mean": float(flat.mean())},
        "oscillator_genes": dict(zip(genes, genome[-3:].tolist())),
        "founder": founder_stats(drift, cfg.rhythm),
        **({} if legs is None else
           {"legs": {"choices": list(result.config.leg_choices), "chosen": cfg.leg_scale,
                     "by_generation": legs, "population_share": _shares(result)}}),
    }
    write_atomic(out / "summary.json", json.dumps(summary, indent=2, default=_json))
    return summary


def _shares(result) -> list[list[float]] | None:
    """The population's share on each leg choice, generation by generation (None if the run
    did not keep them)."""
    shares = morphology.shares_by_generation(result.config, result.history)
    return None if shares is None else shares.tolist()


def legs_by_generation(result) -> list[float]:
    """Co-evolved legs: the leg scale the best genome of each generation chose."""
    return [morphology.choice(result.config, g) for g in result.history["best_genome"]]


def founder_stats(history: np.ndarray, rhythm: str = "square") -> dict:
    """How much the best genome's rhythm genes move after the first fifth of the run: the
    period's standard deviation (s) and the two phase offsets' circular one (fractions of a
    period: the offsets wrap at 1, so 0.99 and 0.01 are 0.02 apart), or (neural rhythm) the
    standard deviations of tau and the two couplings; and how many generations changed any."""
    h = np.asarray(history)
    start = max(1, len(h) // 5)
    late = h[start:, -3:]
    spread = [0.0] * 3
    if len(late) and rhythm == "neural":
        spread = [float(late[:, k].std()) for k in range(3)]
    elif len(late):
        spread = [float(late[:, 0].std())] + [circular_std(late[:, k]) for k in (1, 2)]
    return {"from_generation": int(start), "oscillator_std_after": spread,
            "oscillator_changes": int(np.sum(np.any(np.diff(h[:, -3:], axis=0) != 0, axis=1)))}


def circular_std(x) -> float:
    """Circular standard deviation of phases `x` in fractions of a cycle (as the std for small
    spreads, and unchanged by wrapping any of them by whole cycles)."""
    r = min(abs(np.mean(np.exp(2j * np.pi * np.asarray(x, float)))), 1.0)
    return float(np.sqrt(-2 * np.log(max(r, 1e-300))) / (2 * np.pi))


def _recorded_distance(result) -> float | None:
    if result.config.task == "stand":
        return None
    return float(result.history["best_distance"][result.best_generation]) \
        if 0 <= result.best_generation < len(result.history["best_distance"]) else None


def _json(x):
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if dataclasses.is_dataclass(x):
        return dataclasses.asdict(x)
    raise TypeError(type(x))


__all__ = ["agree", "analyze", "engine_comparison", "fragility", "period_experiment",
           "carpet_experiment", "rough_experiment", "perturbations", "summarize",
           "PERIOD_FACTORS", "CARPET_FRICTIONS", "ROUGH_HEIGHTS"]
