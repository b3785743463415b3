"""Saved walkers, square wave or neural CPG (`Config.rhythm`), side by side. For each:
- its distance over the same perturbed re-trials on both engines, and its gait;
- the front-left hip's period in the walking body;
- the "fictive" rhythm: the CTRNN run with its inputs held at the start pose, the legs still, as
  a neuroscientist cuts a CPG off from its sensory feedback. A rhythm that survives there is
  central; one that stops needs the body's feedback to oscillate;
- how far it walks with its time gene (the period, or tau) scaled by 0.84 and 1.19, as a
  fraction of its distance on the same re-trials (the paper's period experiment).
Prints one markdown table.

    python benchmarks/cpg.py RESULT_DIR [RESULT_DIR ...] [--n 16]
"""

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from mjx_quad import Result, analysis, body, policy, replay  # noqa: E402
from mjx_quad.config import TIMESTEP  # noqa: E402


def period_of(signal: np.ndarray) -> float | None:
    """Mean period (s) from the sign changes of `signal` (two a cycle), None under 2 cycles."""
    flips = np.flatnonzero(np.diff(np.sign(signal)) != 0)
    if len(flips) < 4:
        return None
    return float(2 * np.mean(np.diff(flips)) * TIMESTEP)


def fictive_period(cfg, genome, seconds: float = 10.0) -> float | None:
    """The front-left CPG's period (its hidden unit of the largest swing) with every input held
    at the start pose's, over the second half of `seconds`; None when it settles (no rhythm of
    its own)."""
    qpos, qvel = body.start_pose(cfg.task, cfg.leg_scale)
    phys = body.physics_from_config(cfg)
    s = policy.sense(cfg, jnp.asarray(qpos, jnp.float32), jnp.asarray(qvel, jnp.float32),
                     body.gravity(phys.pitch), jnp.zeros(4), phys.friction, phys.strength)
    x, c = policy.network_inputs(cfg, s), policy.decode(cfg, jnp.asarray(genome))

    def step(y, _):
        y = policy.act(cfg, c, x, y)[2]
        return y, jnp.tanh(y[0])

    n = int(round(seconds / TIMESTEP))
    trace = np.asarray(jax.lax.scan(step, policy.initial_state(cfg), None, length=n)[1])
    late = trace[n // 2:]
    k = int(np.argmax(np.ptp(late, axis=0)))
    return period_of(late[:, k] - late[:, k].mean()) if np.ptp(late[:, k]) > 0.05 else None


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("results", nargs="+")
    ap.add_argument("--n", type=int, default=replay.MJX_BATCH, help="re-trials a walker")
    args = ap.parse_args()
    fmt = lambda v: "none" if v is None else f"{v:.2f}"
    print(f"{args.n} re-trials a walker, joints perturbed by its config's re-trial angle; "
          "distances in m, mean +- sd; periods in s\n")
    print("| result | rhythm | weights | C engine | MJX | engines agree | gait (feet) | "
          "period walking | fictive period | time gene x0.84 / x1.19 |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for path in args.results:
        r = Result.load(path)
        cfg, g = r.config, np.asarray(r.best_genome, np.float32)
        pert = analysis.perturbations(jax.random.PRNGKey(5), args.n, cfg.retrial_angle)
        s = analysis.engine_summaries(cfg, g, pert)
        traj = replay.replay(cfg, g)
        hip = traj.joint_pos[len(traj.time) // 2:, 0]     # the front-left hip, second half
        walking = period_of(hip - hip.mean())
        neural = cfg.rhythm == "neural"
        fictive = fictive_period(cfg, g) if neural else g[cfg.num_weights]   # imposed
        scaled = analysis.period_experiment(cfg, g, factors=(0.841, 1.0, 1.189), n=8).mean(1)
        cell = lambda e: f"{s[e]['mean']:.3f} +- {s[e]['std']:.3f}"
        print(f"| {Path(path).name} | {cfg.rhythm} | {cfg.num_weights} | {cell('native')} | "
              f"{cell('mjx')} | {analysis.agree(s['native'], s['mjx'])} | "
              f"{analysis.gait_of(traj, cfg.leg_scale)['feet']} | {fmt(walking)} | "
              f"{fmt(fictive)}{'' if neural else ' (imposed)'} | "
              f"{scaled[0] / scaled[1]:.2f} / {scaled[2] / scaled[1]:.2f} |", flush=True)


if __name__ == "__main__":
    main()
