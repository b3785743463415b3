"""Nothing silently wrong: physics blow-ups, invalid configs (property-based), results and genomes
of the wrong layout, and the command line's one-line errors."""

import dataclasses
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from mjx_quad import Config, ConfigError, Result, ResultError, cli, evolve, ga
from mjx_quad import checkpoint as ckpt
from mjx_quad import evolution
from mjx_quad.inputs import INPUTS, PRESETS as INPUT_PRESETS
from mjx_quad.result import check_genome

from conftest import TINY


# ---- physics blow-ups ------------------------------------------------------------------------

def test_a_config_that_blows_up_every_trial_is_counted_and_never_best(tmp_path):
    # floor friction 30 makes every robot's state NaN within 0.5 s (it shares TINY's program)
    cfg = dataclasses.replace(TINY, friction=30.0)
    lines = []
    r = evolve(cfg, progress=lines.append)
    h = r.history
    np.testing.assert_array_equal(h["unstable"], cfg.population)
    for k in ("best", "mean", "min", "best_distance", "mean_distance"):
        np.testing.assert_array_equal(h[k], 0.0, err_msg=k)
    np.testing.assert_array_equal(r.final_fitness, 0.0)
    assert (r.best_generation, r.best_fitness) == (-1, -1.0)   # no best genome at all
    assert np.all(np.isfinite(r.best_genome)) and np.all(np.isfinite(r.final_population))
    assert any("24 of 24 trials (100.0%) became unstable" in line for line in lines)
    assert any("no genome was ever scored with every trial stable" in line for line in lines)
    assert Result.load(r.save(tmp_path / "r")).best_generation == -1


def test_genomes_that_blow_up_are_never_parents_elites_or_best():
    # on a steep slippery slope silent networks slide back: every stable genome scores exactly 0,
    # as do the two NaN genomes in slots 0 and 1, which the tie order would make the elites
    cfg = dataclasses.replace(TINY, pitch=0.45, friction=0.05)
    s0 = evolution.init_state(cfg)
    pop = np.array(s0.population)
    pop[:, :cfg.num_weights] = 0.0
    pop[:2] = np.nan
    s0 = s0.replace(population=jnp.asarray(pop))
    s, m = evolution._cached_chunk(cfg, 2)(s0, evolution.params_from_config(cfg))
    s, m = jax.device_get((s, m))
    np.testing.assert_array_equal(m["unstable"], [2, 0])
    assert m["best"][0] == 0.0
    assert np.all(np.isfinite(s.last_population))      # generation 2: no NaN elite or child
    assert np.all(np.isfinite(s.population))
    assert np.all(np.isfinite(m["best_genome"])) and np.all(np.isfinite(s.best_genome))
    assert s.best_generation in (0, 1) and np.isfinite(s.best_fitness) and s.best_fitness >= 0
    if s.best_generation == 0:
        assert s.best_index >= 2
    assert np.all(np.isfinite(s.carried_fitness)) and np.all(np.isfinite(s.last_fitness))


def test_invalid_fitness_is_never_selected():
    p = np.asarray(ga.selection_probabilities(jnp.array([-1.0, 0.0, jnp.nan, 0.0])))
    np.testing.assert_allclose(p, [0, 0.5, 0, 0.5])
    p = np.asarray(ga.selection_probabilities(jnp.array([-1.0, 2.0, jnp.inf, 6.0])))
    np.testing.assert_allclose(p, [0, 0.25, 0, 0.75])
    np.testing.assert_allclose(np.asarray(ga.selection_probabilities(-jnp.ones(4))), 0.25)


# ---- configs: random invalid ones are refused naming the field, random valid ones accepted ----

def _text_not_in(values):
    return st.text(min_size=1, max_size=8).filter(lambda s: s not in values)


