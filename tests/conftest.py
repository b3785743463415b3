"""Shared tiny configurations. Compiled programs are cached per Config inside mjx_quad, so every
test that uses TINY shares one compilation; the session fixture runs the tiny evolution once."""

import os
import shutil
import subprocess
import sys
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ["MJX_QUAD_COMPILE_CACHE"] = "0"   # the CLI's own cache stays off; test_cli checks it

# The suite is mostly compiles of tiny programs, so it asks XLA's CPU compiler for less work:
# - its loop emitters (fusion emitters off) compile MJX's programs 1.6x faster and run them about
#   as fast at these sizes (a paper-sized generation 5-12% slower, so the package keeps XLA's
#   default: benchmarks/RESULTS.md, session 23);
# - LLVM at -O0: the whole suite took 532 s instead of 771-887 s (session 30, 2 cores). The code
#   rounds a little differently, so tests whose claim is about the users' compiled code (the same
#   bits from two programs, float32 error against MJX's) carry `@pytest.mark.xla_opt` and run in
#   a process of their own at LLVM's default optimisation (`pytest_pyfunc_call` below): with
#   them, 676 s.
# Set in XLA_FLAGS, so every program and every test's subprocess gets them, once a subprocess
# shows that this jaxlib knows the flags (an unknown XLA_FLAGS entry aborts a process).
# MJX_QUAD_TEST_XLA=opt keeps LLVM's optimisation (the loop emitters only); =defaults (or the
# older MJX_QUAD_TEST_XLA_DEFAULTS=1) runs the suite under XLA's defaults.
FAST_COMPILE = "--xla_cpu_use_fusion_emitters=false"
NO_LLVM_OPT = "--xla_backend_optimization_level=0"
MODE = ("defaults" if os.environ.get("MJX_QUAD_TEST_XLA_DEFAULTS") == "1"
        else os.environ.get("MJX_QUAD_TEST_XLA", "fast"))
if MODE not in ("fast", "opt", "defaults"):
    raise ValueError(f"MJX_QUAD_TEST_XLA must be fast, opt or defaults, not {MODE!r}")


def _with_fast_compile() -> None:
    wanted = {"fast": [FAST_COMPILE, NO_LLVM_OPT], "opt": [FAST_COMPILE], "defaults": []}[MODE]
    flags = os.environ.get("XLA_FLAGS", "")
    missing = [f for f in wanted if f not in flags.split()]
    if not missing:
        return
    flags = " ".join([flags, *missing]).strip()
    try:
        probe = subprocess.run([sys.executable, "-c", "import jax.numpy as j; j.ones(2).sum()"],
                               env=dict(os.environ, XLA_FLAGS=flags), capture_output=True,
                               timeout=300)
    except subprocess.TimeoutExpired:   # XLA's defaults, then
        return
    if probe.returncode == 0:
        os.environ["XLA_FLAGS"] = flags


_with_fast_compile()

# One JAX persistent compilation cache for the whole test run, made by the pytest process before
# it starts its xdist workers, which inherit the variable: a program that two test files (two
# workers) or two jit wrappers compile alike is compiled once. A cached program is the same
# executable, so no result changes. test_checkpoint's `mjx-quad` processes load from it too.
_OWN_CACHE = "MJX_QUAD_TEST_XLA_CACHE" not in os.environ
if _OWN_CACHE:
    os.environ["MJX_QUAD_TEST_XLA_CACHE"] = tempfile.mkdtemp(prefix="mjx-quad-test-xla-")
XLA_CACHE = os.environ["MJX_QUAD_TEST_XLA_CACHE"]

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_compilation_cache_dir", XLA_CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)

from mjx_quad import Config, evolve  # noqa: E402

# 6 genomes (2 elites), 0.5 s trials (100 steps), 4 generations in chunks of 2.
TINY = Config(population=6, elite_fraction=0.34, generations=4, chunk=2, trial_seconds=0.5,
              retrials=2, seed=3)
# the same, scored on 2 perturbed trials per genome
TINY_TRIALS = Config(population=6, elite_fraction=0.34, generations=2, chunk=2,
                     trial_seconds=0.5, retrials=2, trials=2, perturb_angle=0.05,
                     perturb_velocity=0.1, seed=3)


