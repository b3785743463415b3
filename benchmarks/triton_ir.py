"""Size of the fused step's Triton kernels (`Config.fused_newton`), lowered for CUDA on any
machine (no GPU needed): one row per `pallas_call` of a step, named by its kernel function, with
the length of its serialised Triton IR, which the GPU's compile of that kernel starts from (a
proxy for its compile time: the whole-solver kernel made a 100-step rollout compile in 24.5 s
against 9.2 s unfused, H100).

    python benchmarks/triton_ir.py [--fused true gradient]
"""

import argparse
import re
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from mjx_quad import Config, rollout, solver_loop  # noqa: E402
from mjx_quad.cli import parse_value  # noqa: E402
from mujoco import mjx  # noqa: E402

_IR = re.compile(r'__gpu\$xla\.gpu\.triton.*?ir = "((?:[^"\\]|\\.)*)".*?name = "(\w+)"')


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--fused", nargs="+", default=["true", "gradient"])
    ap.add_argument("--batch", type=int, default=8)
    args = ap.parse_args()
    mx = rollout.make_mjx_model(Config())
    # lowering needs only the shapes: a batch of copies of the initial state
    states = jax.tree.map(lambda x: jnp.broadcast_to(x, (args.batch, *jnp.shape(x))),
                          mjx.make_data(mx))
    jax.default_backend = lambda: "gpu"   # lower the GPU's kernels (Triton), not interpret mode
    print("| fused_newton | kernel | Triton IR (kB, serialised) | lowering (s) |")
    print("|---|---|---|---|")
    for name in args.fused:
        fused = parse_value(name)
        t0 = time.perf_counter()
        text = jax.jit(jax.vmap(lambda s: solver_loop.step(mx, s, True, "exact", fused).qacc)
                       ).trace(states).lower(lowering_platforms=("cuda",)).as_text()
        took = time.perf_counter() - t0
        kernels = [(m.group(2), len(m.group(1))) for m in _IR.finditer(text)]
        for kernel, size in sorted(kernels, key=lambda k: -k[1]):
            print(f"| {name} | `{kernel}` | {size / 1e3:.1f} | {took:.1f} |")


if __name__ == "__main__":
    main()
