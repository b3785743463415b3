"""Sweeps: a run inside a vmapped, sharded program computes what `evolve` computes alone."""

import dataclasses
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mjx_quad import ConfigError, cli, evolution
from mjx_quad.sweep import evolve_runs, run_configs, sweep
from mjx_quad.sweep_result import SweepResult, mean_ci95, plateau_generation
from mjx_quad.sweep_spec import load_spec

from conftest import TINY, cpu_devices_env, run_notebook

ROOT = Path(__file__).resolve().parent.parent
SEEDS = [3, 4]
GRID = {"friction": [0.2, 0.5]}


@pytest.fixture(scope="module")
def four_runs():
    return evolve_runs(run_configs(TINY, SEEDS, GRID), progress=None)


def _two_points(runs, name: str) -> SweepResult:
    """`four_runs` as the sweep they are: GRID's two frictions, two seeds each."""
    return SweepResult(name=name, base=TINY, grid=GRID, seeds=SEEDS,
                       points=[{"friction": 0.2}, {"friction": 0.5}], point_of_run=[0, 0, 1, 1],
                       results=runs)


def test_run_in_sweep_matches_evolve_alone(four_runs, tiny_result):
    # The batched program may round differently from the single run (XLA compiles another
    # shape; here friction is a batched array). On these short trials the difference stays at
    # float32 rounding; on long, chaotic trials only the distribution agrees (next test).
    r = four_runs[0]
    assert r.config == TINY          # friction 0.2, seed 3
    for k in ("best", "mean", "min", "best_so_far", "best_distance"):
        np.testing.assert_allclose(r.history[k], tiny_result.history[k], rtol=1e-4, atol=1e-7,
                                   err_msg=k)
    np.testing.assert_allclose(r.best_genome, tiny_result.best_genome, rtol=1e-5, atol=1e-6)


def test_runs_differ_by_seed_and_parameter(four_runs):
    assert [(r.config.friction, r.config.seed) for r in four_runs] == [
        (0.2, 3), (0.2, 4), (0.5, 3), (0.5, 4)]
    bests = [r.history["best"].tobytes() for r in four_runs]
    assert len(set(bests)) == 4


def test_retrials_compiled_meanwhile_give_the_same_results(four_runs, monkeypatch):
    """With the re-trials' program compiled in the background (a GPU's way): the same Results."""
    monkeypatch.setattr(evolution, "_host_idle_while_running", lambda: True)
    again = evolve_runs(run_configs(TINY, SEEDS, GRID), progress=None)
    assert [r.fragility for r in again] == [r.fragility for r in four_runs]
    for a, b in zip(again, four_runs):
        np.testing.assert_array_equal(a.history["best"], b.history["best"])


SHARDED = """
import json, os, sys
sys.path.insert(0, {root!r}); sys.path.insert(0, {tests!r})
import jax
from conftest import TINY
from mjx_quad.sweep import evolve_runs, run_configs
assert len(jax.devices()) == 4, jax.devices()
rs = evolve_runs(run_configs(TINY, {seeds}, {grid}), progress=None)
print(json.dumps([r.history["best"].tolist() + r.history["mean"].tolist() for r in rs]))
"""


def test_sharded_over_four_devices_equals_unsharded(four_runs):
    env = cpu_devices_env(4)
    code = SHARDED.format(root=str(ROOT), tests=str(ROOT / "tests"), seeds=SEEDS, grid=GRID)
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    sharded = np.array(json.loads(p.stdout.strip().splitlines()[-1]))
    local = np.array([r.history["best"].tolist() + r.history["mean"].tolist() for r in four_runs])
    # each device runs a quarter of the batch: the same numbers up to float32 rounding, which the
    # trials' chaos can grow (seen: 0.1% on 2 of the 32 values); another run would be far off
    np.testing.assert_allclose(sharded, local, rtol=1e-2, atol=1e-7)


