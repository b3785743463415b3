"""Where a time step goes: runs the rollout (policy + physics) at one batch under the JAX profiler
and reads the device's trace. Per step: wall time (untraced, and over the traced call), kernels
launched, device-busy time (the union of the kernels' intervals) and its share of the traced time; then the ops with the most device time,
named with the JAX op each was compiled from. A busy share well under 1 means the step is
bound by launching kernels, not by running them (a lever: fewer kernels, or CUDA graphs); near 1,
by the kernels themselves (a lever: cheaper ones).

Variants, in one process (XLA flags such as command buffers need a process each):
  default   the rollout as the config runs it
  (all but default, sums and takes with static_sums off, so each variant changes one lever)
  loop      MJX-JAX's solver trips in a loop (`unroll_solver=False`, the default on a CPU), with
            MJX's zoom line search (as straight and cg)
  straight  the solver's and line search's trips with no loop (`unroll_solver=True`, the GPU's)
  cg        the conjugate-gradient solver instead of Newton (no Cholesky factorisation)
  exact     straight, with the exact line search (`line_search="exact"`, the GPU's default since
            session 9) instead of MJX's zoom
  fused     exact, with each of the Newton solver's linear solves as one kernel
            (`fused_newton="gradient"`, `mjx_quad.newton.update_gradient`)
  solver    exact, with the whole Newton solver as one kernel a robot (`fused_newton=True`)
  sums      solver, with MJX's sums up the body tree as additions (`static_sums=True`)
  takes     sums, with MJX's constant-index gathers in its scans as static slices
            (`static_sums.static_takes`, experimental and off everywhere else)
Any of them with "+cc" (e.g. `exact+cc`): compiled with XLA's CUDA-graph scheduling mode
CONCURRENT, so independent kernels of the step's graphs may run at once (XLA's default, LHS, runs
them one after another); the same program otherwise.

A second table splits each variant's kernels by the stage of MJX's step they were compiled from
(MJX's own named scopes, plus scopes this script puts around the stages inside them).

    python benchmarks/profile_step.py --batch 30 --variants loop straight cg exact [--top 12]
"""

import argparse
import collections
import dataclasses
import glob
import re
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from mjx_quad import Config, rollout, static_sums, xla  # noqa: E402
from mjx_quad.cli import parse_assignments  # noqa: E402
from mjx_quad.config import TIMESTEP  # noqa: E402
from mujoco import mjx  # noqa: E402  (after mjx_quad, which hides MJX's Warp notice)

import throughput  # noqa: E402  (benchmarks/throughput.py: the same rollout program)

# Each variant's Config fields (those it leaves out are the config's own).
# static_sums is off in all but the last two, so each step of the list changes one lever.
_MJX_ZOOM = {"line_search": "zoom", "fused_newton": False, "static_sums": False}
SETTINGS = {
    "default": {},
    "loop": {"unroll_solver": False, **_MJX_ZOOM},
    "straight": {"unroll_solver": True, **_MJX_ZOOM},
    "cg": _MJX_ZOOM,
    "exact": {"unroll_solver": True, "line_search": "exact", "fused_newton": False,
              "static_sums": False},
    "fused": {"unroll_solver": True, "line_search": "exact", "fused_newton": "gradient",
              "static_sums": False},
    "solver": {"unroll_solver": True, "line_search": "exact", "fused_newton": True,
               "static_sums": False},
    "sums": {"unroll_solver": True, "line_search": "exact", "fused_newton": True,
             "static_sums": True},
}
SETTINGS["takes"] = SETTINGS["sums"]   # and `static_sums.static_takes()` (experimental)
VARIANTS = tuple(SETTINGS)
CONCURRENT = {"xla_gpu_command_buffer_scheduling_mode": "CONCURRENT"}

# Stages of MJX's step: (module, function) wrapped in a named scope of the function's name, so
# that a kernel's op name says where in the step it comes from. MJX already names the top ones.
_SCOPED = {"smooth": ("kinematics", "com_pos", "crb", "factor_m", "solve_m", "com_vel", "rne",
                      "transmission"),
           "collision_driver": ("collision",), "constraint": ("make_constraint",),
           "passive": ("passive",),
           "solver": ("_update_constraint", "_update_gradient", "_linesearch")}
STAGES = ("fwd_position", "fwd_velocity", "fwd_actuation", "fwd_acceleration", "solve", "euler",
          *(f for fs in _SCOPED.values() for f in fs))
_META = re.compile(r'^\s+(?:ROOT )?%(\S+) = .*?metadata=\{op_name="([^"]*)"')
_SHAPE = re.compile(r'^\s+(?:ROOT )?%(\S+) = (\([^=]*?\)|\S+) ')
_FRAME = re.compile(r'^\s+(?:ROOT )?%(\S+) = .*?metadata=\{[^}]*stack_frame_id=(\d+)')
_TABLE = re.compile(r'^(\d+) (?:"(.*)"|\{(.*)\})$')
NESTING = ("while", "conditional", "call")   # CPU thunks that contain other thunks


