"""Throughput: robot-steps per second of (a) raw `mjx.step` with a fixed control, (b) the full
rollout (policy + oscillator + physics), (c) whole GA generations (vmapped runs of population 30),
and (d) native MuJoCo (`mujoco.rollout`, one thread per core) on the same model and step count;
plus first-call compile time and device memory at each batch size. Prints one markdown table and,
with --record, appends it to benchmarks/RESULTS.md with the date, device and command.

    python benchmarks/throughput.py --batches 30 240 1024 4096 16384 --steps 200 [--record]
"""

import argparse
import dataclasses
import datetime
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from mjx_quad import Config, body, ga, rollout, sweep, xla  # noqa: E402
from mjx_quad.cli import parse_assignments  # noqa: E402
from mjx_quad.config import TIMESTEP  # noqa: E402
from mujoco import mjx  # noqa: E402  (after mjx_quad, which hides MJX's Warp notice)


def timed(fn, *args):
    """(seconds of the first call incl. compile, seconds of the second call)."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    t1 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    return t1 - t0, time.perf_counter() - t1


def peak_gib():
    stats = jax.devices()[0].memory_stats() or {}
    return stats.get("peak_bytes_in_use", 0) / 2**30


def raw_step(cfg, batch, steps):
    """`mjx.step` alone with a fixed control, vmapped over robots like `rollout.simulate`."""
    mx = rollout.make_mjx_model(cfg)
    qpos0, _ = body.start_pose("walk")
    q = jnp.broadcast_to(jnp.asarray(qpos0, jnp.float32), (batch, qpos0.size))
    u = jnp.full((8,), 0.5)

    @xla.jit
    def run(q):
        d0 = rollout.initial_data(cfg, mx, batch)

        def one(q):
            d = d0.replace(qpos=q, ctrl=u)
            return jax.lax.scan(lambda d, _: (mjx.step(mx, d), None), d, None, length=steps,
                                unroll=cfg.unroll)[0].qpos
        return jax.vmap(one)(q)

    return timed(run, q)


def rollout_program(c, batch, mx=None):
    """(jitted trials of `batch` robots under config `c` returning distances, their genomes:
    initial populations tiled to `batch`); `mx`: another MJX model of `c`'s body."""
    mx = rollout.make_mjx_model(c) if mx is None else mx
    g = jnp.tile(ga.init_population(c, jax.random.PRNGKey(0)), (batch // c.population + 1, 1))[:batch]
    phys = body.physics_from_config(c)
    run = xla.jit(lambda g: rollout.simulate(c, mx, phys, g, rollout.no_perturbation(batch)).distance)
    return run, g


def full_rollout(cfg, batch, steps):
    return timed(*rollout_program(dataclasses.replace(cfg, trial_seconds=steps * TIMESTEP), batch))


def generations(cfg, batch, steps, gens=2):
    """Whole GA generations (score, select, mutate) of batch // population runs in one program;
    the jitted chunk alone, without the end-of-run re-trials."""
    runs = max(1, batch // cfg.population)
    c = dataclasses.replace(cfg, trial_seconds=steps * TIMESTEP, generations=gens, chunk=gens)
    configs = sweep.run_configs(c, range(runs))
    first, t = timed(sweep.program(configs, gens), sweep.initial_states(configs),
                     sweep.stacked_params(configs))
    return first, t, runs * cfg.population, runs


def native(cfg, batch, steps, threads):
    from mujoco import rollout as mjr
    m = body.configure(body.load_mj_model(), cfg)
    datas = [mujoco.MjData(m) for _ in range(threads)]
    qpos0, _ = body.start_pose("walk")
    d = mujoco.MjData(m)
    d.qpos[:] = qpos0
    mujoco.mj_forward(m, d)
    size = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    state = np.empty(size)
    mujoco.mj_getState(m, d, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    init = np.tile(state, (batch, 1))
    ctrl = np.full((batch, steps, m.nu), 0.5)
    t0 = time.perf_counter()
    mjr.rollout(m, datas, init, ctrl, nstep=steps)
    return time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batches", type=int, nargs="+", default=[30, 240, 1024])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--native-max", type=int, default=16384)
    ap.add_argument("--ga-batches", type=int, nargs="*", help="measure GA generations only at "
                    "these batches (default: all)")
    ap.add_argument("--skip", nargs="*", default=[], help="raw rollout generations native")
    ap.add_argument("--set", action="append", default=[], help="Config field=value")
    ap.add_argument("--record", action="store_true")
    a = ap.parse_args()
    cfg = Config(**parse_assignments(a.set))
    threads = os.cpu_count()
    dev = jax.devices()[0]
    rows = []
    for b in a.batches:
        row = {"batch": b}
        if "raw" not in a.skip:
            c, t = raw_step(cfg, b, a.steps)
            row["raw mjx.step"] = b * a.steps / t
            row["compile raw (s)"] = c - t
        if "rollout" not in a.skip:
            c, t = full_rollout(cfg, b, a.steps)
            row["rollout"] = b * a.steps / t
            row["ms/step rollout"] = 1e3 * t / a.steps
        if "generations" not in a.skip and (a.ga_batches is None or b in a.ga_batches):
            first, t, robots, _ = generations(cfg, b, a.steps)
            row["GA generations"] = robots * a.steps * 2 / t
            row["GA / raw"] = row["GA generations"] / row["raw mjx.step"] if "raw mjx.step" in row else float("nan")
            row["first call (s)"] = first
        if "native" not in a.skip and b <= a.native_max:
            t = native(cfg, b, a.steps, threads)
            row[f"native {threads} thr"] = b * a.steps / t
        row["peak GiB"] = peak_gib()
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
            f"unroll {cfg.unroll}, impl {cfg.impl}"
            + (f" (graph mode {os.environ.get(rollout.WARP_GRAPH_ENV) or 'default'})"
               if cfg.impl == "warp" else "") + ", "
            f"{a.steps} steps, robot-steps/s\n\nCommand: `python benchmarks/{Path(__file__).name} "
            f"{' '.join(sys.argv[1:])}`\n")
    print("\n" + head + "\n" + table)
    if a.record:
        with open(ROOT / "benchmarks" / "RESULTS.md", "a") as f:
            f.write("\n" + head + "\n" + table + "\n")


if __name__ == "__main__":
    main()