_bad_int = st.one_of(st.integers(-10**6, 0), st.floats(0.5, 10), st.booleans(), st.text(max_size=3))
_bad_nonneg = st.one_of(st.floats(-1e6, -1e-6), st.just(math.nan), st.just(math.inf), st.text(max_size=3))
_bad_pos = st.one_of(st.floats(-1e6, 0.0), st.just(math.nan), st.just(-math.inf), st.none())
INVALID = {
    **{f: _bad_int for f in ("generations", "trials", "retrials", "chunk", "solver_iterations",
                             "ls_iterations", "keep_checkpoints", "unroll")},
    "population": st.one_of(st.integers(-100, 1), st.floats(2.5, 40.5), st.booleans()),
    "seed": st.one_of(st.integers(-10**6, -1), st.integers(2**31, 2**70), st.floats(0, 9)),
    "checkpoint_every": st.one_of(st.integers(-10**6, -1), st.floats(0.5, 9)),
    "elite_fraction": st.one_of(st.floats(1.0, 1e6), st.floats(-1e6, -1e-9), st.just(math.nan)),
    "mutation_rate": st.one_of(st.floats(1.0 + 1e-9, 1e6), st.floats(-1e6, -1e-9), st.just(math.nan)),
    **{f: _bad_nonneg for f in ("mutation_scale", "init_weight_scale", "init_output_scale",
                                "perturb_angle", "perturb_velocity", "perturb_friction",
                                "retrial_angle", "friction")},
    **{f: _bad_pos for f in ("joint_strength", "max_joint_speed")},
    "carpet_at": st.one_of(st.sampled_from([math.inf, -math.inf, math.nan]), st.booleans(),
                           st.text(max_size=3)),
    # without carpet_at, any carpet friction but the default is refused, not silently unused
    "carpet_friction": st.one_of(_bad_nonneg, st.floats(0, 5).filter(lambda v: v != 0.6)),
    "terrain": _text_not_in(("flat", "rough")),
    # on the default flat terrain, any bump height but the default is refused, not silently unused
    "rough_height": st.one_of(_bad_nonneg, st.floats(0.1000001, 10),
                              st.floats(0, 0.1).filter(lambda v: v != 0.02)),
    # on the default flat terrain the rough-ground collisions can only be MJX's own
    **{f: st.one_of(_text_not_in(("mjx",)), st.none(), st.integers())
       for f in ("box_contact", "limb_contact")},
    "head_mass": st.one_of(st.floats(-1e6, 0.0), st.floats(5.0000001, 1e6), st.just(math.nan),
                           st.just(math.inf), st.booleans(), st.text(max_size=3)),
    "leg_scale": st.one_of(st.floats(-1e6, 0.4999999), st.floats(2.0000001, 1e6), st.just(math.nan),
                           st.booleans(), st.text(max_size=3)),
    # one choice, not increasing, out of range, not a tuple
    "leg_choices": st.one_of(st.tuples(st.floats(0.5, 2.0)),
                             st.tuples(st.floats(1.01, 2.0), st.floats(0.5, 1.0)),
                             st.tuples(st.floats(-5, 0.49), st.floats(1.0, 2.0)),
                             st.floats(0.5, 2.0), st.text(max_size=3)),
    "trial_seconds": st.one_of(_bad_pos, st.floats(1e-9, 0.0024)),   # under one 5 ms time step
    "pitch": st.one_of(st.floats(0.4500001, 100), st.floats(-100, -0.4500001), st.just(math.inf)),
    "init_period": st.one_of(st.tuples(st.floats(1.3, 3.9), st.floats(0.1, 1.2)).filter(lambda t: t[0] > t[1]),
                             st.tuples(st.floats(-5, 0.0), st.floats(0.5, 1.0)), st.just((0.5,)),
                             st.tuples(st.floats(0.01, 0.09), st.floats(0.5, 1.0))),
    "period_bounds": st.tuples(st.floats(4.1, 9), st.floats(0.1, 4.0)),
    "rhythm": _text_not_in(("square", "neural")),
    # tau below two 5 ms time steps, a range outside the default bounds, not a pair
    "init_tau": st.one_of(st.tuples(st.floats(0, 0.0099), st.floats(0.05, 0.2)),
                          st.tuples(st.floats(0.05, 0.2), st.floats(2.01, 9)), st.just((0.1,))),
    "tau_bounds": st.one_of(st.tuples(st.floats(-1, 0.0099), st.floats(2.0, 3.0)),
                            st.tuples(st.floats(2.1, 3.0), st.floats(0.02, 2.0))),
    "task": _text_not_in(("walk", "stand")),
    # out of (0, pi), or (the default task being walk) any bearing but the default, or facing on
    "bearing": st.one_of(st.floats(-10, 0.0), st.floats(math.pi, 10), st.just(math.nan),
                         st.booleans(), st.text(max_size=3),
                         st.floats(0.01, 3.1).filter(lambda v: v != math.pi / 4)),
    "facing": st.one_of(st.just(True), st.integers(0, 1), st.text(max_size=3), st.none()),
    "symmetry": _text_not_in(("two_networks", "single", "shared_outputs")),
    "impl": _text_not_in(("jax", "warp")),
    "line_search": _text_not_in(("zoom", "exact")),
    "unroll_solver": st.one_of(st.integers(0, 1), st.text(max_size=3), st.floats(0, 1)),
    "static_sums": st.one_of(st.integers(0, 1), st.text(max_size=3), st.floats(0, 1)),
    "lanes": st.one_of(st.integers(0, 1), st.text(max_size=3), st.floats(0, 1)),
    "fused_newton": st.one_of(st.integers(0, 1), _text_not_in(("gradient",)), st.floats(0, 1)),
    "hidden": st.one_of(st.integers(-100, 0), st.floats(1.5, 4.5), st.just("4")),
    "inputs": st.one_of(_text_not_in(tuple(INPUT_PRESETS)), st.just(()),
                        st.tuples(st.sampled_from(sorted(INPUTS)), _text_not_in(tuple(INPUTS))),
                        st.sampled_from(sorted(INPUTS)).map(lambda n: (n, n)), st.integers()),
}


