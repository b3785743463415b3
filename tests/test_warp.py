"""`Config.impl="warp"`: MJX-Warp physics behind the same rollout, GA and sweep code.

Runs on the CPU (Warp compiles its kernels for the CPU too) when the `warp-lang` package is
installed (`pip install -e ".[warp]"`; `.ci/run` installs it); otherwise these tests are skipped,
except the one that checks the message a user without Warp gets.
"""

import dataclasses
import importlib.util
import json
import os
import re
import subprocess
import sys
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import TINY, cpu_devices_env

from mjx_quad import Config, Result, analysis, evolve, replay, rollout, sweep

WALKER = "examples/walk-h100-seed3"
HAVE_WARP = importlib.util.find_spec("warp") is not None
needs_warp = pytest.mark.skipif(not HAVE_WARP, reason="warp-lang is not installed "
                                "(pip install -e '.[warp]')")
TINY_WARP = dataclasses.replace(TINY, impl="warp", generations=2)


def test_without_warp_the_error_says_what_to_install(monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "warp" else real(name, *a))
    with pytest.raises(ImportError, match=r"mujoco-mjx\[warp\].*impl='jax'"):
        rollout.make_mjx_model(Config(impl="warp"))


def test_a_warp_config_with_a_model_made_elsewhere_is_refused():
    mx = rollout.make_mjx_model(Config())           # an MJX-JAX model
    with pytest.raises(ValueError, match="must come from rollout.make_mjx_model"):
        rollout.initial_data(Config(impl="warp"), mx, 4)


@needs_warp
def test_warp_graph_mode_is_read_from_the_environment_and_checked(monkeypatch):
    import warp
    monkeypatch.setenv(rollout.WARP_GRAPH_ENV, "none")
    with warnings.catch_warnings():
        warnings.simplefilter("error", rollout.NondeterminismWarning)   # none on the CPU
        mx = rollout.make_mjx_model(Config(impl="warp"))
    assert mx.opt._impl.graph_mode == warp.JaxCallableGraphMode.NONE
    monkeypatch.setenv(rollout.WARP_GRAPH_ENV, "fast")
    with pytest.raises(ValueError, match="MJX_QUAD_WARP_GRAPH='fast': use one of none, jax"):
        rollout.make_mjx_model(Config(impl="warp"))


@needs_warp
def test_on_a_gpu_warp_warns_it_is_not_deterministic_and_refuses_jax_graphs(monkeypatch):
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    monkeypatch.delenv(rollout.WARP_GRAPH_ENV, raising=False)
    with pytest.warns(rollout.NondeterminismWarning, match="not deterministic") as seen:
        rollout.make_mjx_model(Config(impl="warp"))
    assert "asks Warp" not in str(seen[0].message)
    monkeypatch.setenv(rollout.WARP_GRAPH_ENV, "jax")
    with pytest.warns(rollout.NondeterminismWarning, match="impl='jax' for reproducible"), \
            pytest.raises(ValueError, match="does not run inside a trial's lax.scan on a GPU"):
        rollout.make_mjx_model(Config(impl="warp"))


@needs_warp
def test_the_warp_deterministic_switch_reaches_mjx_warps_kernel_modules():
    """The mode must be set before MJX's import creates the modules; checked in a fresh process."""
    code = ("import mjx_quad.evolution, warp; from warp._src.context import user_modules as u; "
            "modes = {int(m.options['deterministic']) for n, m in u.items() if 'mujoco_warp' in n}; "
            "print(len([n for n in u if 'mujoco_warp' in n]), sorted(modes))")
    env = dict(os.environ, MJX_QUAD_WARP_DETERMINISTIC="1")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True).stdout.split("\n")[-2]
    count, modes = out.split(" ", 1)
    assert int(count) > 10 and modes == "[1]"     # every module: RUN_TO_RUN
    # too late once MJX is imported, and a value that is not 0 or 1: clear errors, not no effect
    for code, env["MJX_QUAD_WARP_DETERMINISTIC"], msg in (
            ("from mujoco import mjx; import mjx_quad", "1", "must act before mujoco.mjx"),
            ("import mjx_quad", "yes", "use 1 .on. or 0 .off.")):
        p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
        assert p.returncode != 0 and re.search(msg, p.stderr), p.stderr[-500:]


