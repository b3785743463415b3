"""Kernels a time step: counts the device operations XLA compiled into one trip of the scan over
time steps (the rollout's, and raw `mjx.step`'s), by opcode, from the optimised HLO. At a small
batch a step is bound by launches, not arithmetic, so this count is what a latency lever must cut.
A nested loop (the solver's iterations, MJX-JAX) is counted once and listed with its trip count
when XLA knows it ("?" when data-dependent). Prints one markdown table; with `--stages`, a second
one that splits the rollout's kernels by the stage of MJX's step each was compiled from (from
the HLO's op names, with `profile_step`'s named scopes around MJX's stages). On a GPU this is the
split a profile cannot give: XLA runs the step as CUDA graphs, which a trace shows as one op.

    python benchmarks/kernels.py --batch 30 [--set impl=warp] [--stages] [--dump DIR]
"""

import argparse
import collections
import dataclasses
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from mjx_quad import Config, body, ga, rollout, rough_contact  # noqa: E402
from mjx_quad.cli import parse_assignments  # noqa: E402
from mjx_quad.config import TIMESTEP  # noqa: E402
from mujoco import mjx  # noqa: E402  (after mjx_quad, which hides MJX's Warp notice)

STEPS = 7   # a trip count no other loop of a step has, to find the scan over steps
FREE = {"parameter", "get-tuple-element", "tuple", "constant", "bitcast", "while", "call",
        "conditional", "after-all", "partition-id", "replica-id", "opt-barrier"}
_COMP = re.compile(r"^(?:ENTRY )?%(\S+) .*\{$")
_INST = re.compile(r"^\s+(?:ROOT )?%\S+ = .*? ([a-z][a-z0-9\-]*)\(")


def computations(hlo: str) -> dict[str, list[str]]:
    comps, name = {}, None
    for line in hlo.splitlines():
        m = _COMP.match(line)
        if m:
            name = m.group(1)
            comps[name] = []
        elif name is not None and line.strip() == "}":
            name = None
        elif name is not None:
            comps[name].append(line)
    return comps


def trips(line: str) -> str:
    m = re.search(r'"known_trip_count":\{"n":"(\d+)"\}', line)
    return m.group(1) if m else "?"


def census(comps, name, depth=0):
    """(opcode counts of computation `name`, [(depth, trips, counts) of nested loops])."""
    counts, loops = collections.Counter(), []
    for line in comps[name]:
        m = _INST.match(line)
        if not m:
            continue
        op = m.group(1)
        if op == "while":
            body_name = re.search(r"body=%([^,\s]+)", line).group(1)
            c, sub = census(comps, body_name, depth + 1)
            loops.append((depth + 1, trips(line), c))
            loops.extend(sub)
        elif op not in FREE:
            counts[op] += 1
    return counts, loops


def step_loop(hlo: str):
    comps = computations(hlo)
    for lines in comps.values():
        for line in lines:
            if " while(" in line and trips(line) == str(STEPS):
                return comps, re.search(r"body=%([^,\s]+)", line).group(1)
    raise RuntimeError("no loop over time steps found in the compiled program")


def describe(counts) -> str:
    return ", ".join(f"{op} {n}" for op, n in counts.most_common())


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=30)
    ap.add_argument("--set", action="append", default=[], help="Config field=value")
    ap.add_argument("--dump", help="also write each program's optimised HLO into this folder")
    ap.add_argument("--stages", action="store_true",
                    help="also split the rollout's kernels by stage of MJX's step")
    a = ap.parse_args()
    if a.stages:
        import profile_step
        profile_step.scope_stages()
    cfg = dataclasses.replace(Config(**parse_assignments(a.set)), trial_seconds=STEPS * TIMESTEP)
    mx = rollout.make_mjx_model(cfg)
    b = a.batch
    g = jnp.tile(ga.init_population(cfg, jax.random.PRNGKey(0)), (b // cfg.population + 1, 1))[:b]
    phys = body.physics_from_config(cfg)
    roll = jax.jit(lambda g: rollout.simulate(cfg, mx, phys, g, rollout.no_perturbation(b)).distance)
    d0 = rollout.initial_data(cfg, mx, b)
    qpos0, _ = body.start_pose("walk")
    q = jnp.broadcast_to(jnp.asarray(qpos0, jnp.float32), (b, qpos0.size))

    def raw(hide=False, step=mjx.step):
        @jax.jit
        def run(q):
            def one(q):
                m = rollout.loop_inputs(mx) if hide else mx
                d = d0.replace(qpos=q, ctrl=jnp.full((8,), 0.5))
                return jax.lax.scan(lambda d, _: (step(m, d), None), d, None,
                                    length=STEPS)[0].qpos
            with rough_contact.colliding_as(cfg):
                return jax.vmap(one)(q)
        return run

    dev = jax.devices()[0]
    print(f"{dev.device_kind} ({dev.platform}), impl {cfg.impl}, batch {b}, "
          f"solver {cfg.solver_iterations}/{cfg.ls_iterations}\n")
    print("| program | kernels in a step's loop body | nested loops (trips: kernels) |")
    print("|---|---|---|")
    programs = [("raw mjx.step", raw(), q), ("rollout", roll, g)]
    if hasattr(rollout, "loop_inputs") and cfg.impl == "warp":   # MJX-JAX's: a no-op
        programs.insert(1, ("raw, model as loop input (`rollout.loop_inputs`)", raw(hide=True), q))
    try:
        from mjx_quad import solver_loop
        if cfg.impl == "jax":
            programs.insert(1, ("raw, fixed solver trips (`solver_loop.step`)",
                                raw(step=solver_loop.step), q))
    except ImportError:   # an older tree (A/B runs)
        pass
    split = None
    for label, fn, arg in programs:
        hlo = fn.lower(arg).compile().as_text()
        if a.dump:
            Path(a.dump).mkdir(parents=True, exist_ok=True)
            (Path(a.dump) / (re.sub(r"\W+", "_", label).strip("_") + ".hlo")).write_text(hlo)
        comps, body_name = step_loop(hlo)
        counts, loops = census(comps, body_name)
        nested = "; ".join(f"{'  ' * (d - 1)}x{t}: {sum(c.values())} ({describe(c)})"
                           for d, t, c in loops) or "none"
        print(f"| {label} | {sum(counts.values())} ({describe(counts)}) | {nested} |")
        if a.stages and label == "rollout":
            split = by_stage(comps, body_name)
    if split is not None:
        print("\n| stage of the rollout's step | kernels (nested loops counted once) |\n|---|---|")
        for name, n in split.most_common():
            print(f"| {name} | {n} |")


def by_stage(comps, name) -> collections.Counter:
    """Kernels of computation `name` and its nested loops, by the innermost `profile_step`
    stage named in the op names of the instructions each kernel was fused from (the most
    common one); "other": the policy, the scan, and what no stage names."""
    import profile_step
    out = collections.Counter()
    for line in comps[name]:
        m = _INST.match(line)
        if not m:
            continue
        if m.group(1) == "while":
            out.update(by_stage(comps, re.search(r"body=%([^,\s]+)", line).group(1)))
            continue
        if m.group(1) in FREE:
            continue
        fused = re.search(r"calls=%([^,\s]+)", line)
        lines = comps.get(fused.group(1), []) if fused else []
        names = [n for x in lines + [line] for n in re.findall(r'op_name="([^"]*)"', x)]
        votes = collections.Counter(profile_step.stage(n) for n in names)
        votes.pop("other", None)
        out[votes.most_common(1)[0][0] if votes else "other"] += 1
    return out


if __name__ == "__main__":
    main()
