"""Resumable sweeps: a sweep stopped by SIGINT after its first chunk and resumed gives the same
per-run histories as the sweep left alone; a finished sweep resumes without recomputing; another
sweep is refused. TINY with checkpoint_every=2 (not compiled) shares tests/test_sweep.py's
program."""

import dataclasses
import os
import signal
from pathlib import Path

import numpy as np
import pytest

from mjx_quad import checkpoint as ckpt
from mjx_quad import cli
from mjx_quad.sweep import sweep

from conftest import TINY

ROOT = Path(__file__).resolve().parent.parent
SEEDS = [3, 4]
GRID = {"friction": [0.2, 0.5]}
CK = dataclasses.replace(TINY, checkpoint_every=2)   # 4 generations in 2 chunks of 2


def test_interrupted_sweep_resumes_to_the_same_histories(tmp_path, monkeypatch):
    alone = sweep(CK, GRID, SEEDS, progress=None)
    d = tmp_path / "sw"
    lines = []

    def ctrl_c_after_first_chunk(line):
        lines.append(line)
        if line.startswith("gen    2/"):
            os.kill(os.getpid(), signal.SIGINT)   # StopOnSignal: stop at the end of the chunk

    with pytest.raises(ckpt.Interrupted, match="generation 2"):
        sweep(CK, GRID, SEEDS, progress=ctrl_c_after_first_chunk, checkpoint_dir=d)
    assert ckpt.list_steps(d / "program-00" / "group-000") == [2]
    lines.clear()
    resumed = sweep(CK, GRID, SEEDS, progress=lines.append, resume=d)
    assert any("resumed from generation 2" in x for x in lines), lines
    assert sum(x.startswith("gen") for x in lines) == 1          # only the second chunk ran
    for a, b in zip(alone.results, resumed.results):
        assert a.config == b.config
        for k, v in a.history.items():
            np.testing.assert_array_equal(b.history[k], v, err_msg=k)
        np.testing.assert_array_equal(b.best_genome, a.best_genome)
        assert a.fragility == b.fragility
    lines.clear()     # a finished sweep resumes from its saved Results: nothing is recomputed,
    from mjx_quad import evolution   # nor are the re-trials compiled in the background (a GPU's)
    started = []
    monkeypatch.setattr(evolution, "_host_idle_while_running", lambda: True)
    monkeypatch.setattr(evolution, "precompile", lambda *a: started.append(a))
    again = sweep(CK, GRID, SEEDS, progress=lines.append, resume=d)
    assert not any(x.startswith("gen") for x in lines), lines
    assert started == []
    for a, b in zip(alone.results, again.results):
        np.testing.assert_array_equal(b.history["best"], a.history["best"])


def test_resume_of_another_sweep_is_refused(tmp_path, capsys):
    d = tmp_path / "sw"
    with pytest.raises(ckpt.CheckpointError, match="no sweep to resume"):
        sweep(CK, GRID, SEEDS, progress=None, resume=d)
    # the manifest is written before anything compiles: an interrupted start is enough here
    def stop(line):
        raise KeyboardInterrupt
    with pytest.raises(KeyboardInterrupt):
        sweep(CK, GRID, SEEDS, progress=stop, checkpoint_dir=d)
    with pytest.raises(ckpt.CheckpointError, match=r"grid\.friction\[1\]: checkpoint 0.5, given 0.6"):
        sweep(CK, {"friction": [0.2, 0.6]}, SEEDS, progress=None, resume=d)
    with pytest.raises(ckpt.CheckpointError, match="seeds"):
        sweep(CK, GRID, [3], progress=None, resume=d)
    with pytest.raises(ckpt.CheckpointError, match="population"):
        sweep(dataclasses.replace(CK, population=8), GRID, SEEDS, progress=None, resume=d)
    with pytest.raises(ckpt.CheckpointError, match="already holds"):
        sweep(CK, GRID, SEEDS, progress=None, checkpoint_dir=d)
    spec = str(ROOT / "sweeps" / "friction.toml")
    assert cli.main(["sweep", spec, "--tiny", "--resume", str(d)]) == 2
    assert "holds checkpoints of another sweep" in capsys.readouterr().err
    assert cli.main(["sweep", spec, "--tiny", "-o", str(d)]) == 2
    assert f"continue it with --resume {d}" in capsys.readouterr().err


KILL_SPEC = """name = "friction"
preset = "paper"
seeds = 2
[config]
population = 6
elite_fraction = 0.34
generations = 8
chunk = 2
trial_seconds = 0.5
retrials = 2
checkpoint_every = 2
[grid]
friction = [0.2, 0.5]
"""


# 75 s of subprocesses: a sweep's resume is checked above, and a SIGKILL at a random moment
# against the same checkpoint store by test_checkpoint's evolve runs
@pytest.mark.slow
def test_sigkilled_sweep_resumes_to_the_same_histories(tmp_path):
    import subprocess
    import sys
    import time

    from mjx_quad.sweep_spec import load_spec
    spec_file = tmp_path / "friction.toml"
    spec_file.write_text(KILL_SPEC)
    d = tmp_path / "sw"
    p = subprocess.Popen([sys.executable, "-m", "mjx_quad", "sweep", str(spec_file), "-o", str(d)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    group = d / "program-00" / "group-000"
    deadline = time.time() + 300
    while time.time() < deadline and p.poll() is None:
        if group.is_dir() and ckpt.list_steps(group):
            break
        time.sleep(0.02)
    p.kill()                                   # SIGKILL right after the first checkpoint
    p.wait()
    assert p.returncode == -signal.SIGKILL, p.stderr.read().decode()[-2000:]
    assert not (d / "sweep.json").exists()     # it did not finish
    spec = load_spec(spec_file)
    resumed = sweep(spec.config, spec.grid, spec.seeds, progress=None, resume=d)
    alone = sweep(spec.config, spec.grid, spec.seeds, progress=None)
    for a, b in zip(alone.results, resumed.results):
        for k, v in a.history.items():
            np.testing.assert_array_equal(b.history[k], v, err_msg=k)
        np.testing.assert_array_equal(b.best_genome, a.best_genome)
