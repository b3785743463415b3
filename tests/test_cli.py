import dataclasses
import os
import subprocess
import sys

import numpy as np

from mjx_quad import Result, cli

from conftest import TINY


def _run(*args, env=None):
    return subprocess.run([sys.executable, "-m", "mjx_quad", *args], capture_output=True, text=True,
                          timeout=300, env=env)


def test_compile_cache_makes_the_same_run(tmp_path):
    """The CLI's persistent compilation cache: the second run loads the programs the first one
    compiled, and evolves the same genomes."""
    env = {**os.environ, "MJX_QUAD_COMPILE_CACHE": str(tmp_path / "cache")}
    args = ["evolve", "--population", "6", "--generations", "2", "--trial-seconds", "0.5",
            "--set", "chunk=2", "--set", "retrials=2", "--seed", "5"]
    runs = []
    for i in range(2):
        p = _run(*args, "-o", str(tmp_path / f"r{i}"), env=env)
        assert p.returncode == 0, p.stderr
        runs.append(Result.load(tmp_path / f"r{i}"))
        if i == 0:
            cached = sorted((tmp_path / "cache").iterdir())
            assert len(cached) >= 2           # the chunk program and the re-trial program
    assert sorted((tmp_path / "cache").iterdir()) == cached   # nothing new compiled
    np.testing.assert_array_equal(runs[0].best_genome, runs[1].best_genome)
    assert runs[0].best_fitness == runs[1].best_fitness


def test_bad_config_is_one_line_exit_2(capsys):
    p = _run("evolve", "--population", "1")     # the whole process: one line, no traceback
    assert p.returncode == 2
    assert p.stderr.strip().count("\n") == 0 and "population" in p.stderr
    assert "Traceback" not in p.stderr
    # bad options and values are answered before JAX and MuJoCo load (in well under a second)
    for argv in (["evolve", "--population", "1"], ["evolve", "--bogus"], ["--help"]):
        code = ("import sys; from mjx_quad import cli\ntry: rc = cli.main(%r)\n"
                "except SystemExit as e: rc = e.code\n"
                "print(rc, *(m in sys.modules for m in ('jax', 'mujoco')))" % argv)
        p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           timeout=300)
        assert p.stdout.split()[-3:] == ["0" if argv == ["--help"] else "2", "False", "False"], \
            (argv, p.stdout, p.stderr)
    assert cli.main(["evolve", "--set", "frction=0.3"]) == 2    # the rest in this process
    assert "frction" in capsys.readouterr().err


def test_show_bad_result_dir(tmp_path, capsys):
    assert cli.main(["show", str(tmp_path)]) == 2
    assert "missing" in capsys.readouterr().err


def test_cli_evolve_writes_result(tmp_path, capsys):
    # same Config as TINY, so the compiled program is shared with the other tests
    args = ["evolve", "--preset", "paper", "--population", "6", "--generations", "4",
            "--trial-seconds", "0.5", "--seed", "3", "--set", "elite_fraction=0.34",
            "--set", "chunk=2", "--set", "retrials=2", "-o", str(tmp_path / "r")]
    assert cli.main(args) == 0
    out = capsys.readouterr().out
    assert "gen    2/4" in out and "robot-steps/s" in out
    r = Result.load(tmp_path / "r")
    assert r.config == TINY
    assert cli.main(["show", str(tmp_path / "r")]) == 0
    assert "floor friction 0.2, pitch 0, joint strength 1 N m\n" in capsys.readouterr().out
    carpet = dataclasses.replace(TINY, carpet_at=0.5, carpet_friction=1.5)
    assert cli.world(carpet).endswith(", carpet of friction 1.5 from x = 0.5 m")
    rough = dataclasses.replace(TINY, terrain="rough", rough_height=0.03)
    assert cli.world(rough).endswith(", rough ground (bumps up to 0.03 m)")
    assert cli.world(dataclasses.replace(rough, box_contact="points", limb_contact="points")).endswith(
        ", rough ground (bumps up to 0.03 m; torso and limbs colliding by points)")
    shaped = dataclasses.replace(TINY, head_mass=1.0, leg_scale=1.25)
    assert cli.world(shaped).endswith(", head of 1 kg (the asset's 0.5), legs 1.25x the asset's")
    # the last line's whole-process seconds: at least evolve's own, and read on Linux
    age = cli._process_age_s()
    assert age is not None and r.timing["wall_s"] <= age < 24 * 3600
    assert "s since the process started" in out.splitlines()[-1]
    # a resume that would write over another result is refused before it runs
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "result.json").write_text("{}")
    assert cli.main(["evolve", "--resume", str(tmp_path / "r"), "-o", str(tmp_path / "other")]) == 2
    assert "already holds a result" in capsys.readouterr().err
    assert (tmp_path / "other" / "result.json").read_text() == "{}"


def test_missing_warp_is_one_line_exit_2(monkeypatch, capsys):
    import importlib.util
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "warp" else real(name, *a))
    assert cli.main(["evolve", "--set", "impl=warp", "--population", "6", "--generations", "2",
                     "--trial-seconds", "0.5", "-o", "/nonexistent/never-written"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "mujoco-mjx[warp]" in err


def test_set_values_parse_as_config_fields_expect():
    parsed = cli.parse_assignments(["friction=0.5", "fused_newton=true", "line_search=none",
                                    "unroll_solver=null", "impl=warp",
                                    "period_bounds=[0.5, 4]", "task=stand"])
    assert parsed == {"friction": 0.5, "fused_newton": True, "line_search": None,
                      "unroll_solver": None, "impl": "warp",
                      "period_bounds": (0.5, 4), "task": "stand"}


def test_start_backend_once():
    """`start_backend` (called by `evolve` and `sweep` once their options are good) starts one
    thread however often it is called, and the backend is up once it ends."""
    import jax
    cli.start_backend()
    cli.start_backend()
    assert len(cli._BACKEND) == 1 and not cli._BACKEND[0].daemon
    cli._BACKEND[0].join(120)
    assert not cli._BACKEND[0].is_alive()
    assert jax.devices()[0].platform == jax.default_backend()