def crashing_states(mx, n: int, seed: int, warmstart: bool = False):
    """`n` contact-rich states of MJX model `mx`: the robot dropped into the floor (torso at
    0.12 m) with N(0, 3) joint velocities; `warmstart`: a warm start of twice those, so the
    solver compares it with the smooth acceleration."""
    import jax
    import jax.numpy as jnp
    import numpy as np
    from mujoco import mjx
    d = mjx.make_data(mx)
    qvel = jnp.asarray(np.random.default_rng(seed).normal(0, 3, (n, mx.nv)), jnp.float32)
    return jax.vmap(lambda v: d.replace(qvel=v, qpos=d.qpos.at[2].set(0.12),
                                        **({"qacc_warmstart": 2 * v} if warmstart else {})))(qvel)


def cpu_devices_env(n: int) -> dict:
    """The environment of a subprocess with `n` host CPU devices, keeping this run's XLA_FLAGS
    (the loop emitters above among them)."""
    flags = f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count={n}"
    return dict(os.environ, XLA_FLAGS=flags.strip(), JAX_PLATFORMS="cpu")


def pytest_pyfunc_call(pyfuncitem):
    """A test marked `xla_opt`, in a suite run at LLVM -O0, runs in a pytest process of its own
    at LLVM's default optimisation (its fixtures are set up here as well, so keep them cheap)."""
    flags = os.environ.get("XLA_FLAGS", "").split()
    if pyfuncitem.get_closest_marker("xla_opt") is None or NO_LLVM_OPT not in flags:
        return None
    env = dict(os.environ, XLA_FLAGS=" ".join(f for f in flags if f != NO_LLVM_OPT),
               MJX_QUAD_TEST_XLA="opt")
    p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:xdist", "-p",
                        "no:cacheprovider", "-o", "addopts=", pyfuncitem.nodeid],
                       cwd=str(pyfuncitem.config.rootpath), env=env, capture_output=True,
                       text=True, timeout=900)
    assert p.returncode == 0, ("at LLVM's default optimisation:\n"
                               f"{p.stdout[-6000:]}{p.stderr[-2000:]}")
    return True


def pytest_unconfigure(config):
    """The process that made the cache removes it at the end of the run."""
    if _OWN_CACHE:
        shutil.rmtree(XLA_CACHE, ignore_errors=True)


@pytest.fixture(scope="session")
def tiny_result():
    return evolve(TINY, progress=None)


def run_notebook(name: str, env: dict, cwd) -> tuple[str, int]:
    """Execute notebooks/<name> with extra environment variables; returns (text output, number
    of PNG outputs)."""
    nbformat = pytest.importorskip("nbformat")
    from nbclient import NotebookClient
    path = os.path.join(os.path.dirname(__file__), "..", "notebooks", name)
    nb = nbformat.read(path, as_version=4)
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        NotebookClient(nb, timeout=300, kernel_name="python3",
                       resources={"metadata": {"path": str(cwd)}}).execute()
    finally:
        for k, v in old.items():
            os.environ.pop(k) if v is None else os.environ.__setitem__(k, v)
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    text = "".join(o.get("text", "") for o in outputs)
    return text, sum("image/png" in o.get("data", {}) for o in outputs)


def tumbled_states(mx, n: int, seed: int):
    """`n` states that light most constraint rows: the torso at 0-0.15 m, tilted at random, the
    joints at -3..3 rad (past their limits), N(0, 3) velocities."""
    import jax
    import jax.numpy as jnp
    import numpy as np
    from mujoco import mjx
    rng = np.random.default_rng(seed)
    d = mjx.make_data(mx)
    q = np.tile(np.asarray(d.qpos), (n, 1))
    quat = rng.normal(size=(n, 4)) + [3, 0, 0, 0]
    q[:, 2], q[:, 3:7] = rng.uniform(0, 0.15, n), quat / np.linalg.norm(quat, axis=1)[:, None]
    q[:, 7:] = rng.uniform(-3, 3, (n, mx.nq - 7))
    v = rng.normal(0, 3, (n, mx.nv))
    return jax.vmap(lambda a, b: d.replace(qpos=a, qvel=b))(jnp.asarray(q, jnp.float32),
                                                        jnp.asarray(v, jnp.float32))
