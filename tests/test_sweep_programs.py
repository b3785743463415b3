"""Sweeps against `evolve` in distribution, and sweeps of more than one program. Apart from
test_sweep.py (whose module fixture compiles a 4-run sweep) so that the two files run on two
pytest-xdist workers."""

import dataclasses

import pytest

from mjx_quad import evolve
from mjx_quad.sweep import evolve_runs, run_configs
from mjx_quad.sweep_result import mean_ci95

from conftest import TINY


@pytest.mark.slow
def test_sweep_agrees_with_evolve_in_distribution():
    cfg = dataclasses.replace(TINY, trial_seconds=1.5, generations=2, seed=0)
    seeds = list(range(6))
    alone = [evolve(dataclasses.replace(cfg, seed=s), progress=None).best_fitness for s in seeds]
    swept = [r.best_fitness for r in evolve_runs(run_configs(cfg, seeds), progress=None)]
    ma, ca = mean_ci95(alone)
    ms, cs = mean_ci95(swept)
    assert abs(ma - ms) <= max(ca, cs), (alone, swept)


def test_champions_judge_each_run_under_its_own_program(tiny_result):
    """Runs of two programs (here another trial length) are each re-tried under their own."""
    from mjx_quad.sweep import champions
    other = dataclasses.replace(tiny_result, config=dataclasses.replace(
        tiny_result.config, trial_seconds=0.3))
    alone, mixed = champions([other], k=0), champions([tiny_result, other], k=0)
    assert mixed[1]["distance"] == alone[0]["distance"]
    assert mixed[1]["retrial"]["mean"] == alone[0]["retrial"]["mean"]
    assert mixed[0]["distance"] == champions([tiny_result], k=0)[0]["distance"]
    assert mixed[0]["distance"] != mixed[1]["distance"]
