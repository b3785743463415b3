"""Walking while turning (`Config(task="steer")`): the turn task's commands, with progress the
torso's displacement along a bearing to the commanded side, scored as the walk is."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad import Config, ConfigError, analysis, body, evolution, policy, replay, rollout
from mjx_quad.config import preset

STEER_INPUTS = ("bias", "oscillator", "hip_pos", "knee_pos", "hip_vel", "knee_vel", "steer")
STEER = Config(task="steer", trials=2, inputs=STEER_INPUTS, population=6, elite_fraction=0.34,
               generations=2, chunk=2, trial_seconds=0.5, retrials=2, seed=5, bearing=0.6)


def test_steer_config_is_checked():
    with pytest.raises(ConfigError, match="trials.*even"):
        dataclasses.replace(STEER, trials=3)
    with pytest.raises(ConfigError, match="inputs.*steer"):
        Config(task="steer", trials=2)
    for bad in (0.0, -0.5, math.pi, 4, True, "north"):
        with pytest.raises(ConfigError, match="bearing"):
            dataclasses.replace(STEER, bearing=bad)
    p = preset("steer")
    assert p.task == "steer" and p.steered and p.trials == 2 and "steer" in p.input_names
    assert p.unit == "m" and p.bearing == pytest.approx(math.pi / 4)
    assert p.input_names == preset("turn").input_names and not Config().steered
    assert "each command's trial 2 times" in evolution.identical_trials_warning(
        dataclasses.replace(STEER, trials=4, perturb_angle=0.0))


def test_progress_is_the_displacement_along_the_commanded_bearing():
    b = 0.6
    # straight ahead scores cos(b) either way; sideways counts only on the commanded side
    assert rollout.along_bearing(b, 1.0, 0.0, 1.0) == pytest.approx(math.cos(b))
    assert rollout.along_bearing(b, 1.0, 0.0, -1.0) == pytest.approx(math.cos(b))
    assert rollout.along_bearing(b, 0.0, 1.0, 1.0) == pytest.approx(math.sin(b))
    assert rollout.along_bearing(b, 0.0, 1.0, -1.0) == pytest.approx(-math.sin(b))
    # a walk of length L exactly along the bearing scores L
    assert rollout.along_bearing(b, 2 * math.cos(b), -2 * math.sin(b), -1.0) == pytest.approx(2)


def test_facing_is_the_cosine_to_the_commanded_bearing_cut_at_zero():
    b = 0.6
    yaw = np.array([b, -b, b + math.pi / 2, b + math.pi, b - 0.3])
    np.testing.assert_allclose(rollout.facing(yaw, 1.0, b, np), [1, math.cos(2 * b), 0, 0,
                                                                 math.cos(0.3)], atol=1e-12)
    np.testing.assert_allclose(rollout.facing(-yaw, -1.0, b, np),
                               rollout.facing(yaw, 1.0, b, np))     # mirrored
    assert preset("steer").facing and not Config().facing
    with pytest.raises(ConfigError, match="facing"):
        dataclasses.replace(STEER, facing=1)


def _deaf_genome(seed: int) -> np.ndarray:
    """A random genome of STEER that moves, with the steer input's weights at zero."""
    g = np.random.default_rng(seed).normal(0, 1.0, STEER.genome_size).astype(np.float32)
    row = STEER_INPUTS.index("steer")
    for a, _, _ in policy.weight_slices(STEER):
        w = g[a].reshape(STEER.num_inputs, STEER.hidden_size)
        w[row] = 0.0
        g[a] = w.reshape(-1)
    g[STEER.num_weights:] = (0.4, 0.5, 0.0)
    return g


def test_a_deaf_genome_scores_one_path_along_both_bearings():
    """Deaf to the command, both trials are one trajectory (the same final state to the bit);
    their progresses are its displacement along the left and the right bearing."""
    g = _deaf_genome(3)
    trajs = [replay.replay(STEER, g, engine="native",
                           perturb=replay.single_perturbation(steer=s)) for s in (1.0, -1.0)]
    np.testing.assert_array_equal(trajs[0].final_qpos, trajs[1].final_qpos)
    dx, dy = trajs[0].final_qpos[:2] - trajs[0].qpos[0, :2]
    assert abs(dx) > 1e-3 and abs(dy) > 1e-4
    left, right = (t.distance for t in trajs)
    assert left == pytest.approx(dx * math.cos(0.6) + dy * math.sin(0.6), rel=1e-6)
    assert left - right == pytest.approx(2 * dy * math.sin(0.6), rel=1e-5)
    assert trajs[0].bearing == 0.6 and trajs[0].unit == "m" and trajs[1].steer == -1.0
    d, bad = replay.distances(STEER, g, jax.device_get(rollout.no_perturbation(2)),
                              engine="native")
    np.testing.assert_allclose(d, [left, right], rtol=1e-6)
    assert not bad.any()


