
import logging
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad import Config, Result, ResultError, body, evaluate, evolve, rollout, xla
import mjx_quad.evolution as evolve_mod

from conftest import TINY, TINY_TRIALS


def test_history_shapes_and_invariants(tiny_result):
    h = tiny_result.history
    for k in ("best", "mean", "min", "best_so_far", "best_distance", "unstable"):
        assert h[k].shape == (TINY.generations,), k
    assert h["best_genome"].shape == (TINY.generations, TINY.genome_size)
    assert np.all(np.diff(h["best_so_far"]) >= 0)
    assert np.all(h["min"] <= h["mean"]) and np.all(h["mean"] <= h["best"])
    assert np.all(np.isfinite(h["best"]))
    assert tiny_result.final_population.shape == (TINY.population, TINY.genome_size)
    assert tiny_result.best_fitness == pytest.approx(h["best_so_far"][-1])
    assert len(tiny_result.fragility["distances"]) == TINY.retrials


def test_same_seed_same_history(tiny_result, monkeypatch):
    """Also with the re-trials' program compiled in the background (a GPU's way)."""
    monkeypatch.setattr(evolve_mod, "_host_idle_while_running", lambda: True)
    again = evolve(TINY, progress=None)
    for k, v in tiny_result.history.items():
        np.testing.assert_array_equal(again.history[k], v, err_msg=k)
    np.testing.assert_array_equal(again.best_genome, tiny_result.best_genome)
    assert again.fragility == tiny_result.fragility


def test_re_trials_on_an_own_model(tiny_result, monkeypatch):
    """`evolve(mj_model=...)`'s re-trials (an mjx.Model was an unhashable lru_cache key), compiled
    in the background as on a GPU and then served to the final call: the default model's."""
    mx = rollout.make_mjx_model(TINY, body.load_mj_model())
    monkeypatch.setattr(evolve_mod, "_host_idle_while_running", lambda: True)
    evolve_mod._precompile_retrials(TINY, mx).join()
    own = evolve_mod.retrial(TINY, tiny_result.best_genome, mx=mx)
    assert own == tiny_result.fragility


def test_retrial_and_evaluate_check_their_arguments():
    g = np.zeros(TINY.genome_size, np.float32)
    for kw, msg in ((dict(n=0), "n must be"), (dict(angle=-0.1), "angle must"),
                    (dict(key=5), "PRNG key")):
        with pytest.raises(ValueError, match=msg):
            evolve_mod.retrial(TINY, g, **kw)
    with pytest.raises(ResultError, match="does not fit"):
        evolve_mod.retrial(TINY, g[:10])
    with pytest.raises(ValueError, match="PRNG key"):
        evaluate(TINY, g[None], key=np.zeros(2, np.int32))
    with pytest.raises(ValueError, match="2\\*\\*31"):
        Config(trial_seconds=2e7)


def test_run_chunks_dispatch_order(monkeypatch):
    """`dispatched` (where `evolve` starts the re-trials' compile) runs once, after the first
    chunk's call returned and before the loop waits for it. Without `overlap_s` each chunk is
    dispatched after the one before it was handed out; with it (short chunks), before."""
    for overlap, want in ((None, [("run", 0), "go", ("chunk", 2), ("run", 1), ("chunk", 3),
                                  ("run", 2), ("chunk", 4)]),
                          (60.0, [("run", 0), "go", ("run", 1), ("chunk", 2), ("run", 2),
                                  ("chunk", 3), ("chunk", 4)])):
        events = []

        def run(state, params):
            events.append(("run", state))
            return state + 1, {"m": jnp.float32(state)}

        loop = evolve_mod.run_chunks(run, 0, None, 2, 5, dispatched=lambda: events.append("go"),
                                     overlap_s=overlap)
        for c, state, metrics, _ in loop:
            events.append(("chunk", c))
            assert state == c - 1 and float(metrics["m"]) == c - 2
        assert events == want, overlap
    assert list(evolve_mod.run_chunks(run, 0, None, 3, 3, overlap_s=60.0)) == []

    # the bound is on the device's time: a first call that compiles for longer than it still
    # overlaps the next chunk, and a chunk that runs for longer than it does not
    def slow(state, params):
        events.append(("run", state))
        if state == 0:
            time.sleep(0.3)                          # the first call's trace and compile
        return state + 1, {"m": jnp.float32(state)}

    def wait(metrics):                               # chunk 1 runs 0.3 s on the "device"
        if float(metrics["m"]) == 1:
            time.sleep(0.3)

    monkeypatch.setattr(evolve_mod, "_wait", wait)
    events = []
    for c, _, _, dt in evolve_mod.run_chunks(slow, 0, None, 0, 3, overlap_s=0.2):
        events.append(("chunk", c))
        assert dt >= 0.3 if c < 2 else dt < 0.3
    assert events == [("run", 0), ("run", 1), ("chunk", 0), ("chunk", 1), ("run", 2),
                      ("chunk", 2)]