def test_every_field_has_an_invalid_strategy():
    assert set(INVALID) == {f.name for f in dataclasses.fields(Config)}


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_random_invalid_field_is_refused_naming_it(data):
    field = data.draw(st.sampled_from(sorted(INVALID)), label="field")
    value = data.draw(INVALID[field], label="value")
    with pytest.raises(ConfigError, match=rf"Config\.{field}=.* is invalid: ") as e:
        Config(**{field: value})
    assert repr(value)[:20] in str(e.value)


_input_tuples = st.lists(st.sampled_from(sorted(INPUTS)), min_size=1, max_size=6, unique=True).map(tuple)


@settings(max_examples=150, deadline=None)
@given(population=st.integers(2, 200), elite=st.floats(0, 0.5, exclude_max=True),
       seconds=st.floats(0.005, 60), friction=st.floats(0, 5), pitch=st.floats(-0.45, 0.45),
       strength=st.floats(1e-3, 50), inputs=st.one_of(st.sampled_from(sorted(INPUT_PRESETS)), _input_tuples),
       hidden=st.one_of(st.none(), st.integers(1, 16)),
       symmetry=st.sampled_from(["two_networks", "single", "shared_outputs"]),
       task=st.sampled_from(["walk", "stand"]), trials=st.integers(1, 8), seed=st.integers(0, 2**31 - 1),
       rate=st.floats(0, 1), every=st.integers(0, 100), period=st.floats(0.1, 4.0),
       rough=st.one_of(st.none(), st.floats(0, 0.1)), neural=st.booleans(),
       legs=st.one_of(st.none(), st.floats(0.5, 2.0),
                      st.lists(st.floats(0.5, 2.0), min_size=2, max_size=5, unique=True)
                      .map(lambda v: tuple(sorted(v)))))