@pytest.fixture(scope="module")
def walker():
    return Result.load(os.path.join(os.path.dirname(__file__), "..", WALKER))


@needs_warp
def test_contact_room_counts_every_robot_of_every_run():
    cfg = Config(impl="warp")
    mx = rollout.make_mjx_model(cfg)
    per_robot = rollout.initial_data(cfg, mx, 1)._impl.contact__dist.shape[0]
    assert per_robot == 17       # the asset's explicit floor pairs, as MJX-JAX allocates them
    seen = []

    def one(x):
        seen.append(rollout.initial_data(cfg, mx, 5)._impl.contact__dist.shape[0])
        return x

    jax.vmap(one, axis_name=rollout.RUNS_AXIS)(jnp.zeros(3))
    assert seen == [3 * 5 * per_robot]
    # MJX-JAX's template is one robot's Data, broadcast by the trial's vmap
    jd = rollout.initial_data(Config(), rollout.make_mjx_model(Config()), 5)
    assert jd.impl.value == "jax" and jd._impl.contact.dist.shape == (per_robot,)


@needs_warp
def test_a_walker_walks_as_far_on_warp_as_on_jax_and_the_c_engine(walker):
    # 4 perturbed 2 s trials of the saved walker on each engine: the means agree within 5%
    cfg = dataclasses.replace(walker.config, trial_seconds=2.0)
    pert = analysis.perturbations(jax.random.PRNGKey(5), 4, 0.01)
    means = {}
    for name, c, engine in (("native", cfg, "native"), ("jax", cfg, "mjx"),
                            ("warp", dataclasses.replace(cfg, impl="warp"), "mjx")):
        d, bad = replay.distances(c, walker.best_genome, pert, engine=engine)
        assert not bad.any(), name
        means[name] = float(d.mean())
    assert means["native"] > 0.3, means          # it walks in 2 s
    assert means["warp"] == pytest.approx(means["native"], rel=0.05), means
    assert means["warp"] == pytest.approx(means["jax"], rel=0.05), means


@needs_warp
def test_warp_evolution_is_reproducible_and_a_sweep_gives_each_run_its_own():
    a = evolve(TINY_WARP, progress=None)
    b = evolve(TINY_WARP, progress=None)
    for k, v in a.history.items():
        np.testing.assert_array_equal(b.history[k], v, err_msg=k)
    assert np.all(np.isfinite(a.history["best"])) and a.history["unstable"].sum() == 0
    np.testing.assert_array_equal(a.best_genome, b.best_genome)
    # two seeds in one vmapped sweep program (worlds of both runs in one MJX-Warp batch)
    configs = sweep.run_configs(TINY_WARP, [3, 4])
    runs = sweep.evolve_runs(configs, progress=None)
    assert [r.config.seed for r in runs] == [3, 4]
    assert not np.array_equal(runs[0].history["best"], runs[1].history["best"])
    np.testing.assert_allclose(runs[0].history["best"], a.history["best"], rtol=1e-4)


SHARDED_WARP = """
import json, sys
sys.path.insert(0, {root!r}); sys.path.insert(0, {tests!r})
import dataclasses, jax
from conftest import TINY
from mjx_quad.sweep import evolve_runs, run_configs
assert len(jax.devices()) == 2, jax.devices()
configs = run_configs(dataclasses.replace(TINY, impl="warp", generations=2), [3, 4])
both = evolve_runs(configs, progress=None)
one = evolve_runs(configs, progress=None, devices=jax.devices()[:1])
print(json.dumps([[r.history["best"].tolist() for r in rs] for rs in (both, one)]))
"""


@needs_warp
@pytest.mark.slow
def test_a_warp_sweep_sharded_over_two_devices_equals_one_device():
    env = cpu_devices_env(2)
    tests = os.path.dirname(os.path.abspath(__file__))
    code = SHARDED_WARP.format(root=os.path.dirname(tests), tests=tests)
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    both, one = json.loads(p.stdout.strip().splitlines()[-1])
    assert both != [[0.0, 0.0], [0.0, 0.0]]
    np.testing.assert_array_equal(np.array(both), np.array(one))   # Warp: layout-independent
