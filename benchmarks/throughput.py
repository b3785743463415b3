"""Throughput: robot-steps per second of (a) raw `mjx.step` with a fixed control, (b) the full
rollout (policy + oscillator + physics), (c) whole GA generations (vmapped runs of population 30),
and (d) native MuJoCo (`mujoco.rollout`, one thread per core) on the same model, physics, start
states and step count; plus each program's compile time and device memory at each batch size.
Each rate is the median of `--repeats` calls of the program compiled ahead of time. Prints one markdown table and,
with --record, appends it to benchmarks/RESULTS.md with the date, device and command.

    python benchmarks/throughput.py --batches 30 240 1024 4096 16384 --steps 200 [--record]
"""

import argparse
import dataclasses
import datetime
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from mjx_quad import Config, body, ga, rollout, rough_contact, solver_loop, sweep, xla  # noqa: E402
from mjx_quad.cli import parse_assignments  # noqa: E402
from mjx_quad.config import TIMESTEP  # noqa: E402
from mujoco import mjx  # noqa: E402  (after mjx_quad, which hides MJX's Warp notice)


def measure(fn, *args, repeats: int = 3):
    """Compile jitted `fn` for `args` ahead of time and run it: (compile s, device MiB of the
    program's arguments, outputs and temporaries, median s of `repeats` timed calls after one
    warm-up call)."""
    t0 = time.perf_counter()
    exe = fn.lower(*args).compile()
    compile_s = time.perf_counter() - t0
    mem = exe.memory_analysis()
    mib = (float("nan") if mem is None else
           (mem.argument_size_in_bytes + mem.output_size_in_bytes + mem.temp_size_in_bytes
            - mem.alias_size_in_bytes) / 2**20)
    return compile_s, mib, median_seconds(lambda: jax.block_until_ready(exe(*args)), repeats)


def median_seconds(call, repeats: int) -> float:
    """Median seconds of `repeats` calls of `call()`, after one untimed warm-up call."""
    call()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        call()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def start_states(batch: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(batch, 15) qpos and (batch, 14) qvel: the walking start pose with seeded joint noise
    (0.05 rad, 0.5 rad/s), so the robots of a batch differ as a population's do (identical
    robots would let MJX's early-stopping solver run one robot's iterations for all)."""
    qpos0, qvel0 = body.start_pose("walk")
    rng = np.random.default_rng(seed)
    q = np.tile(qpos0, (batch, 1)).astype(np.float32)
    v = np.tile(qvel0, (batch, 1)).astype(np.float32)
    q[:, 7:] += rng.normal(0, 0.05, (batch, 8)).astype(np.float32)
    v[:, 6:] += rng.normal(0, 0.5, (batch, 8)).astype(np.float32)
    return q, v


def raw_step(cfg, batch, steps, repeats):
    """`mjx.step` alone with a fixed control, vmapped over robots like `rollout.simulate`,
    from `start_states` under the config's physics (and its rough-ground collisions)."""
    mx0 = rollout.make_mjx_model(cfg)   # MJX-Warp's Data room is keyed to this model
    mx = body.apply_physics(mx0, body.physics_from_config(cfg))
    q, v = start_states(batch)
    u = jnp.full((8,), 0.5)

    @xla.jit
    def run(q, v):
        d0 = rollout.initial_data(cfg, mx0, batch)

        def one(q, v):
            d = d0.replace(qpos=q, qvel=v, ctrl=u)
            return jax.lax.scan(lambda d, _: (mjx.step(mx, d), None), d, None, length=steps,
                                unroll=cfg.unroll)[0].qpos
        with rough_contact.colliding_as(cfg):
            return jax.vmap(one)(q, v)

    return measure(run, jnp.asarray(q), jnp.asarray(v), repeats=repeats)