def test_random_valid_configs_are_accepted(population, elite, seconds, friction, pitch, strength,
                                           inputs, hidden, symmetry, task, trials, seed, rate,
                                           every, period, rough, neural, legs):
    co = isinstance(legs, tuple)   # co-evolved legs: on the flat floor
    if co:
        rough = None
    ground = {"leg_choices" if co else "leg_scale": legs,
              **({} if rough is None else {"terrain": "rough", "rough_height": rough})}
    if neural:   # the neural CPG: two networks, no square-wave input
        names = INPUT_PRESETS.get(inputs, inputs)
        inputs = tuple(n for n in names if n != "oscillator") or ("bias",)
        symmetry, ground = "two_networks", {**ground, "rhythm": "neural"}
    c = Config(population=population, elite_fraction=elite, trial_seconds=seconds,
               friction=friction, pitch=pitch, joint_strength=strength, inputs=inputs,
               hidden=hidden, symmetry=symmetry, task=task, trials=trials, seed=seed,
               mutation_rate=rate, checkpoint_every=every, init_period=(period, period),
               period_bounds=(0.1, 4.0), **ground)
    assert c.num_elites < c.population and c.steps >= 1
    assert c.genome_size == c.num_weights + 3 + co and c.num_weights > 0
    if neural:
        assert c.num_weights == 2 * c.hidden_size * (c.num_inputs + 2 + c.hidden_size)
    assert Config.from_dict(json.loads(json.dumps(c.to_dict()))) == c


# ---- results and genomes of the wrong layout -------------------------------------------------

