"""Turning on command (`Config(task="turn")`): a "steer" input signed by side, trials that
alternate left and right commands, and progress measured as the heading turned as commanded."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad import Config, ConfigError, analysis, body, cli, evolution, policy, replay, rollout
from mjx_quad.config import preset

STEER_INPUTS = ("bias", "oscillator", "hip_pos", "knee_pos", "hip_vel", "knee_vel", "steer")
TURN = Config(task="turn", trials=2, inputs=STEER_INPUTS, population=6, elite_fraction=0.34,
              generations=2, chunk=2, trial_seconds=0.5, retrials=2, seed=5)
STEER_ROW = STEER_INPUTS.index("steer")


def _genome(seed: int, steer_weights: bool = True) -> np.ndarray:
    """A random genome of TURN that moves: big output weights, a 0.4 s period; without
    `steer_weights` the steer input's weights are zero, so the command changes nothing."""
    g = np.random.default_rng(seed).normal(0, 1.0, TURN.genome_size).astype(np.float32)
    for a, _, _ in policy.weight_slices(TURN):
        w = g[a].reshape(TURN.num_inputs, TURN.hidden_size)
        if not steer_weights:
            w[STEER_ROW] = 0.0
        g[a] = w.reshape(-1)
    g[TURN.num_weights:] = (0.4, 0.5, 0.0)
    return g


def test_turn_config_is_checked():
    with pytest.raises(ConfigError, match="trials.*even"):
        dataclasses.replace(TURN, trials=3)
    with pytest.raises(ConfigError, match="inputs.*steer"):
        Config(task="turn", trials=2)
    p = preset("turn")
    assert p.task == "turn" and p.trials == 2 and "steer" in p.input_names and p.unit == "rad"
    assert p.num_inputs == 7 and Config().unit == "m"
    # a turn task's two trials differ (their commands); four unperturbed ones repeat them
    assert evolution.identical_trials_warning(TURN) is None
    assert "each command's trial 2 times" in evolution.identical_trials_warning(
        dataclasses.replace(TURN, trials=4))


def test_steer_input_is_the_command_signed_by_side():
    qpos, qvel = body.start_pose("walk")
    s = policy.sense(TURN, jnp.asarray(qpos, jnp.float32), jnp.zeros(14), body.gravity(0.0),
                     jnp.ones(4), jnp.float32(0.2), jnp.float32(1.0), steer=0.7)
    x = np.asarray(policy.network_inputs(TURN, s))
    np.testing.assert_allclose(x[:, STEER_ROW], [0.7, -0.7, 0.7, -0.7], rtol=1e-6)  # FL FR RL RR
    np.testing.assert_array_equal(np.asarray(rollout.commands(5)), [1, -1, 1, -1, 1])


def test_heading_counts_whole_turns():
    """Headings unwrap step by step: three turns and a bit to the left are 3.1 x 2 pi."""
    yaw = np.linspace(0, 3.1 * 2 * np.pi, 400)
    quat = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], -1)
    h = np.asarray(rollout.heading(jnp.asarray(quat, jnp.float32)))
    assert np.all(np.abs(h) <= np.pi + 1e-6)
    steps = np.asarray(rollout.heading_step(jnp.asarray(h[:-1]), jnp.asarray(h[1:])))
    assert steps.sum() == pytest.approx(yaw[-1], rel=1e-4)
    assert np.unwrap(rollout.heading(quat, np))[-1] == pytest.approx(yaw[-1], rel=1e-9)


@pytest.fixture(scope="module")
def scored():
    """Outcomes (6, 2) of evolve's own scoring program for TURN: genome 0 steers, genome 1 is
    deaf to the command; each is asked left, then right."""
    genomes = np.stack([_genome(1), _genome(1, False)] + [_genome(k) for k in range(2, 6)])
    _, out = evolution._cached_score(TURN)(body.physics_from_config(TURN), jnp.asarray(genomes),
                                           jax.random.PRNGKey(0))
    return jax.device_get(out)