def test_precompile_serves_the_later_call(caplog):
    """A program compiled by `precompile` is not compiled again by the call after `join`."""
    f = xla.jit(lambda x: jnp.cumsum(jnp.sin(x)) * 3)
    x = jnp.arange(5.0)
    evolve_mod.precompile(f, x).join()
    with jax.log_compiles(True), caplog.at_level(logging.DEBUG):
        y = f(x)
    assert not [r for r in caplog.records if "Finished XLA compilation" in r.getMessage()]
    with jax.log_compiles(True), caplog.at_level(logging.DEBUG):   # the log does show a compile
        f(jnp.arange(6.0))
    assert [r for r in caplog.records if "Finished XLA compilation" in r.getMessage()]
    np.testing.assert_allclose(y, np.cumsum(np.sin(np.arange(5.0))) * 3, rtol=1e-6)


@pytest.mark.xla_opt   # evolve's chunk and evaluate's program give the same bits
def test_evaluate_reproduces_recorded_fitness(tiny_result):
    r = tiny_result
    f = evaluate(TINY, r.best_population, r.best_trial_key)
    assert f[r.best_index] == pytest.approx(r.best_fitness, rel=0, abs=0)
    g = evaluate(TINY, r.final_population, r.final_trial_key)
    fresh = slice(TINY.num_elites, None)   # elite slots hold carried scores
    np.testing.assert_array_equal(g[fresh], r.final_fitness[fresh])


def test_elites_survive_unchanged():
    cfg = TINY
    mx = evolve_mod._default_model(cfg)
    gen = jax.jit(evolve_mod.make_generation(cfg, mx))
    s0 = evolve_mod.init_state(cfg)
    s1, m1 = gen(s0, evolve_mod.params_from_config(cfg))
    s2, m2 = gen(s1, evolve_mod.params_from_config(cfg))
    order = np.argsort(-np.asarray(s1.last_fitness), kind="stable")
    e = cfg.num_elites
    np.testing.assert_array_equal(np.asarray(s1.population[:e]), np.asarray(s0.population)[order[:e]])
    np.testing.assert_array_equal(np.asarray(s1.carried_fitness[:e]), np.asarray(s1.last_fitness)[order[:e]])
    # carried forward, not re-scored: the elites' fitness in generation 2 is the recorded one
    np.testing.assert_array_equal(np.asarray(s2.last_fitness[:e]), np.asarray(s1.carried_fitness[:e]))
    assert s2.population.shape == s0.population.shape


@pytest.mark.xla_opt   # the evolution's scoring and a fresh one give the same bits
def test_trials_rescore_elites():
    r = evolve(TINY_TRIALS, progress=None)
    assert TINY_TRIALS.rescore_elites
    f = evaluate(TINY_TRIALS, r.final_population, r.final_trial_key)
    np.testing.assert_array_equal(f, r.final_fitness)          # every slot freshly scored
    assert np.all(np.diff(r.history["best_so_far"]) >= 0)


def test_short_run_improves_on_first_generation():
    cfg = Config(population=10, generations=6, chunk=3, trial_seconds=1.0, retrials=2, seed=1)
    r = evolve(cfg, progress=None)
    assert r.history["best_so_far"][-1] > r.history["best"][0]
    assert r.history["mean"][-1] > r.history["mean"][0]


def test_result_round_trip(tiny_result, tmp_path):
    path = tiny_result.save(tmp_path / "run")
    back = Result.load(path)
    assert back.config == TINY
    np.testing.assert_array_equal(back.best_genome, tiny_result.best_genome)
    np.testing.assert_array_equal(back.history["best"], tiny_result.history["best"])
    assert (path / "history.csv").read_text().startswith("generation,")
    # overwrite in place works, and a result of another layout is refused
    tiny_result.save(path)
    cfg_text = (path / "config.json").read_text().replace('"minimal"', '"full"')
    (path / "config.json").write_text(cfg_text)
    with pytest.raises(ResultError, match="genome"):
        Result.load(path)
    with pytest.raises(ResultError, match="missing"):
        Result.load(tmp_path / "nowhere")


def test_evaluate_rejects_wrong_shape():
    with pytest.raises(ValueError, match="67"):
        evaluate(TINY, np.zeros((3, 180)))
