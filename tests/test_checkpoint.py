"""Checkpoints and resume: the store on its own, resumed runs against uninterrupted ones, and real
`mjx-quad evolve` processes killed with SIGKILL or stopped with SIGINT.

The configs here differ from TINY only in fields that are not compiled (generations,
checkpointing), so they share its compiled programs. The `mjx-quad` processes it starts load
them from the test run's persistent compilation cache (conftest.XLA_CACHE), not recompile them.
"""

import dataclasses
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import jax
import numpy as np
import pytest

from mjx_quad import Result, evolve
from mjx_quad import checkpoint as ckpt
from mjx_quad import evolution
from mjx_quad.evolution import init_state

from conftest import TINY, XLA_CACHE as CACHE

REPO = Path(__file__).resolve().parent.parent

# 8 generations in chunks of 2, a checkpoint after every chunk, the last 3 kept
CK = dataclasses.replace(TINY, generations=8, checkpoint_every=2)
# the processes that are killed run the same as these command-line options; 80 generations, so
# that a kill up to 0.8 s after a checkpoint lands inside the run (a 24-generation run once ended
# first on a CI machine: about 25 ms a generation once compiled)
KILL = dataclasses.replace(TINY, generations=80, checkpoint_every=2)
KILL_ARGS = ["--preset", "paper", "--population", "6", "--generations", "80", "--trial-seconds",
             "0.5", "--seed", "3", "--set", "elite_fraction=0.34", "--set", "chunk=2",
             "--set", "retrials=2", "--checkpoint-every", "2"]


def assert_same_run(a: Result, b: Result):
    assert a.config == b.config
    assert sorted(a.history) == sorted(b.history)
    for k, v in a.history.items():
        np.testing.assert_array_equal(b.history[k], v, err_msg=k)
    for k in ("best_genome", "best_population", "best_trial_key", "final_population",
              "final_fitness", "final_trial_key"):
        np.testing.assert_array_equal(getattr(b, k), getattr(a, k), err_msg=k)
    assert (a.best_fitness, a.best_generation, a.best_index) == (
        b.best_fitness, b.best_generation, b.best_index)
    assert a.fragility == b.fragility


def csv_rows(run_dir: Path) -> np.ndarray:
    return np.loadtxt(run_dir / "history.csv", delimiter=",", skiprows=1, ndmin=2)


def _largest_file(path: Path) -> Path:
    return max((p for p in path.rglob("*") if p.is_file()), key=lambda p: p.stat().st_size)


# ---- the store on its own ------------------------------------------------------------------

def test_store_keeps_last_steps_and_skips_damaged_ones(tmp_path):
    state = jax.device_get(init_state(TINY))
    cfg = TINY.to_dict()
    with ckpt.Checkpoints(tmp_path, keep=3) as store:
        for step in range(1, 6):
            s = state.replace(generation=np.int32(step))
            store.save(step, s, {"best": np.arange(step, dtype=np.float32)}, cfg)
        assert store.steps() == [3, 4, 5]
    # a save killed half way leaves an orbax temporary directory: it is not a step
    (tmp_path / "checkpoints" / "6.orbax-checkpoint-tmp-123" / "state").mkdir(parents=True)
    template = jax.eval_shape(lambda: init_state(TINY))
    with ckpt.Checkpoints(tmp_path, keep=3) as store:
        r = store.restore(template, config=cfg)
        assert (r.step, r.skipped) == (5, [])
        assert type(r.state) is type(state) and int(r.state.generation) == 5
        for a, b in zip(jax.tree.leaves(r.state), jax.tree.leaves(state.replace(generation=np.int32(5)))):
            np.testing.assert_array_equal(a, b)
            assert a.dtype == b.dtype
        np.testing.assert_array_equal(r.history["best"], np.arange(5, dtype=np.float32))
        # truncate the biggest array file of step 5, break the metadata of step 4
        f = _largest_file(tmp_path / "checkpoints" / "5" / "state")
        f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
        (tmp_path / "checkpoints" / "4" / "meta" / "metadata").write_text('{"form')
        r = store.restore(template, config=cfg)
        assert r.step == 3 and int(r.state.generation) == 3
        assert len(r.skipped) == 2 and "checkpoints/5" in r.skipped[0] and "checkpoints/4" in r.skipped[1]
        # found by the step's file manifest, before orbax opens the truncated file
        assert f"file state/{f.relative_to(tmp_path / 'checkpoints' / '5' / 'state')}" in r.skipped[0]
        assert "bytes" in r.skipped[0]
        assert store.steps() == [3]                     # the damaged ones were moved aside
        assert len(list((tmp_path / ckpt.QUARANTINE).iterdir())) == 2
        store.save(4, state, {"best": np.zeros(4, np.float32)}, cfg)   # step 4 can be written again
        with pytest.raises(ckpt.CheckpointError, match=r"population: checkpoint 6, given 8"):
            store.restore(template, config={**cfg, "population": 8})
        other = jax.eval_shape(lambda: init_state(dataclasses.replace(TINY, inputs="full")))
        with pytest.raises(ckpt.CheckpointError, match="layout.*population"):
            store.restore(other)


