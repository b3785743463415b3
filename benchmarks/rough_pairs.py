"""What each of the robot's contact pairs costs on rough ground (issue 4's rough-ground
throughput): MJX's raw step (`mjx.step`, vmapped, in a `lax.scan`) of the asset on the height
field with all its pairs, with the torso's pair colliding by points (`mjx_quad.rough_contact`),
with the limbs' too, and with some pairs deleted from the model, against the paper's plane.
The robots start standing at x = 1 m, where the bumps have their full height, raised by that
height. Prints one table (robot-steps/s after compile, the median of 3 calls).

    python benchmarks/rough_pairs.py --batch 30 --steps 40 --height 0.02
"""

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from mjx_quad import body, rough_contact, terrain  # noqa: E402
from mjx_quad.mjx_import import mjx  # noqa: E402

SHINS = ("fl_shin", "fr_shin", "rl_shin", "rr_shin")
VARIANTS = (("the plane (the paper's floor)", None, (), ("mjx", "mjx")),
            ("rough, all pairs", "rough", (), ("mjx", "mjx")),
            ("rough, all pairs, the torso's by points (`box_contact`)", "rough", (), ("points", "mjx")),
            ("rough, all pairs by points (`box_contact`, `limb_contact`)", "rough", (),
             ("points", "points")),
            ("rough, no torso pair", "rough", ("torso",), ("mjx", "mjx")),
            ("rough, no head pair", "rough", ("head",), ("mjx", "mjx")),
            ("rough, no shin pairs", "rough", SHINS, ("mjx", "mjx")),
            ("rough, the feet's pairs only", "rough", ("torso", "head") + SHINS, ("mjx", "mjx")))


def model(ground, drop, height) -> mujoco.MjModel:
    spec = mujoco.MjSpec.from_file(str(body.ASSET))
    if ground == "rough":
        terrain.add_to(spec, "floor")
    for p in list(spec.pairs):
        if p.name in drop:
            spec.delete(p)
    m = spec.compile()
    if ground == "rough":
        m.hfield_data[:] = np.asarray(terrain.hfield_data(terrain.heights(3, height)))
    return m


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=30)
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--height", type=float, default=0.02, help="bumps up to this (m)")
    a = ap.parse_args()
    print(f"{jax.devices()[0].device_kind}: batch {a.batch}, {a.steps} steps, bumps up to "
          f"{a.height} m\n")
    qpos0, _ = body.start_pose("walk")
    qpos0 = np.asarray(qpos0, np.float32).copy()
    qpos0[0], qpos0[2] = 1.0, qpos0[2] + a.height
    print("| model | contacts (first robot, last step) | robot-steps/s | compile (s) |\n"
          "|---|---|---|---|")
    for name, ground, drop, box in VARIANTS:
        m = model(ground, drop, a.height)
        mx = mjx.put_model(m)

        def run(ds, mx=mx):
            step = jax.vmap(lambda x: mjx.step(mx, x))
            return jax.lax.scan(lambda c, _: (step(c), None), ds, None, length=a.steps)[0]

        fn = jax.jit(run)
        with rough_contact.colliding(*box):     # the Data's contact count, and the trace
            d = mjx.make_data(m).replace(qpos=jnp.asarray(qpos0))
            ds = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (a.batch,) + x.shape), d)
            t0 = time.perf_counter()
            jax.block_until_ready(fn(ds))
            compile_s = time.perf_counter() - t0
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            out = jax.block_until_ready(fn(ds))
            times.append(time.perf_counter() - t0)
        dt = float(np.median(times))
        ncon = int(np.sum(np.asarray(out._impl.contact.dist[0]) < 0))
        print(f"| {name} | {ncon} | {a.batch * a.steps / dt:,.0f} | {compile_s:.1f} |", flush=True)


if __name__ == "__main__":
    main()
