"""The neural rhythm (`Config.rhythm="neural"`): a coupled recurrent hidden layer in place of the
imposed square wave (the paper's future work: "true neural CPGs")."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad import Config, ConfigError, analysis, body, evolution, ga, plots, policy, replay
from mjx_quad.config import TIMESTEP, preset

CPG = preset("cpg", population=6, elite_fraction=0.34, trial_seconds=0.5, retrials=2, seed=3,
             perturb_angle=0.0, perturb_velocity=0.0)   # unperturbed: replays are the trial
LEGS_IN = ("bias", "hip_pos", "knee_pos", "hip_vel", "knee_vel")


def test_config_checks_and_sizes():
    assert CPG.rhythm == "neural" and "oscillator" not in CPG.input_names
    # per network 5 x 4 in, 4 x 2 out, 4 x 4 recurrent; then tau, w_lr, w_fr
    assert CPG.num_weights == 2 * (5 * 4 + 4 * 2 + 4 * 4) and CPG.genome_size == 91
    with pytest.raises(ConfigError, match="without 'oscillator'"):
        Config(rhythm="neural")                       # the minimal set reads the square wave
    with pytest.raises(ConfigError, match="two_networks"):
        Config(rhythm="neural", symmetry="single", inputs=LEGS_IN)
    with pytest.raises(ConfigError, match="rhythm"):
        Config(rhythm="ctrnn")
    with pytest.raises(ConfigError, match="tau_bounds"):
        dataclasses.replace(CPG, tau_bounds=(0.001, 1.0))   # Euler at 5 ms needs tau >= 10 ms
    with pytest.raises(ConfigError, match="init_tau"):
        dataclasses.replace(CPG, init_tau=(0.01, 0.5), tau_bounds=(0.02, 2.0))
    # a config saved before the field existed ran the square wave
    old = {k: v for k, v in Config().to_dict().items()
           if k not in ("rhythm", "init_tau", "tau_bounds")}
    assert Config.from_dict(old) == Config()
    assert Config.from_dict(CPG.to_dict()) == CPG


def _genome(rng=0):
    return np.random.default_rng(rng).uniform(-1, 1, CPG.genome_size).astype(np.float32)


def test_with_tau_the_time_step_and_no_recurrence_it_is_the_feedforward_network():
    ff = Config(inputs=LEGS_IN)
    g, gf = _genome(), np.zeros(ff.genome_size, np.float32)
    for (a, b, r), (a2, b2, _) in zip(policy.weight_slices(CPG), policy.weight_slices(ff)):
        gf[a2], gf[b2], g[r] = g[a], g[b], 0.0
    g[-3:] = [TIMESTEP, 0.0, 0.0]
    x = jnp.asarray(np.random.default_rng(1).normal(size=(4, CPG.num_inputs)), jnp.float32)
    u, out, y = policy.act(CPG, policy.decode(CPG, jnp.asarray(g)), x, policy.initial_state(CPG))
    u_ff, out_ff, _ = policy.act(ff, policy.decode(ff, jnp.asarray(gf)), x)
    np.testing.assert_allclose(np.asarray(u), np.asarray(u_ff), rtol=1e-6, atol=1e-6)
    assert y.shape == (4, CPG.hidden_size) and out.shape == (4, 2)


def _oscillator_genome(w_lr=0.0, tau=0.05):
    """Zero weights but a self-exciting rotation on hidden units 0 and 1 of both networks:
    -y + W tanh(y) with W = [[1.5, 2], [-2, 1.5]] spirals out of 0 to a limit cycle."""
    g = np.zeros(CPG.genome_size, np.float32)
    rot = np.zeros((4, 4), np.float32)
    rot[:2, :2] = [[1.5, 2.0], [-2.0, 1.5]]
    for _, _, r in policy.weight_slices(CPG):
        g[r] = rot.ravel()
    g[-3:] = [tau, w_lr, 0.0]
    return g


def _free_run(g, steps=800):
    """(steps, 4) first hidden units of the CTRNN stepped with no input (x = 0)."""
    c, y = policy.decode(CPG, jnp.asarray(g)), policy.initial_state(CPG)
    x = jnp.zeros((4, CPG.num_inputs))

    def step(y, _):
        _, _, y = policy.act(CPG, c, x, y)
        return y, policy.rhythm(CPG, c, 0.0, y)

    return np.asarray(jax.lax.scan(step, y, None, length=steps)[1])


def test_the_recurrent_layer_makes_its_own_rhythm_and_the_coupling_sets_the_phase():
    free = _free_run(_oscillator_genome())
    late = free[400:]
    flips = np.flatnonzero(np.diff(np.sign(late[:, 0])) != 0)
    assert len(flips) >= 4                     # it keeps oscillating, with no input at all
    assert np.ptp(late[:, 0]) > 1.0            # at a large amplitude
    # from their different starts, coupled positively the left and right legs fall in step;
    # negatively, into opposition
    corr = lambda f: np.corrcoef(f[400:, 0], f[400:, 1])[0, 1]
    assert -0.9 < corr(free) < 0.9
    assert corr(_free_run(_oscillator_genome(w_lr=1.0))) > 0.9
    assert corr(_free_run(_oscillator_genome(w_lr=-1.0))) < -0.9
    # tau scales time: twice tau, about half as many sign changes
    slow = _free_run(_oscillator_genome(tau=0.1))[400:, 0]
    n_slow = len(np.flatnonzero(np.diff(np.sign(slow)) != 0))
    assert 0.35 * len(flips) <= n_slow <= 0.65 * len(flips)


def test_init_and_mutation_of_the_rhythm_genes():
    pop = np.asarray(ga.init_population(dataclasses.replace(CPG, population=200),
                                        jax.random.PRNGKey(0)))
    tau, coupling = pop[:, -3], pop[:, -2:]
    assert CPG.init_tau[0] <= tau.min() and tau.max() <= CPG.init_tau[1]
    assert coupling.min() < -0.5 and coupling.max() > 0.5 and np.abs(coupling).max() <= 1.0
    params = ga.GAParams(mutation_rate=jnp.float32(1.0), mutation_scale=jnp.float32(3.0))
    kids = np.asarray(ga.mutate(CPG, jax.random.PRNGKey(1), jnp.asarray(pop), params))
    lo, hi = CPG.tau_bounds
    assert lo <= kids[:, -3].min() and kids[:, -3].max() <= hi
    # couplings are weights, not phases: they leave [0, 1)
    assert kids[:, -2:].min() < -1.5 and kids[:, -2:].max() > 1.5


def test_rollout_replays_and_engines_agree_on_a_cpg():
    g = _oscillator_genome(w_lr=-1.0)
    g[policy.output_weight_mask(CPG)] = 0.4         # the rhythm reaches the joints
    _, out = evolution._cached_score(CPG)(body.physics_from_config(CPG),
                                          jnp.asarray(np.tile(g, (6, 1))), jax.random.PRNGKey(0))
    want = float(np.asarray(out.distance)[0, 0])
    t = replay.replay(CPG, g, engine="mjx")
    assert t.distance == pytest.approx(want, abs=1e-4)
    # the recorded rhythm is the CPG's, and it moves the legs
    assert np.ptp(t.osc[:, 0]) > 1.0 and np.ptp(t.joint_pos[:, 0]) > 0.1
    n = replay.replay(CPG, g, engine="native")
    np.testing.assert_allclose(n.osc, t.osc, atol=0.05)
    assert abs(n.distance - t.distance) < 0.02


def test_analysis_pieces_name_the_neural_genes(tmp_path):
    h = np.tile(_genome(), (10, 1))
    h[5:, -2] += 3.0                    # a coupling moves by 3: no wrapping at 1
    s = analysis.founder_stats(h, "neural")["oscillator_std_after"]
    assert s[0] == 0.0 and s[1] == pytest.approx(np.std(h[2:, -2])) and s[2] == 0.0
    fig = plots.gene_drift(h, tmp_path / "drift.png", rhythm="neural")
    assert (tmp_path / "drift.png").stat().st_size > 0
    assert fig.axes[1].get_ylabel() == "tau (s)"
    assert {t.get_text() for t in fig.axes[2].get_legend().get_texts()} == {"w_lr", "w_fr"}


def test_the_saved_cpg_walker_walks_on_the_c_engine(capsys):
    """examples/cpg-cpu-seed0 (the cpg preset, seed 0, 40 generations on a CPU) still walks: a
    guard on everything its genes mean (layout, start state, dynamics, the replay)."""
    from pathlib import Path

    from mjx_quad import Result, cli
    path = Path(__file__).parents[1] / "examples" / "cpg-cpu-seed0"
    r = Result.load(path)
    assert r.config.rhythm == "neural" and r.config.genome_size == 91
    t = replay.replay(r.config, r.best_genome)
    assert t.distance > 1.2          # it went 1.56 m when it was saved (analysis/summary.json)
    assert cli.main(["show", str(path)]) == 0
    assert "a neural CPG (no oscillator)" in capsys.readouterr().out