def test_store_flips_a_byte_is_caught_by_checksum(tmp_path):
    tree = {"w": np.arange(64, dtype=np.float32).reshape(8, 8), "k": np.array([0, 7], np.uint32)}
    with ckpt.Checkpoints(tmp_path) as store:
        store.save(1, tree, {}, {"a": 1})
        store.save(2, {**tree, "w": tree["w"] + 1}, {}, {"a": 1})
    (tmp_path / "checkpoints" / "2" / ckpt.MANIFEST).unlink()   # as saved before manifests
    meta = tmp_path / "checkpoints" / "2" / "meta" / "metadata"
    text = meta.read_text()
    meta.write_text(text.replace('"state_sha256": "', '"state_sha256": "0'))   # arrays disagree
    with ckpt.Checkpoints(tmp_path) as store:
        r = store.restore(tree, config={"a": 1})
    assert r.step == 1 and "checksum" in r.skipped[0]
    np.testing.assert_array_equal(r.state["w"], tree["w"])
    # with its manifest, a flipped byte in any of a step's files is named before a restore
    with ckpt.Checkpoints(tmp_path) as store:
        store.save(2, tree, {}, {"a": 1})
    f = _largest_file(tmp_path / "checkpoints" / "2" / "state")
    data = bytearray(f.read_bytes())
    data[len(data) // 2] ^= 1
    f.write_bytes(bytes(data))
    with ckpt.Checkpoints(tmp_path) as store:
        r = store.restore(tree, config={"a": 1})
    assert r.step == 1 and "differs from when it was saved" in r.skipped[0]


def test_config_diff_names_nested_fields():
    assert ckpt.config_diff({"runs": [{"seed": 1}, {"seed": 2}]}, {"runs": [{"seed": 1}, {"seed": 3}]}) \
        == ["runs[1].seed: checkpoint 2, given 3"]
    assert ckpt.config_diff({"a": 1, "b": 2}, {"a": 1, "b": 5}, ignore=["b"]) == []
    assert ckpt.config_diff({"a": 1}, {"a": 1, "c": 0}) == ["c: absent from the checkpoint"]
    # a checkpoint from before `impl` existed ran MJX-JAX: it resumes as impl="jax" only
    old = {k: v for k, v in ckpt.jsonable(CK.to_dict()).items() if k != "impl"}
    assert ckpt.config_diff(old, ckpt.jsonable(CK.to_dict())) == []
    warp = ckpt.jsonable(dataclasses.replace(CK, impl="warp").to_dict())
    assert ckpt.config_diff(old, warp) == ["impl: absent from the checkpoint"]


def test_a_config_saved_before_its_newer_fields_loads_as_it_ran():
    """A checkpoint (or result) lacking fields added since loads with the values the older code
    ran with (`config.ADDED_FIELDS`: zoom line search, unfused), so the CLI's `--resume`, which
    rebuilds the config from the saved one, finds no difference."""
    from mjx_quad.config import ADDED_FIELDS, Config
    old = {k: v for k, v in ckpt.jsonable(CK.to_dict()).items() if k not in ADDED_FIELDS}
    back = Config.from_dict(old)
    assert {k: getattr(back, k) for k in ADDED_FIELDS} == ADDED_FIELDS
    assert ckpt.config_diff(old, ckpt.jsonable(back.to_dict())) == []
    assert Config.from_dict(CK.to_dict()) == CK        # a current one loads as saved


# Config's fields when checkpoints were first written (commit 7005d35): every field since is in
# ADDED_FIELDS, or a checkpoint written before it would not resume.
FIRST_CHECKPOINT_FIELDS = (
    "population", "elite_fraction", "generations", "seed", "mutation_rate", "mutation_scale",
    "init_weight_scale", "init_output_scale", "init_period", "period_bounds", "task",
    "trial_seconds", "trials", "perturb_angle", "perturb_velocity", "perturb_friction",
    "retrials", "retrial_angle", "inputs", "hidden", "symmetry", "max_joint_speed", "friction",
    "pitch", "joint_strength", "solver_iterations", "ls_iterations", "chunk", "checkpoint_every",
    "keep_checkpoints")


def test_every_field_added_since_the_first_checkpoints_has_its_old_value():
    from mjx_quad.config import ADDED_FIELDS, Config
    fields = {f.name for f in dataclasses.fields(Config)}
    assert set(FIRST_CHECKPOINT_FIELDS) <= fields
    assert fields - set(FIRST_CHECKPOINT_FIELDS) - set(ADDED_FIELDS) == set()
    assert not set(ADDED_FIELDS) & set(FIRST_CHECKPOINT_FIELDS)
    first = {k: v for k, v in ckpt.jsonable(CK.to_dict()).items() if k in FIRST_CHECKPOINT_FIELDS}
    assert ckpt.config_diff(first, ckpt.jsonable(Config.from_dict(first).to_dict())) == []


# ---- evolve, checkpointed and resumed in this process ---------------------------------------

@pytest.fixture(scope="module")
def ck_run(tmp_path_factory):
    """CK run with checkpoints; at each progress line the on-disk history and checkpoint steps."""
    d = tmp_path_factory.mktemp("ck") / "run"
    seen = []

    def progress(line):
        if line.startswith("gen"):
            rows = len(csv_rows(d)) if (d / "history.csv").exists() else 0
            seen.append((int(line.split()[1].split("/")[0]), rows,
                         max(ckpt.list_steps(d), default=None)))

    return evolve(CK, progress=progress, checkpoint_dir=d), d, seen


def test_checkpoint_every_chunk_and_history_on_disk(ck_run):
    result, d, seen = ck_run
    # before the save of generation g the disk holds the checkpoint of g - 2 and its history
    assert seen == [(2, 0, None), (4, 2, 2), (6, 4, 4), (8, 6, 6)]
    assert ckpt.list_steps(d) == [4, 6, 8]          # keep_checkpoints = 3
    rows = csv_rows(d)
    assert len(rows) == CK.generations
    np.testing.assert_allclose(rows[:, 1], result.history["best"], rtol=1e-5)
    plain = evolve(CK, progress=None)
    assert_same_run(plain, result)


@pytest.mark.parametrize("step", [4, 6, 8])
def test_resume_from_each_checkpoint_is_the_same_run(ck_run, tmp_path, step):
    result, d, _ = ck_run
    run = tmp_path / "run"
    shutil.copytree(d, run)
    for s in ckpt.list_steps(run):
        if s > step:
            shutil.rmtree(run / "checkpoints" / str(s))       # as if killed after `step`
    lines = []
    again = evolve(CK, progress=lines.append, resume=run)
    assert lines[0].startswith(f"resumed from generation {step}")
    assert sum(line.startswith("gen") for line in lines) == (CK.generations - step) // 2
    assert again.timing["resumed_from"] == step
    assert (again.timing["first_chunk_s"] is None) == (step == CK.generations)   # none left
    assert_same_run(result, again)


def test_sigint_with_the_next_chunk_in_flight(ck_run, tmp_path, monkeypatch):
    """As on a GPU, where the next chunk runs while the host saves one: a SIGINT during the
    progress line of generation 4 saves generation 4 and stops with chunk 3 in flight; resuming
    gives the same run as never stopping."""
    from mjx_quad import evolution
    monkeypatch.setattr(evolution, "_host_idle_while_running", lambda: True)
    monkeypatch.setattr(evolution, "_precompile_retrials", lambda *a: None)   # not needed here
    real, dispatches, in_flight = evolution.run_chunks, [], []

    def counting(run, *args, **kwargs):
        return real(lambda *a: dispatches.append(1) or run(*a), *args, **kwargs)

    monkeypatch.setattr(evolution, "run_chunks", counting)
    run = tmp_path / "run"

    def progress(line):
        if line.startswith("gen    4/"):
            in_flight.append(len(dispatches))
            signal.raise_signal(signal.SIGINT)

    with pytest.raises(ckpt.Interrupted) as stopped:
        evolve(CK, progress=progress, checkpoint_dir=run)
    assert in_flight == [3]   # chunks 1 and 2 done, chunk 3 dispatched: it ran during the save
    assert stopped.value.step == 4 and ckpt.list_steps(run)[-1] == 4
    assert_same_run(ck_run[0], evolve(CK, progress=None, resume=run))


def test_a_stop_in_the_last_chunk_finishes_the_run_and_says_so(ck_run, tmp_path):
    """Every generation is saved when a SIGINT lands in the last chunk: the run finishes (its
    re-trials and result) and says so, rather than claiming to stop."""
    lines = []

    def progress(line):
        lines.append(line)
        if line.startswith("gen") and line.split()[1] == f"{CK.generations}/{CK.generations}":
            signal.raise_signal(signal.SIGINT)

    result = evolve(CK, progress=progress, checkpoint_dir=tmp_path / "run")
    assert [line for line in lines if "came in the last chunk" in line]
    assert ckpt.list_steps(tmp_path / "run")[-1] == CK.generations
    assert_same_run(ck_run[0], result)


def test_a_stop_that_lands_mid_chunk_bookkeeping_still_saves_first(tmp_path, monkeypatch):
    """A signal that arrives between the loop's save decision and its stop decision must not
    stop the run with a checkpoint it never wrote: the flag is read once a chunk."""
    reads = []

    class LateStop(ckpt.StopOnSignal):   # the flag turns on from its second read
        requested = property(lambda self: reads.append(1) or len(reads) > 1,
                             lambda self, value: None)

    monkeypatch.setattr(ckpt, "StopOnSignal", LateStop)
    run = tmp_path / "run"
    with pytest.raises(ckpt.Interrupted) as stopped:
        evolve(dataclasses.replace(CK, checkpoint_every=4), progress=None, checkpoint_dir=run)
    assert stopped.value.step in ckpt.list_steps(run)


def test_signals_are_handled_while_a_chunk_runs():
    """The loop waits for a chunk in short sleeps, so a Ctrl-C is seen at once and a second
    Ctrl-C stops at once, not when the chunk ends."""
    # a program with a matrix product, which the CPU runs asynchronously as it does a chunk
    slow = jax.jit(lambda x, n: jax.lax.fori_loop(
        0, n, lambda i, v: jax.numpy.sin(v @ v.T)[:, :1] * 0.5 + 1.0, x))
    x = np.ones((64, 1), np.float32)
    slow(x, 1).block_until_ready()                  # compiled; about 1 s at 5e6 trips here
    with ckpt.StopOnSignal() as stop:
        out = slow(x, 5_000_000)
        for delay in (0.05, 0.1):                   # Ctrl-C, then Ctrl-C again
            threading.Timer(delay, signal.raise_signal, (signal.SIGINT,)).start()
        with pytest.raises(KeyboardInterrupt):
            evolution._wait(out)
        assert stop.requested and not out.is_ready(), "handled only after the chunk ended"
        out.block_until_ready()


def test_damaged_newest_checkpoint_is_reported_and_the_previous_used(ck_run, tmp_path):
    result, d, _ = ck_run
    run = tmp_path / "run"
    shutil.copytree(d, run)
    f = _largest_file(run / "checkpoints" / "8" / "history")
    f.write_bytes(b"\0" * f.stat().st_size)
    lines = []
    again = evolve(CK, progress=lines.append, resume=run)
    assert "checkpoints/8 is unreadable" in lines[0] and lines[0].startswith("warning")
    assert lines[1].startswith("resumed from generation 6")
    assert_same_run(result, again)


def _copy_with_extra(run: Path, dest: Path, key: str, saved, value) -> Path:
    """A copy of a run directory whose checkpoints' `extra[key]` (checked to be `saved`) is
    rewritten to `value`, as if saved so (their file manifests rewritten too)."""
    shutil.copytree(run, dest)
    for step in ckpt.list_steps(dest):
        meta_file = dest / ckpt.SUBDIR / str(step) / "meta" / "metadata"
        meta = json.loads(meta_file.read_text())
        assert meta["extra"][key] == saved
        meta["extra"][key] = value
        meta_file.write_text(json.dumps(meta))
        ckpt._write_manifest(meta_file.parents[1])
    return dest


def test_resume_refuses_other_configs_and_foreign_directories(ck_run, tmp_path):
    result, d, _ = ck_run
    for field, value in (("population", 8), ("inputs", "full"), ("generations", 10),
                         ("seed", 4), ("trial_seconds", 1.0)):
        with pytest.raises(ckpt.CheckpointError, match=f"{field}: checkpoint"):
            evolve(dataclasses.replace(CK, **{field: value}), progress=None, resume=d)
    with pytest.raises(ckpt.CheckpointError, match="no checkpoint"):
        evolve(CK, progress=None, resume=tmp_path / "empty")
    assert not (tmp_path / "empty").exists()
    with pytest.raises(ckpt.CheckpointError, match="already holds checkpoints"):
        evolve(CK, progress=None, checkpoint_dir=d)
    # checkpoints whose model fingerprint is not this run's body are refused
    other = _copy_with_extra(d, tmp_path / "other", "model",
                             evolution.default_model_digest(CK), "0" * 64)
    with pytest.raises(ckpt.CheckpointError, match="another body or solver model"):
        evolve(CK, progress=None, resume=other)
    # checkpoints saved on another kind of device resume with a warning that says so
    moved = _copy_with_extra(d, tmp_path / "moved", "backend", jax.default_backend(), "elsewhere")
    lines = []
    evolve(CK, progress=lines.append, resume=moved)
    assert lines[0].startswith("warning") and "saved on elsewhere" in lines[0]
    # settings that do not change the run may differ: a finished run is rebuilt from its last step
    run = tmp_path / "run"
    shutil.copytree(d, run)
    again = evolve(dataclasses.replace(CK, checkpoint_every=4, keep_checkpoints=2),
                   progress=None, resume=run)
    np.testing.assert_array_equal(again.history["best"], result.history["best"])


# ---- real processes ----------------------------------------------------------------------

def _env():
    env = dict(os.environ, JAX_PLATFORMS="cpu", JAX_COMPILATION_CACHE_DIR=CACHE,
               PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    return env


def _start(*args):
    return subprocess.Popen([sys.executable, "-m", "mjx_quad", "evolve", *args], cwd=REPO,
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_step_above(run: Path, step: int, proc, timeout=240.0) -> int:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        newest = max(ckpt.list_steps(run), default=0)
        if newest > step:
            return newest
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    raise AssertionError(f"no checkpoint after generation {step} within {timeout} s")


@pytest.fixture(scope="module")
def kill_reference():
    return evolve(KILL, progress=None)


def test_sigkill_at_random_moments_then_resume_gives_the_same_run(tmp_path, kill_reference):
    run = tmp_path / "run"
    rng = random.Random()
    killed_at, newest = [], 0
    for cycle in range(2):
        proc = _start(*KILL_ARGS, "-o", str(run)) if cycle == 0 else _start("--resume", str(run))
        newest = _wait_for_step_above(run, newest, proc)
        delay = rng.uniform(0.0, 0.8)
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.communicate()
        assert proc.returncode == -signal.SIGKILL
        steps = ckpt.list_steps(run)
        killed_at.append((round(delay, 3), steps))
        assert steps and max(steps) < KILL.generations, killed_at
        # the history on disk is that of an intact checkpoint, and the uninterrupted run's start
        rows = csv_rows(run)
        assert len(rows) in steps, (len(rows), killed_at)
        np.testing.assert_allclose(rows[:, 1], kill_reference.history["best"][:len(rows)],
                                   rtol=1e-5)
        newest = max(steps)
    proc = _start("--resume", str(run))
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert f"resumed from generation {newest}" in out, (out, killed_at)
    assert_same_run(kill_reference, Result.load(run))


def test_sigint_stops_at_a_chunk_boundary_with_a_checkpoint(tmp_path, kill_reference):
    run = tmp_path / "run"
    proc = _start(*KILL_ARGS, "-o", str(run))
    _wait_for_step_above(run, 2, proc)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, (out, err)
    last = err.strip().splitlines()[-1]
    assert "Traceback" not in err
    assert last.startswith("mjx-quad: SIGINT: stopped; the newest checkpoint is of generation")
    assert f"mjx-quad evolve --resume {run}" in last
    step = int(last.split("generation ")[1].split(".")[0])
    assert step % 2 == 0 and ckpt.list_steps(run)[-1] == step
    assert out.strip().splitlines()[-1].startswith(f"gen {step:4d}/{KILL.generations}")
    assert len(csv_rows(run)) == step
    assert_same_run(kill_reference, evolve(KILL, progress=None, resume=run))