def test_sweep_result_round_trip_and_stats(four_runs, tmp_path):
    sr = _two_points(four_runs, "t")
    stats = sr.point_stats()
    assert [s["runs"] for s in stats] == [2, 2]
    m, ci = mean_ci95([four_runs[0].best_fitness, four_runs[1].best_fitness])
    assert stats[0]["fitness_mean"] == pytest.approx(m) and stats[0]["fitness_ci95"] == pytest.approx(ci)
    assert [s["runs_without_stable_genome"] for s in stats] == [0, 0]
    # a run that never scored a stable genome found no walker: fitness 0, not its placeholder -1
    lost = dataclasses.replace(four_runs[1], best_fitness=-1.0, best_generation=-1)
    lost_sr = dataclasses.replace(sr, results=[four_runs[0], lost, *four_runs[2:]])
    lost_stats = lost_sr.point_stats()
    lost_sr.save(tmp_path / "lost")      # its summary row agrees with the point's statistics
    row = (tmp_path / "lost" / "summary.csv").read_text().splitlines()[2].split(",")
    assert row[4:] == ["0", "0", "0", "-1"]
    assert lost_stats[0]["runs_without_stable_genome"] == 1
    m, _ = mean_ci95([four_runs[0].best_fitness, 0.0])
    assert lost_stats[0]["fitness_mean"] == pytest.approx(m)
    assert lost_stats[0]["retrial_distance_mean"] == pytest.approx(
        four_runs[0].fragility["mean"] / 2)
    sr.save(tmp_path / "sw")
    back = SweepResult.load(tmp_path / "sw")
    np.testing.assert_array_equal(back.results[3].history["best"], four_runs[3].history["best"])
    lines = (tmp_path / "sw" / "summary.csv").read_text().splitlines()
    assert lines[0] == ("run,point,seed,friction,best_fitness,retrial_mean,retrial_std,"
                        "best_generation")
    assert len(lines) == 5


def test_statistics_helpers():
    m, ci = mean_ci95([1.0, 2.0, 3.0])
    assert m == 2.0 and ci == pytest.approx(4.303 * 1.0 / np.sqrt(3), rel=1e-4)
    m, ci = mean_ci95([5.0])
    assert m == 5.0 and np.isnan(ci)          # one seed: no interval, not a zero-width one
    assert plateau_generation(np.array([0.0, 0.5, 0.96, 1.0])) == 2
    assert np.isnan(plateau_generation(np.zeros(4)))   # never above 0: no plateau, not gen 4


def test_shape_fields_become_separate_programs(four_runs):
    sr = sweep(TINY, {"friction": [0.2, 0.5], "trial_seconds": [0.5]}, seeds=SEEDS, progress=None)
    assert len(sr.results) == 4 and sr.point_of_run == [0, 0, 1, 1]
    for a, b in zip(sr.results, four_runs):     # the same program as four_runs: same numbers
        np.testing.assert_array_equal(a.history["best"], b.history["best"])
    with pytest.raises(ConfigError, match="pitch"):
        sweep(TINY, {"pitch": [0.1, 0.9]}, seeds=[0], progress=None)
    with pytest.raises(ConfigError, match="frictoin"):
        sweep(TINY, {"frictoin": [0.1]}, seeds=[0], progress=None)


@pytest.mark.parametrize("name", ["friction", "pitch", "strength", "inputs", "standing", "carpet", "rough",
                                  "head", "cpg", "legs", "coevolve-legs", "steer"])
def test_sweep_files_load(name):
    full = load_spec(ROOT / "sweeps" / f"{name}.toml")
    tiny = load_spec(ROOT / "sweeps" / f"{name}.toml", tiny=True)
    assert len(full.seeds) == 8 and full.config.population == 30
    assert tiny.config.population < 10 and len(tiny.seeds) <= 2
    assert set(tiny.grid) == set(full.grid) and full.grid