def scope_stages() -> None:
    """Wraps the stages in `_SCOPED` in named scopes (once; the physics is unchanged)."""
    import functools
    import importlib
    for mod, fns in _SCOPED.items():
        module = importlib.import_module(f"mujoco.mjx._src.{mod}")
        for f in fns:
            fn = getattr(module, f)
            if getattr(fn, "_scoped", False):
                continue

            def scoped(*a, _fn=fn, _name=f, **k):
                with jax.named_scope(_name):
                    return _fn(*a, **k)
            scoped._scoped = True
            setattr(module, f, functools.wraps(fn)(scoped))


def sources(hlo: str) -> dict[str, str]:
    """HLO instruction name -> the JAX op name it was compiled from."""
    out = {}
    for line in hlo.splitlines():
        m = _META.match(line)
        if m:
            out[m.group(1)] = m.group(2)
    return out


def origins(hlo: str) -> dict[str, str]:
    """HLO instruction name -> "shape at file:line" of the Python line it was traced from (the
    op's innermost stack frame, from the HLO text's FileNames, FileLocations and StackFrames
    tables), so that a kernel whose op name says little ("vmap()/sub") can still be found."""
    lines = hlo.splitlines()
    tables, current = collections.defaultdict(dict), None
    for line in lines:                   # a table: its name's line, then "N ..." rows
        m = _TABLE.match(line) if current else None
        if m:
            tables[current][m.group(1)] = m.group(2) if m.group(2) is not None else dict(
                kv.split("=") for kv in m.group(3).split())
        else:
            current = line if line in ("FileNames", "FileLocations", "StackFrames") else None

    def place(frame: str) -> str:
        loc = tables["FileLocations"].get(tables["StackFrames"].get(frame, {}).get(
            "file_location_id", ""), {})
        path = tables["FileNames"].get(loc.get("file_name_id", ""), "")
        return f"{Path(path).name}:{loc['line']}" if path and "line" in loc else ""

    shapes = {m.group(1): m.group(2) for m in map(_SHAPE.match, lines) if m}
    frames = {m.group(1): m.group(2) for m in map(_FRAME.match, lines) if m}
    out = {}
    for op, shape in shapes.items():
        short = shape.split("{")[0] if not shape.startswith("(") else "tuple"
        where = place(frames[op]) if op in frames else ""
        out[op] = f"{short} at {where}" if where else short
    return out


def stage(op_name: str) -> str:
    """The innermost stage of `STAGES` in a JAX op name ("other": the policy, the scan)."""
    parts = op_name.split("/")
    for p in reversed(parts):
        if p in STAGES:
            return p
    return "other"


def device_events(pb: str):
    """[(name, hlo_op, start_ns, dur_ns)] of the device's kernels and copies (the GPU's stream
    lines), or of the host's XLA thunks when no GPU plane was traced (CPU)."""
    from jax.profiler import ProfileData
    planes = list(ProfileData.from_file(pb).planes)
    gpu = [p for p in planes if p.name.startswith("/device:GPU")]
    out = []
    for p in gpu or [p for p in planes if p.name.startswith("/host:CPU")]:
        for line in p.lines:
            if gpu and not line.name.lower().startswith("stream"):
                continue
            for e in line.events:
                stats = {k: v for k, v in e.stats}
                op = stats.get("hlo_op")
                if gpu or (op and not str(op).startswith(NESTING)):
                    out.append((e.name, str(op or e.name), e.start_ns, e.duration_ns))
    return out, bool(gpu)


def busy_ns(events) -> float:
    total, end = 0.0, -1.0
    for _, _, s, d in sorted(events, key=lambda e: e[2]):
        if s >= end:
            total += d
            end = s + d
        elif s + d > end:
            total += s + d - end
            end = s + d
    return total


def variant(cfg, name, batch, steps, top, listed=(), hlo_dir=None):
    base, _, mode = name.partition("+")
    with xla.extra_options(**(CONCURRENT if mode == "cc" else {})), \
            static_sums.static_takes(base == "takes"):
        return _variant(cfg, base, name, batch, steps, top, listed, hlo_dir)


