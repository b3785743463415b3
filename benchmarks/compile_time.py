"""Compile time against run time of the paper run's program: for each variant of XLA compile
options, the chunk program `evolve` runs (`chunk` generations in one `lax.scan`) is traced and
lowered, compiled, run once and run again, in one process, so the variants are an A/B on one
machine. Prints one markdown table with the paper run each variant predicts (lower + compile +
chunks x steady chunk time) and the chunk's best fitness (a different rounding shows as another
history).

    python benchmarks/compile_time.py --preset paper \
        --variants default llvm_par:xla_gpu_enable_llvm_module_compilation_parallelism=true

A variant is NAME or NAME:KEY=VALUE[,KEY=VALUE...] (a list value as KEY=A,B,C); `default` is
XLA's settings. The first variant also pays the process's one-off costs (its first trace of
MJX): list `default` first and again at the end to see them. The options go
to the program as `compiler_options` (`xla.extra_options`); XLA refuses one it does not know.

`--saves N` then times N checkpoints of the chunk's state as `evolve` writes them, part by part
(the state to the host, the model's fingerprint, orbax's save, the history's CSV), in a second
table.
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import jax  # noqa: E402

from mjx_quad import checkpoint, config as config_mod, evolution, result, rollout, xla  # noqa: E402
from mjx_quad.cli import parse_assignments  # noqa: E402


def parse_variant(text: str) -> tuple[str, dict]:
    name, _, opts = text.partition(":")
    items = []
    for item in filter(None, opts.split(",")):
        if "=" in item or not items:
            items.append(item)
        else:   # a list value: KEY=A,B,C
            items[-1] += "," + item
    return name, parse_assignments(items)


def measure(cfg, opts: dict) -> tuple[dict, tuple]:
    """The variant's timings, and (model, state, metrics) after its second chunk."""
    length = evolution.chunk_length(cfg)
    mx = rollout.make_mjx_model(cfg)
    with xla.extra_options(**opts):
        run = evolution.make_chunk(cfg, mx, length)
    state, params = evolution.init_state(cfg), evolution.params_from_config(cfg)
    t0 = time.perf_counter()
    lowered = run.lower(state, params)
    t1 = time.perf_counter()
    compiled = lowered.compile()
    t2 = time.perf_counter()
    s1, m = jax.block_until_ready(compiled(state, params))
    t3 = time.perf_counter()
    s2, m2 = jax.block_until_ready(compiled(s1, params))
    t4 = time.perf_counter()
    chunks = cfg.generations // length
    steady = t4 - t3
    return {"lower": t1 - t0, "compile": t2 - t1, "first": t3 - t2, "steady": steady,
            "ms_step": 1e3 * steady / (length * cfg.steps),   # the trials run as one batch
            "paper": (t1 - t0) + (t2 - t1) + (t3 - t2) + (chunks - 1) * steady,
            "best": float(m["best"][-1])}, (mx, s2, m2)


def time_saves(cfg, mx, state, metrics, n: int) -> None:
    """Times `n` checkpoints as `evolve._save` writes them, each part on its own."""
    history = jax.device_get(metrics)
    parts = {"state to host": [], "model fingerprint": [], "orbax save": [], "history CSV": []}
    with tempfile.TemporaryDirectory() as d, checkpoint.Checkpoints(d) as store:
        for step in range(n):
            t0 = time.perf_counter()
            host = jax.device_get(state)
            t1 = time.perf_counter()
            model = evolution._model_digest(mx)
            t2 = time.perf_counter()
            store.save(step, host, history, cfg.to_dict(), extra={"model": model})
            t3 = time.perf_counter()
            result.write_history_csv(store.run_dir / "history.csv", history)
            t4 = time.perf_counter()
            for k, dt in zip(parts, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
                parts[k].append(dt)
    print(f"\n{n} checkpoints of the chunk's state (ms each: first, median of the rest)\n")
    print("| part | first (ms) | median (ms) |\n|---|---|---|")
    for k, ts in parts.items():
        rest = sorted(ts[1:]) or ts
        print(f"| {k} | {1e3 * ts[0]:.1f} | {1e3 * rest[len(rest) // 2]:.1f} |")


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--preset", default="paper")
    p.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE")
    p.add_argument("--variants", nargs="+", default=["default"])
    p.add_argument("--saves", type=int, default=0, metavar="N",
                   help="then time N checkpoints of the state, part by part")
    a = p.parse_args()
    cfg = config_mod.preset(a.preset, **parse_assignments(a.set))
    dev = jax.devices()[0]
    print(f"{dev.platform} ({dev.device_kind}), preset {a.preset} {' '.join(a.set)}, "
          f"{cfg.generations} generations in chunks of {evolution.chunk_length(cfg)}\n")
    print("| variant | options | lower (s) | compile (s) | first chunk run (s) | steady chunk (s) "
          "| ms a step | predicted run (s) | best fitness, first chunk |")
    print("|---|---|---|---|---|---|---|---|---|")
    last = None
    for v in a.variants:
        name, opts = parse_variant(v)
        shown = ", ".join(f"{k}={val}" for k, val in opts.items()) or "XLA's"
        try:
            r, last = measure(cfg, opts)
        except Exception as e:   # noqa: BLE001  (an option XLA refuses: a row, not an abort)
            print(f"| {name} | {shown} | failed: {str(e).splitlines()[0][:120]} |||||||", flush=True)
            continue
        print(f"| {name} | {shown} | {r['lower']:.1f} | {r['compile']:.1f} | {r['first']:.2f} | "
              f"{r['steady']:.2f} | {r['ms_step']:.3f} | {r['paper']:.1f} | {r['best']:.6f} |",
              flush=True)
    if a.saves and last is not None:
        time_saves(cfg, *last, a.saves)


if __name__ == "__main__":
    main()