def test_bad_sweep_file_is_named(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('preset = "paper"\n[grid]\npitch = [0.0, 2.0]\n')
    with pytest.raises(ConfigError, match="bad.toml.*pitch"):
        load_spec(bad)
    bad.write_text("this is = = not toml")
    with pytest.raises(ConfigError, match="TOML"):
        load_spec(bad)
    for text, match in (("config = 3", "config must be a table"),
                        ("grid = [1]", "grid must be a table"),
                        ("seeds = true", "seeds must be a positive integer"),
                        ("[config]\nseed = 4", "seed is not used"),
                        ("[tiny.config]\nseed = 4", "seed is not used"),
                        ("[tiny]\ngrid = 2", "tiny.grid must be a table")):
        bad.write_text(text + "\n")
        with pytest.raises(ConfigError, match=match):
            load_spec(bad, tiny="[tiny" in text)


def test_bad_seeds_are_refused_before_running():
    for seeds in ([], [3, 3]):
        with pytest.raises(ConfigError, match="seeds must be distinct"):
            sweep(TINY, GRID, seeds, progress=None)


def test_cli_sweep_tiny_writes_figures(tmp_path, capsys):
    out = tmp_path / "fr"
    assert cli.main(["sweep", str(ROOT / "sweeps" / "friction.toml"), "--tiny", "-o", str(out)]) == 0
    for name in ("sweep.json", "summary.csv", "points.csv", "final_fitness.png", "curves.png"):
        assert (out / name).is_file(), name
    assert (out / "final_fitness.png").stat().st_size > 10_000
    assert "friction=0.1" in capsys.readouterr().out
    assert len(SweepResult.load(out).results) == 4


def test_figures_draw_a_two_field_grid_as_one_line_a_value(four_runs, tmp_path):
    from mjx_quad.sweep_figures import _axes_of, final_fitness_figure
    two = SweepResult(name="t", base=TINY, grid={"pitch": [0.0], "friction": [0.2, 0.5]},
                      seeds=SEEDS, points=[{"pitch": 0.0, "friction": 0.2},
                                           {"pitch": 0.0, "friction": 0.5}],
                      point_of_run=[0, 0, 1, 1], results=four_runs)
    assert _axes_of(two) == ("pitch", "friction")
    assert _axes_of(dataclasses.replace(two, grid=GRID)) == ("friction", None)
    assert _axes_of(dataclasses.replace(two, grid={"inputs": ["full", "minimal"]})) == (None, None)
    assert _axes_of(dataclasses.replace(two, grid={"inputs": ["full"], "friction": [0.2]})) == (
        "friction", "inputs")
    assert final_fitness_figure(two, tmp_path / "f.png").stat().st_size > 10_000


def test_gait_census_of_a_saved_sweep(four_runs, tmp_path, capsys):
    from mjx_quad.sweep_gaits import champion_gait
    sr = _two_points(four_runs, "t")
    sr.save(tmp_path / "sw")
    assert cli.main(["gaits", str(tmp_path / "sw")]) == 0
    assert "friction=0.5: " in capsys.readouterr().out
    rows = (tmp_path / "sw" / "gaits.csv").read_text().splitlines()
    points = (tmp_path / "sw" / "gait_points.csv").read_text().splitlines()
    assert len(rows) == 5 and len(points) == 3 and points[1].startswith("0.2,2,")
    row = dict(zip(rows[0].split(","), rows[1].split(",")))
    # its fitness was its distance squared (MJX), here replayed on the C engine
    assert float(row["distance"]) == pytest.approx(np.sqrt(four_runs[0].best_fitness), abs=2e-3)
    assert all(0 <= float(row[f"{leg}_duty"]) <= 1 for leg in ("fl", "fr", "rl", "rr"))
    # the lockstep replays give each champion's own row, to the bit
    from mjx_quad.sweep_gaits import sweep_gaits
    for row, r in zip(sweep_gaits(sr), sr.results):
        assert {k: row[k] for k in row if k not in ("run", "seed", "friction")} == \
            champion_gait(r.config, r.best_genome)
    # a genome whose networks are silent holds its joints: no swing
    still = np.array(four_runs[0].best_genome)
    still[:TINY.num_weights] = 0.0
    g = champion_gait(TINY, still)
    assert max(v for k, v in g.items() if k.endswith("_swing")) < 0.05
    assert cli.main(["gaits", str(tmp_path / "sw"), "--engine", "bogus"]) == 2


def test_transfer_re_tries_each_points_champions_at_every_value(four_runs, tmp_path, capsys):
    import jax
    from mjx_quad import analysis, replay
    from mjx_quad.sweep_transfer import KEY, transfer
    sr = _two_points(four_runs, "t")
    values, m = transfer(sr, "friction", n=2)
    assert values == [0.2, 0.5] and m.shape == (2, 2)
    # a point's own value: its champions' own re-trials
    pert = analysis.perturbations(jax.random.PRNGKey(KEY), 2, TINY.retrial_angle)
    own = [replay.distances(r.config, r.best_genome, pert)[0] for r in four_runs[2:]]
    assert m[1, 1] == pytest.approx(np.mean(own), abs=1e-6)
    assert m[1, 0] != m[1, 1]      # the other friction moves them otherwise
    sr.save(tmp_path / "sw")
    assert cli.main(["transfer", str(tmp_path / "sw"), "--field", "friction", "--retrials",
                     "1"]) == 0
    assert (tmp_path / "sw" / "transfer_friction.png").stat().st_size > 10_000
    lines = (tmp_path / "sw" / "transfer_friction.csv").read_text().splitlines()
    assert lines[0] == "point,friction=0.2,friction=0.5" and len(lines) == 3
    # with another swept field the heat map has a panel for each of its values
    from mjx_quad.sweep_transfer import figure, panels
    assert panels(sr, "friction") == [("", [0, 1])]
    both = dataclasses.replace(sr, points=[{"friction": 0.2, "pitch": 0.0},
                                           {"friction": 0.5, "pitch": 0.1}])
    assert panels(both, "friction") == [("pitch=0.0", [0]), ("pitch=0.1", [1])]
    assert figure(both, "friction", values, m, tmp_path / "two.png").stat().st_size > 10_000
    capsys.readouterr()
    assert cli.main(["transfer", str(tmp_path / "sw"), "--field", "pitch"]) == 2
    assert "not a field this sweep varies" in capsys.readouterr().err
    with pytest.raises(ValueError, match="changes the genome's size"):
        transfer(dataclasses.replace(sr, grid={"hidden": [TINY.hidden_size, 2]}), "hidden")
    # a summary without its runs (as examples/ keeps them) is named as such
    shutil.rmtree(tmp_path / "sw" / "runs")
    assert cli.main(["transfer", str(tmp_path / "sw"), "--field", "friction"]) == 2
    assert "not its runs" in capsys.readouterr().err


def test_transfer_on_mjx_batches_every_pair_as_the_c_engine_replays_them(four_runs,
                                                                          monkeypatch):
    from mjx_quad import sweep_transfer
    sr = _two_points(four_runs, "t")
    # 8 (champion, value) pairs in slices of 3 runs: the last slice is padded
    monkeypatch.setattr(sweep_transfer, "MAX_TRIALS", 6)
    _, on_mjx = sweep_transfer.transfer(sr, "friction", n=2, engine="mjx")
    _, on_c = sweep_transfer.transfer(sr, "friction", n=2)
    np.testing.assert_allclose(on_mjx, on_c, atol=2e-3)
    assert np.abs(on_c).max() > 1e-2


def test_sweeps_notebook_on_a_saved_sweep(four_runs, tmp_path):
    sr = _two_points(four_runs, "friction")
    sr.save(tmp_path / "sw")
    env = {"MJX_QUAD_SWEEP_DIR": str(tmp_path / "sw"), "MJX_QUAD_OUT": str(tmp_path / "figs")}
    text, images = run_notebook("sweeps.ipynb", env, tmp_path)
    assert images == 3
    assert "friction: 4 runs" in text and "fitness_ci95" in text
    assert (tmp_path / "figs" / "final_fitness.png").stat().st_size > 10_000
    assert (tmp_path / "figs" / "curves.png").is_file()
    assert "point 2/2 (friction=0.5)" in text    # the transfer's progress lines
    assert (tmp_path / "figs" / "transfer_friction.png").stat().st_size > 10_000


@pytest.mark.slow
def test_memory_plan_splits_runs_before_running(four_runs, monkeypatch):
    from mjx_quad import sweep as sweep_mod
    key = next(k for k in sweep_mod._COMPILED if k[2] == 4)
    need4 = sweep_mod._planned_bytes(sweep_mod._COMPILED[key])
    if need4 is None:
        pytest.skip("this backend reports no memory analysis")
    # a device that holds a program of 2 runs but not one of 4: the sweep runs in groups of 2
    monkeypatch.setattr(sweep_mod, "_device_limit", lambda d: int(0.7 * need4 / 0.85))
    rs = evolve_runs(run_configs(TINY, SEEDS, GRID), progress=None)
    assert [r.timing["runs_in_program"] for r in rs] == [2, 2, 2, 2]
    for a, b in zip(rs, four_runs):
        np.testing.assert_allclose(a.history["best"], b.history["best"], rtol=1e-4, atol=1e-7)
    # a device too small for even one run: refused up front with the size that would be needed
    monkeypatch.setattr(sweep_mod, "_device_limit", lambda d: 1000)
    with pytest.raises(MemoryError, match="GiB"):
        evolve_runs(run_configs(TINY, SEEDS, GRID), progress=None)


def test_champions_choose_on_selection_trials_and_report_held_out_ones(four_runs):
    from mjx_quad import evolution
    from mjx_quad.sweep import champions
    champs = champions(four_runs)
    assert len(champs) == len(four_runs)
    for r, c in zip(four_runs, champs):
        cands = [r.best_genome, *r.final_population[np.argsort(-r.final_fitness, kind="stable")]]
        assert 0 <= c["candidate"] < len(cands)
        np.testing.assert_array_equal(c["genome"], np.asarray(cands[c["candidate"]], np.float32))
        # reported on the run's standard re-trials: what `evolution.retrial` gives that genome
        alone = evolution.retrial(r.config, c["genome"])
        np.testing.assert_allclose(c["retrial"]["mean"], alone["mean"], rtol=1e-3, atol=1e-5)
        assert np.isfinite(c["distance"]) and c["selection"]["mean"] >= -1.0
    # with no final-generation candidates the champion is the best-scored genome, and its
    # held-out re-trials are the ones stored in the Result
    only_best = champions(four_runs, k=0)
    for r, c in zip(four_runs, only_best):
        assert c["candidate"] == 0
        np.testing.assert_allclose(c["retrial"]["mean"], r.fragility["mean"], rtol=1e-3, atol=1e-5)