def _variant(cfg, name, label, batch, steps, top, listed, hlo_dir):
    c = dataclasses.replace(cfg, trial_seconds=steps * TIMESTEP, **SETTINGS[name])
    mx = rollout.make_mjx_model(c)
    if name == "cg":
        mx = mx.replace(opt=mx.opt.replace(solver=mjx.SolverType.CG))
    fn, g = throughput.rollout_program(c, batch, mx)
    t0 = time.perf_counter()
    compiled = fn.lower(g).compile()
    compile_s = time.perf_counter() - t0
    text = compiled.as_text()
    names, where = sources(text), origins(text)
    if hlo_dir:
        Path(hlo_dir).mkdir(parents=True, exist_ok=True)
        (Path(hlo_dir) / f"{label}.hlo.txt").write_text(text)
    dist = jax.block_until_ready(compiled(g))
    t0 = time.perf_counter()
    jax.block_until_ready(compiled(g))
    wall = (time.perf_counter() - t0) / steps
    with tempfile.TemporaryDirectory() as tmp:
        jax.profiler.start_trace(tmp)
        jax.block_until_ready(compiled(g))
        jax.profiler.stop_trace()
        pb = sorted(glob.glob(f"{tmp}/**/*.xplane.pb", recursive=True))
        events, on_gpu = device_events(pb[-1]) if pb else ([], False)
    row = {"variant": label, "compile (s)": compile_s, "ms/step (wall)": 1e3 * wall,
           "mean distance (m)": float(jnp.mean(dist))}
    by_op = collections.defaultdict(lambda: [0, 0.0])
    by_stage = collections.defaultdict(lambda: [0, 0.0])
    if events:
        kernels = [e for e in events if not e[0].lower().startswith("memcpy")]
        row["kernels/step"] = len(kernels) / steps
        row["copies/step"] = (len(events) - len(kernels)) / steps
        row["busy ms/step"] = busy_ns(events) / steps / 1e6
        span = max(e[2] + e[3] for e in events) - min(e[2] for e in events)
        row["traced ms/step"] = span / steps / 1e6   # profiling slows a step a little
        row["busy share"] = row["busy ms/step"] / row["traced ms/step"]
        row["us/kernel"] = sum(e[3] for e in kernels) / max(1, len(kernels)) / 1e3
        for _, op, _, d in events:
            for acc in (by_op[op], by_stage[stage(names.get(op, ""))]):
                acc[0] += 1
                acc[1] += d
    ranked = sorted(by_op.items(), key=lambda kv: -kv[1][1])[:top]
    tail = lambda op: "/".join(names.get(op, "").split("/")[-2:])
    table = [f"| {op} | `{tail(op)}` | {where.get(op, '')} | {n / steps:.1f} | "
             f"{d / steps / 1e3:.1f} |" for op, (n, d) in ranked]
    stages = [f"| {k} | {n / steps:.1f} | {d / steps / 1e3:.1f} |"
              for k, (n, d) in sorted(by_stage.items(), key=lambda kv: -kv[1][1])]
    for want in listed:   # every op of a stage, with its whole JAX op name
        ops = [(op, nd) for op, nd in by_op.items() if stage(names.get(op, "")) == want]
        print(f"\n{label}: every op of stage {want}, per step\n\n| op | JAX op | output at "
              f"source line | launches/step | us/step |\n|---|---|---|---|---|")
        for op, (n, d) in sorted(ops, key=lambda kv: -kv[1][1]):
            print(f"| {op} | `{names.get(op, '')}` | {where.get(op, '')} | {n / steps:.1f} | "
                  f"{d / steps / 1e3:.1f} |")
    return row, (table, stages), on_gpu


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=30)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--variants", nargs="+", default=["default"],
                    choices=[*VARIANTS, *(f"{v}+cc" for v in VARIANTS)])
    ap.add_argument("--top", type=int, default=12)
    ap.add_argument("--set", action="append", default=[], help="Config field=value")
    ap.add_argument("--list", nargs="*", default=[], metavar="STAGE",
                    help="also list every op of these stages (e.g. other) with its JAX op name")
    ap.add_argument("--hlo", metavar="DIR", help="write each variant's optimised HLO here")
    a = ap.parse_args()
    cfg = Config(**parse_assignments(a.set))
    if cfg.impl != "jax" and {v.partition("+")[0] for v in a.variants} - {"default"}:
        ap.error("the loop, straight and cg variants change MJX-JAX's solver: use impl=jax")
    dev = jax.devices()[0]
    print(f"{dev.device_kind} ({dev.platform}), impl {cfg.impl}, batch {a.batch}, {a.steps} steps, "
          f"solver {cfg.solver_iterations}/{cfg.ls_iterations}\n", flush=True)
    scope_stages()
    rows, tops = [], []
    for name in a.variants:
        row, table, on_gpu = variant(cfg, name, a.batch, a.steps, a.top, a.list, a.hlo)
        rows.append(row)
        tops.append((name, table, on_gpu))
        print(row, flush=True)
    cols = list(dict.fromkeys(k for r in rows for k in r))
    print("\n| " + " | ".join(cols) + " |\n|" + "---|" * len(cols))
    for r in rows:
        print("| " + " | ".join(f"{r[k]:.3g}" if isinstance(r.get(k), float) else str(r.get(k, ""))
                                for k in cols) + " |")
    for name, (table, stages), on_gpu in tops:
        where = "GPU kernels" if on_gpu else "host XLA thunks (no GPU trace)"
        print(f"\n{name}: the {len(table)} ops with the most {where} time, per step\n")
        print("| op | JAX op | output at source line | launches/step | us/step |\n"
              "|---|---|---|---|---|")
        print("\n".join(table))
        print(f"\n{name}: {where} by stage of the step (innermost scope), per step\n")
        print("| stage | launches/step | us/step |\n|---|---|---|")
        print("\n".join(stages))


if __name__ == "__main__":
    main()