def test_a_deaf_genome_scores_its_turn_with_the_commands_sign(scored):
    """With the steer weights at zero both trials are one trajectory: the progress is its
    heading change, signed by each trial's command (bit for bit opposite)."""
    d = np.asarray(scored.distance)
    assert d[1, 0] == -d[1, 1] and abs(d[1, 0]) > 1e-3
    assert d[0, 0] != -d[0, 1]          # the steer weights change the trajectory
    np.testing.assert_allclose(scored.fitness, np.maximum(d, 0) ** 2, rtol=1e-6)
    assert not np.asarray(scored.unstable).any()


def test_engines_measure_the_same_turn(scored):
    """The MJX replay's recorded heading gives the scoring program's progress; the C engine's
    agrees over this short trial, for each command."""
    g = _genome(1)
    for j, steer in enumerate((1.0, -1.0)):
        t = replay.replay(TURN, g, engine="mjx", perturb=replay.single_perturbation(steer=steer))
        assert t.steer == steer and t.unit == "rad"
        assert t.distance == pytest.approx(float(scored.distance[0, j]), abs=1e-4)
        assert t.turn * steer == pytest.approx(t.distance)
    d, bad = replay.distances(TURN, g, jax.device_get(rollout.no_perturbation(2)), engine="native")
    np.testing.assert_allclose(d, scored.distance[0], atol=2e-3)
    assert not bad.any()


def test_turn_evolution_records_turns_and_analyzes(tmp_path):
    r = evolution.evolve(TURN, progress=None)
    assert r.history["best_distance"].shape == (TURN.generations,)
    _, out = evolution._cached_score(TURN)(body.physics_from_config(TURN), r.best_population,
                                          r.best_trial_key)
    d = np.asarray(out.distance)[r.best_index]
    assert r.best_fitness == pytest.approx(float(np.mean(np.maximum(d, 0) ** 2)), rel=1e-5)
    s = analysis.analyze(r, tmp_path, engine="native", compare=(), n=2, period_n=1, log=None)
    assert s["unit"] == "rad" and s["task"] == "turn"
    assert s["turn"]["left_rad"] == pytest.approx(s["distance"])
    frag = np.asarray(next(iter(s["fragility"].values()))["distances"])
    assert s["turn"]["retrials_right_rad"] == pytest.approx(frag[1::2].mean())
    assert (tmp_path / "turn_paths.png").stat().st_size > 10_000
    r.save(tmp_path / "run")
    videos = [tmp_path / f"{name}.gif" for name in ("left", "right")]
    for steer, video in zip(("1", "-1"), videos):   # the video of each command
        assert cli.main(["render", str(tmp_path / "run"), "-o", str(video), "--steer", steer,
                         "--seconds", "0.3", "--size", "80x60", "--fps", "10"]) == 0
    assert videos[0].read_bytes() != videos[1].read_bytes()


def test_saved_four_trial_turner_turns_both_ways():
    """examples/turn4-cpu-seed0 (the turn preset with 4 trials a genome, seed 0, 60 generations
    on a CPU) turns as asked both ways on the C engine, unperturbed: a guard on the steer input's
    layout and sign and on the heading's unwrapping that a saved result carries."""
    from pathlib import Path

    from mjx_quad import Result
    r = Result.load(Path(__file__).parents[1] / "examples" / "turn4-cpu-seed0")
    assert r.config.task == "turn" and r.config.trials == 4
    left = replay.replay(r.config, r.best_genome, engine="native")
    right = replay.replay(r.config, r.best_genome, engine="native",
                          perturb=replay.single_perturbation(steer=-1.0))
    # when saved: +6.03 rad left and -3.52 rad right (analysis/summary.json)
    assert left.turn > 4.0 and right.turn < -2.0, (left.turn, right.turn)
    assert left.distance > 4.0 and right.distance > 2.0