@pytest.fixture(scope="module")
def scored():
    """Genomes (a deaf one, one that hears the command) and their outcomes (2, 2) from evolve's
    own scoring program for STEER with `facing`, each asked left, then right."""
    cfg = dataclasses.replace(STEER, facing=True)
    g = np.stack([_deaf_genome(3), np.random.default_rng(1).normal(0, 1, cfg.genome_size)])
    g = g.astype(np.float32)
    g[1, cfg.num_weights:] = (0.4, 0.5, 0.0)
    _, out = evolution._cached_score(cfg)(body.physics_from_config(cfg), jnp.asarray(g),
                                          jax.random.PRNGKey(0))
    return cfg, g, jax.device_get(out)


def test_facing_progress_is_scored_as_the_c_engine_measures_it(scored):
    """evolve's scoring program and the C engine give the same progress (displacement along
    the bearing times the mean facing) over this short trial, for each command; the facing
    scales it down; fitness is its square, zero when negative."""
    cfg, genomes, out = scored
    unperturbed = jax.device_get(rollout.no_perturbation(2))
    for g, d_scored in zip(genomes, np.asarray(out.distance)):
        d, bad = replay.distances(cfg, g, unperturbed, engine="native")
        np.testing.assert_allclose(d, d_scored, atol=2e-3)
        # the MJX replay sums the facing as the scoring program does (another program, float32)
        d_mjx, _ = replay.distances(cfg, g, unperturbed, engine="mjx")
        np.testing.assert_allclose(d_mjx, d_scored, atol=1e-4)
        unfaced, _ = replay.distances(STEER, g, unperturbed, engine="native")
        assert np.all(np.abs(d) < np.abs(unfaced)) and not bad.any()
    np.testing.assert_allclose(out.fitness, np.maximum(out.distance, 0) ** 2, rtol=1e-6)
    assert not np.asarray(out.unstable).any() and np.abs(out.distance).max() > 1e-3


def test_saved_steerer_turns_walks_each_way_and_analyzes(tmp_path):
    """examples/steer-cpu-seed0 (the steer preset, facing on, 4 trials a genome, seed 0, 60
    generations on a CPU) turns as asked and walks on along each bearing on the C engine,
    unperturbed; the analysis (of its first 2 s, to be quick) reports each side's progress as
    its displacement along the bearing times its mean facing, and draws the paths."""
    from pathlib import Path

    from mjx_quad import Result
    r = Result.load(Path(__file__).parents[1] / "examples" / "steer-cpu-seed0")
    assert r.config.task == "steer" and r.config.trials == 4 and r.config.facing
    left, right = (replay.replay(r.config, r.best_genome, engine="native",
                                 perturb=replay.single_perturbation(steer=s)) for s in (1.0, -1.0))
    # when saved: turned +67 and -62 deg, ended at (0.82, +0.76) and (0.96, -0.90) m, progress
    # 0.99 and 1.23 m, mean facing 0.89 and 0.93 (analysis/summary.json)
    assert left.turn > 0.8 and right.turn < -0.8, (left.turn, right.turn)
    assert left.final_qpos[1] > 0.4 and right.final_qpos[1] < -0.4
    assert min(left.distance, right.distance) > 0.7, (left.distance, right.distance)
    assert min(left.mean_facing, right.mean_facing) > 0.7
    short = dataclasses.replace(r, config=dataclasses.replace(r.config, trial_seconds=2.0))
    import matplotlib.pyplot as plt
    open_before = plt.get_fignums()
    s = analysis.analyze(short, tmp_path, engine="native", compare=(), n=2, period_n=1, log=None)
    assert plt.get_fignums() == open_before        # its pictures written and released
    t = s["turn"]
    assert s["task"] == "steer" and s["unit"] == "m" and s["distance"] == t["left_m"]
    for side, sign in (("left", 1.0), ("right", -1.0)):
        x, y = t[f"{side}_xy_m"]
        along = rollout.along_bearing(r.config.bearing, x, y, sign)
        assert 0 < t[f"{side}_facing"] <= 1
        assert t[f"{side}_m"] == pytest.approx(along * t[f"{side}_facing"], rel=1e-5)
    frag = np.asarray(next(iter(s["fragility"].values()))["distances"])
    assert t["retrials_left_m"] == pytest.approx(frag[0::2].mean())
    assert (tmp_path / "turn_paths.png").stat().st_size > 10_000
