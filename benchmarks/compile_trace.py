"""Where XLA's compile of the paper run's chunk program goes (issue 4): traces and lowers the chunk
program `evolve` runs, then compiles it under the JAX profiler and sums the host's trace events
by name (XLA's passes, LLVM, ptxas, Triton, autotuning: whatever XLA annotates). Prints the
compile's wall and one table of the events with the most time; nested events each count, so the
rows overlap.

    python benchmarks/compile_trace.py --preset paper --top 40

`--trace-only` times the first trace of the chunk program alone (what a fresh paper run pays;
Python-bound, so a CPU measures it too), and `--gpu-settings` traces the GPU's program on any
backend (`fused_newton`, `static_sums`, `unroll_solver`, the exact search):

    python benchmarks/compile_trace.py --trace-only --gpu-settings
"""

import argparse
import collections
import dataclasses
import glob
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import jax  # noqa: E402

from mjx_quad import config as config_mod, evolution, rollout  # noqa: E402


def host_events(pb: str):
    """[(name, thread, duration_ns)] of the host's trace events."""
    from jax.profiler import ProfileData
    out = []
    for plane in ProfileData.from_file(pb).planes:
        if not plane.name.startswith("/host"):
            continue
        for line in plane.lines:
            for e in line.events:
                out.append((e.name, line.name, e.duration_ns))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--top", type=int, default=40)
    ap.add_argument("--trace-only", action="store_true", help="time the first trace, then stop")
    ap.add_argument("--gpu-settings", action="store_true", help="the GPU's solver settings")
    a = ap.parse_args()
    cfg = config_mod.preset(a.preset)
    if a.gpu_settings:
        cfg = dataclasses.replace(cfg, unroll_solver=True, line_search="exact", fused_newton=True,
                                  static_sums=True)
    mx = rollout.make_mjx_model(cfg)
    run = evolution.make_chunk(cfg, mx, evolution.chunk_length(cfg))
    state, params = evolution.init_state(cfg), evolution.params_from_config(cfg)
    if a.trace_only:
        t0 = time.perf_counter()
        run.trace(state, params)
        print(f"{jax.devices()[0].platform}, preset {a.preset}: first trace "
              f"{time.perf_counter() - t0:.3f} s")
        return
    t0 = time.perf_counter()
    lowered = run.lower(state, params)
    lower_s = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        jax.profiler.start_trace(tmp)
        t0 = time.perf_counter()
        lowered.compile()
        compile_s = time.perf_counter() - t0
        jax.profiler.stop_trace()
        pb = sorted(glob.glob(f"{tmp}/**/*.xplane.pb", recursive=True))
        events = host_events(pb[-1]) if pb else []
    dev = jax.devices()[0]
    print(f"{dev.device_kind} ({dev.platform}), preset {a.preset}: trace and lower {lower_s:.2f} s, "
          f"XLA compile {compile_s:.2f} s (under the profiler), {len(events)} host events\n")
    by_name = collections.defaultdict(lambda: [0, 0, set()])
    for name, thread, dur in events:
        row = by_name[name]
        row[0] += 1
        row[1] += dur
        row[2].add(thread)
    print("| event | count | total s | threads |\n|---|---|---|---|")
    for name, (n, dur, threads) in sorted(by_name.items(), key=lambda kv: -kv[1][1])[:a.top]:
        print(f"| `{name[:90]}` | {n} | {dur / 1e9:.3f} | {len(threads)} |")


if __name__ == "__main__":
    main()