def rollout_program(c, batch, mx=None):
    """(jitted trials of `batch` robots under config `c` returning distances, their genomes:
    initial populations tiled to `batch`); `mx`: another MJX model of `c`'s body."""
    mx = rollout.make_mjx_model(c) if mx is None else mx
    g = jnp.tile(ga.init_population(c, jax.random.PRNGKey(0)), (batch // c.population + 1, 1))[:batch]
    phys = body.physics_from_config(c)
    run = xla.jit(lambda g: rollout.simulate(c, mx, phys, g, rollout.no_perturbation(batch)).distance)
    return run, g


def full_rollout(cfg, batch, steps, repeats):
    c = dataclasses.replace(cfg, trial_seconds=steps * TIMESTEP)
    fn, g = rollout_program(c, batch)
    return measure(fn, g, repeats=repeats)


def generations(cfg, batch, steps, repeats, gens=2):
    """Whole GA generations (score, select, mutate) of batch // population runs in one program;
    the jitted chunk alone, without the end-of-run re-trials. Also its robot-steps a call."""
    runs = max(1, batch // cfg.population)
    c = dataclasses.replace(cfg, trial_seconds=steps * TIMESTEP, generations=gens, chunk=gens)
    configs = sweep.run_configs(c, range(runs))
    out = measure(sweep.program(configs, gens), sweep.initial_states(configs),
                  sweep.stacked_params(configs), repeats=repeats)
    return (*out, runs * rollout.robot_steps(c, gens))


def native(cfg, batch, steps, threads, repeats):
    """Median seconds of `mujoco.rollout` stepping `batch` robots from `start_states` (the same
    as raw's) under the config's physics, on a persistent pool of `threads` threads writing
    into preallocated outputs, after one warm-up call."""
    from mujoco import rollout as mjr
    m = body.apply_physics_native(body.configure(body.load_mj_model(terrain=cfg.terrain), cfg),
                                  body.physics_from_config(cfg))
    datas = [mujoco.MjData(m) for _ in range(threads)]
    d = mujoco.MjData(m)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    size = mujoco.mj_stateSize(m, spec)
    init = np.empty((batch, size))
    for i, (q, v) in enumerate(zip(*start_states(batch))):
        mujoco.mj_resetData(m, d)
        d.qpos[:], d.qvel[:] = q, v
        mujoco.mj_getState(m, d, init[i], spec)
    ctrl = np.full((batch, steps, m.nu), 0.5)
    state = np.empty((batch, steps, size))
    sensordata = np.empty((batch, steps, m.nsensordata))
    call = lambda: mjr.rollout(m, datas, init, ctrl, nstep=steps, state=state,
                               sensordata=sensordata, persistent_pool=True)
    t = median_seconds(call, repeats)
    mjr.shutdown_persistent_pool()
    return t


def settings(cfg, batch: int) -> str:
    """The step's resolved solver settings for a program of `batch` robots."""
    mx = rollout.make_mjx_model(cfg)
    c = rollout.resolved(cfg, mx, batch)
    fused, lanes = c.fused_newton, c.lanes
    ls = solver_loop.line_search_for(mx, cfg.line_search)
    return (f"ls {ls}, fused {fused}, lanes {lanes}, "
            f"sums {solver_loop.static_sums_for(mx, cfg.static_sums)}")


def revision() -> str:
    try:
        return subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


PROGRAMS = ("raw", "rollout", "generations", "native")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batches", type=int, nargs="+", default=[30, 240, 1024])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--native-max", type=int, default=16384)
    ap.add_argument("--ga-batches", type=int, nargs="*", help="measure GA generations only at "
                    "these batches (default: all)")
    ap.add_argument("--skip", nargs="*", default=[], choices=PROGRAMS, help="programs not to run")
    ap.add_argument("--repeats", type=int, default=3, help="timed calls a program (median)")
    ap.add_argument("--set", action="append", default=[], help="Config field=value")
    ap.add_argument("--record", action="store_true")
    a = ap.parse_args()
    cfg = Config(**parse_assignments(a.set))
    if a.repeats < 1 or a.steps < 1 or min(a.batches) < 1:
        ap.error("--repeats, --steps and --batches must be positive")
    threads = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    dev = jax.devices()[0]
    rows, reps = [], a.repeats
    for b in dict.fromkeys(a.batches):    # a batch listed twice would re-use its compilation
        row = {"batch": b, "settings": settings(cfg, b)}
        if "raw" not in a.skip:
            c, mib, t = raw_step(cfg, b, a.steps, reps)
            row["raw mjx.step"] = b * a.steps / t
            row["compile raw (s)"], row["MiB raw"] = c, mib
        if "rollout" not in a.skip:
            c, mib, t = full_rollout(cfg, b, a.steps, reps)
            row["rollout"] = b * a.steps / t
            row["ms/step rollout"] = 1e3 * t / a.steps
            row["compile rollout (s)"], row["MiB rollout"] = c, mib
        if "generations" not in a.skip and (a.ga_batches is None or b in a.ga_batches):
            c, mib, t, steps = generations(cfg, b, a.steps, reps)
            row["GA generations"] = steps / t
            row["GA / raw"] = row["GA generations"] / row["raw mjx.step"] if "raw mjx.step" in row else float("nan")
            row["compile GA (s)"], row["MiB GA"] = c, mib
        if "native" not in a.skip and b <= a.native_max:
            t = native(cfg, b, a.steps, threads, reps)
            row[f"native {threads} thr"] = b * a.steps / t
        rows.append(row)
        print(row, flush=True)
    cols = list(dict.fromkeys(k for r in rows for k in r))
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        lines.append("| " + " | ".join(
            (f"{r[c]:,.0f}" if r[c] > 100 else f"{r[c]:.2f}") if isinstance(r.get(c), float)
            else str(r.get(c, "")) for c in cols) + " |")
    table = "\n".join(lines)
    det = "deterministic" if "xla_gpu_deterministic_ops=true" in os.environ.get("XLA_FLAGS", "") else "default"
    head = (f"## {datetime.date.today()} — {dev.device_kind} ({dev.platform}), throughput, "
            f"XLA GPU ops {det}, solver {cfg.solver_iterations}/{cfg.ls_iterations}, "
            f"unroll {cfg.unroll}, impl {cfg.impl}, tree {revision()}"
            + (f" (graph mode {os.environ.get(rollout.WARP_GRAPH_ENV) or 'default'})"
               if cfg.impl == "warp" else "") + ", "
            f"{a.steps} steps, robot-steps/s (median of {reps} calls; raw and native from the "
            f"same varied start states; MiB: XLA's arguments + outputs + temporaries)\n\nCommand: `python benchmarks/{Path(__file__).name} "
            f"{' '.join(sys.argv[1:])}`\n")
    print("\n" + head + "\n" + table)
    if a.record:
        with open(ROOT / "benchmarks" / "RESULTS.md", "a") as f:
            f.write("\n" + head + "\n" + table + "\n")


if __name__ == "__main__":
    main()