def test_results_of_the_wrong_layout_or_damaged_are_refused(tiny_result, tmp_path):
    path = tiny_result.save(tmp_path / "r")
    good = dict(np.load(path / "arrays.npz"))

    def write_arrays(**changes):
        with open(path / "arrays.npz", "wb") as f:
            np.savez(f, **{**good, **changes})

    write_arrays(best_population=good["best_population"][:, :-1])
    with pytest.raises(ResultError, match=r"best_population has shape \(6, 66\).*needs \(6, 67\)"):
        Result.load(path)
    write_arrays(final_fitness=good["final_fitness"][:3])
    with pytest.raises(ResultError, match="final_fitness"):
        Result.load(path)
    write_arrays(**{"history/best": good["history/best"][:2]})
    with pytest.raises(ResultError, match="history columns differ in length"):
        Result.load(path)
    write_arrays(best_genome=np.full(67, np.nan, np.float32))
    with pytest.raises(ResultError, match="NaN"):
        Result.load(path)
    tiny_result.save(path)
    data = (path / "arrays.npz").read_bytes()
    (path / "arrays.npz").write_bytes(data[: len(data) // 2])          # truncated
    with pytest.raises(ResultError, match="cannot read"):
        Result.load(path)
    tiny_result.save(path)
    (path / "config.json").write_text("[1, 2]")
    with pytest.raises(ResultError, match="cannot read"):
        Result.load(path)
    tiny_result.save(path)
    scalars = json.loads((path / "result.json").read_text())
    del scalars["fragility"]
    (path / "result.json").write_text(json.dumps(scalars))
    with pytest.raises(ResultError, match="fragility"):
        Result.load(path)
    (path / "result.json").unlink()                      # a save cut short: result.json goes last
    with pytest.raises(ResultError, match="result.json is missing"):
        Result.load(path)
    tiny_result.save(path)
    assert Result.load(path).best_fitness == tiny_result.best_fitness
    (tmp_path / "file").write_text("x")
    with pytest.raises(ResultError, match="not a directory"):
        tiny_result.save(tmp_path / "file")


def test_genome_of_another_layout_is_refused():
    g = np.zeros(TINY.genome_size, np.float32)
    assert check_genome(TINY, g).shape == (67,)
    with pytest.raises(ResultError, match=r"needs 183 floats \(180 weights for inputs='full'"):
        check_genome(dataclasses.replace(TINY, inputs="full"), g)
    with pytest.raises(ResultError, match="needs 67"):
        check_genome(TINY, np.zeros((2, 67)))
    with pytest.raises(ResultError, match="NaN"):
        check_genome(TINY, np.full(67, np.inf))


# ---- the command line: one line and status 2 ----------------------------------------------

def _one_line_error(capsys, argv, *needles):
    try:
        rc = cli.main(argv)
    except SystemExit as e:          # argparse's own errors
        rc = e.code
    err = capsys.readouterr().err.strip()
    assert rc == 2, (argv, err)
    assert "\n" not in err and "Traceback" not in err and err.startswith("mjx-quad"), err
    for n in needles:
        assert n in err, (argv, err)
    return err


def test_cli_bad_input_is_one_line_and_status_2(tmp_path, capsys):
    run = tmp_path / "run"
    with ckpt.Checkpoints(run) as store:     # a checkpointed TINY run, without evolving it
        store.save(2, jax.device_get(evolution.init_state(TINY)), {}, TINY.to_dict())
    (tmp_path / "file").write_text("x")
    (tmp_path / "seedgrid.toml").write_text("[grid]\nseed = [1, 2]\n")
    (tmp_path / "notiny.toml").write_text("seeds = 2\n[grid]\nfriction = [0.2, 0.5]\n")
    (tmp_path / "badtiny.toml").write_text("[tiny]\nseed = 2\n")
    walker, sweep_file = "examples/walk-h100-seed3", "sweeps/friction.toml"
    (tmp_path / "res").mkdir()
    (tmp_path / "res" / "result.json").write_text("{")
    cases = [
        (["evolve", "--generations", "abc"], "--generations", "invalid int"),
        (["evolve", "--nope"], "unrecognized arguments: --nope"),
        (["evolve", "--population", "0"], "Config.population=0"),
        (["evolve", "--set", "pitch=0.9"], "Config.pitch=0.9", "[-0.45, 0.45]"),
        (["evolve", "--set", 'inputs=["bias","nose"]'], "Config.inputs", "nose"),
        (["evolve", "--set", "task=run"], "Config.task='run'"),
        (["evolve", "--set", "keep_checkpoints=0"], "keep_checkpoints"),
        (["evolve", "--checkpoint-every", "-1"], "checkpoint_every"),
        (["evolve", "--set", "seed=4294967296"], "Config.seed"),
        (["evolve", "--set", "elite_fraction"], "FIELD=VALUE"),
        (["evolve", "--resume", str(tmp_path / "nowhere")], "nowhere", "no readable checkpoint"),
        (["evolve", "--resume", str(run), "--population", "8"], "population: checkpoint 6, given 8"),
        (["evolve", "--resume", str(run), "--preset", "walk"], "mutation_rate: checkpoint 0.2, given 0.4",
         "perturb_angle: checkpoint 0.0, given 0.02"),
        (["evolve", "-o", str(run)], "already holds a run", f"--resume {run}"),
        (["evolve", "-o", str(tmp_path / "file")], "not a directory"),
        (["show", str(tmp_path / "res")], "missing"),
        (["show", str(run)], "config.json is missing"),
        (["sweep", str(tmp_path / "seedgrid.toml")], "grid.seed", "seeds = N"),
        (["sweep", str(tmp_path / "notiny.toml"), "--tiny"], "needs a [tiny] table"),
        (["sweep", str(tmp_path / "badtiny.toml"), "--tiny"], "unknown key(s) ['seed'] in [tiny]"),
        (["sweep", sweep_file, "--tiny", "--max-runs", "0"], "--max-runs", "positive"),
        (["render", walker, "--fps", "0", "-o", str(tmp_path / "w.gif")], "fps", "positive"),
        (["render", walker, "--seconds", "-9.5", "-o", str(tmp_path / "w.gif")], "seconds"),
        (["render", walker, "--seconds", "0", "-o", str(tmp_path / "w.gif")], "seconds"),
        (["render", walker, "-o", str(tmp_path / "w.avi")], ".mp4 or .gif"),   # before the replay
        (["render", walker, "--fps", "x"], "mjx-quad render: error", "--fps"),
        (["analyze", walker, "--retrials", "abc"], "mjx-quad analyze: error", "--retrials"),
        (["analyze", walker, "--retrials", "0", "-o", str(tmp_path / "an")], "--retrials"),
        (["analyze", walker, "--compare", "native,MJX", "-o", str(tmp_path / "an")], "'MJX'"),
        (["sweep"], "mjx-quad sweep: error", "spec"),
        (["show"], "mjx-quad show: error", "result"),
    ]
    for argv, *needles in cases:
        _one_line_error(capsys, argv, *needles)
    assert not (tmp_path / "an").exists() and not (tmp_path / "w.avi").exists()


def test_identical_trials_are_flagged_and_grid_seeds_refused():
    """trials > 1 with nothing perturbed is N copies of one trial: evolve and sweeps warn."""
    from mjx_quad.sweep import grid_points
    line = evolution.identical_trials_warning(dataclasses.replace(TINY, trials=3))
    assert line and "trials=3" in line and "perturb" in line
    assert evolution.identical_trials_warning(dataclasses.replace(
        TINY, trials=3, perturb_angle=0.01)) is None
    assert evolution.identical_trials_warning(TINY) is None
    with pytest.raises(ConfigError, match="grid.seed"):
        grid_points({"seed": [1, 2]})


def test_ls_iterations_unused_by_the_exact_line_search_are_flagged():
    """ls_iterations under the exact line search (the GPU's default) would change nothing: warned,
    naming the field; with MJX's zoom search, or at the default, no warning."""
    mx = evolution._default_model(TINY)
    line = evolution.unused_ls_warning(dataclasses.replace(TINY, ls_iterations=3,
                                                           line_search="exact"), mx)
    assert line and "ls_iterations=3" in line and "zoom" in line
    assert evolution.unused_ls_warning(dataclasses.replace(
        TINY, ls_iterations=3, line_search="zoom"), mx) is None
    assert evolution.unused_ls_warning(dataclasses.replace(TINY, line_search="exact"), mx) is None


def test_unstable_retrials_are_named_in_the_result_line():
    """A blown-up re-trial counts as 0 m; the closing line says so instead of a silent 0.000."""
    blown = evolution.summarize_distances(np.array([0.0, 0.0, 1.0]),
                                          np.array([True, True, False]), 0.01)
    line = evolution.fragility_line(1.0, 4, blown)
    assert "2 of 3 re-trials became unstable" in line
    calm = evolution.summarize_distances(np.array([0.5, 1.0]), np.array([False, False]), 0.01)
    assert "unstable" not in evolution.fragility_line(1.0, 4, calm)


def test_a_torn_sweep_json_is_a_result_error(tmp_path):
    from mjx_quad.sweep_result import SweepResult
    (tmp_path / "sweep.json").write_text('{"name": "t", "base": {')
    with pytest.raises(ResultError, match="cannot read sweep"):
        SweepResult.load(tmp_path)
    with pytest.raises(ResultError, match="is a sweep directory, not one run's result"):
        Result.load(tmp_path)                   # e.g. `mjx-quad show SWEEP_DIR`


def test_confidence_intervals_use_student_t_past_30_samples():
    from mjx_quad.sweep_result import mean_ci95
    x = np.arange(32.0)
    t31 = 2.0395134                       # scipy.stats.t.ppf(0.975, 31)
    assert mean_ci95(x)[1] == pytest.approx(t31 * x.std(ddof=1) / math.sqrt(32), rel=1e-5)
    x = np.arange(5.0)
    assert mean_ci95(x)[1] == pytest.approx(2.776 * x.std(ddof=1) / math.sqrt(5), rel=1e-6)


def test_csv_quotes_values_that_hold_commas(tmp_path):
    import csv
    from mjx_quad.sweep_result import _write_csv
    rows = [["run", "init_period"], ["0", str((0.4, 1.2))]]
    _write_csv(tmp_path / "s.csv", rows)
    assert list(csv.reader(open(tmp_path / "s.csv"))) == rows
    assert (tmp_path / "s.csv").read_text().splitlines()[0] == "run,init_period"
