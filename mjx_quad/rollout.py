"""Trials: the whole batch of robots stepped at once with `vmap` over `mjx.step`, the policy fused
into the same `lax.scan` over time steps (paper: "Genetic Algorithm", fitness). The physics is
MJX-JAX or, with `Config.impl="warp"`, MJX-Warp; the code above `mjx.step` is the same.

Fitness, walking: (forward x displacement of the torso)^2, zero for backward motion (the paper).
Fitness, turning (task "turn", the paper's future work): each trial commands a left (+1) or a
right (-1) turn, alternately; its progress is the torso's heading change in the commanded
direction (rad, unwrapped step by step, so whole circles count), and fitness is its square, zero
for turning the other way: the walk fitness with heading in place of x.
Fitness, walking while turning (task "steer"): the same commands; progress is the torso's
displacement along the bearing `Config.bearing` to the commanded side of the start heading, and
fitness is the walk's on it. The legs swing fore and aft only, so the robot must turn to gain.
With `Config.facing` the progress is scaled by the torso's mean facing (`facing`) over the
steps, so that reaching the bearing backwards or sideways, with the torso turned away, does not
pay.
Fitness, standing: the torso's mean height over the second half of the trial, as a fraction of
the way from folded (0) to standing straight (1), clipped to [0, 1.5]. It rewards getting up and
staying up; starting folded, doing nothing scores 0.
A trial whose final state is NaN/inf or outside a plausible range (|x|, |y| > 50 m, z outside
[-1, 5] m), or whose torso at any step moved faster than `MAX_SPEED`, is *unstable*: it scores 0
and is counted, so NaN never reaches selection, and neither does a solver glitch that flings the
robot forward and leaves it within range.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.util
import math
import os
import warnings

import jax
import jax.numpy as jnp

from mjx_quad import body, morphology, policy, rough_contact, solver_loop, terrain
from mjx_quad import contact_jacobian  # noqa: F401  (installs its drop-in for MJX's contact rows)
from mjx_quad.config import TIMESTEP, ConfigError, MissingPackageError
from mjx_quad.mjx_import import mjx
from mjx_quad.pytree import pytree_dataclass


MAX_SPEED = 20.0   # m/s; evolved walkers' torsos peak near 1.6 m/s, a 5 m fall lands at 10 m/s


def torso_speed_sq(qvel):
    """Squared linear speed of the torso, (...,) from (..., 14) joint velocities."""
    return qvel[..., 0] ** 2 + qvel[..., 1] ** 2 + qvel[..., 2] ** 2


def is_unstable(q, v, peak_speed_sq, xp=jnp):
    """The instability test (module docstring) on final states q (..., 15), v (..., 14) and the
    trial's peak squared torso speed (...); `xp` is jax.numpy or numpy. NaN anywhere fails it."""
    finite = xp.all(xp.isfinite(q), -1) & xp.all(xp.isfinite(v), -1)
    ok = ((xp.abs(q[..., 0]) < 50) & (xp.abs(q[..., 1]) < 50) & (q[..., 2] > -1) & (q[..., 2] < 5)
          & (peak_speed_sq < MAX_SPEED ** 2))
    return ~(finite & ok)


@pytree_dataclass
class Outcome:
    """Per-trial results, each (batch,)."""

    distance: jax.Array   # the task's progress, 0 if unstable: forward x displacement of the torso
                          # (m; walk, stand), its heading change in the commanded direction
                          # (rad; turn), its displacement along the commanded bearing (m; steer;
                          # with `facing`, times the mean facing)
    fitness: jax.Array
    unstable: jax.Array   # bool


@pytree_dataclass
class Perturbation:
    """Per-trial start-state noise, friction scale and terrain, each with a leading (batch,)
    axis."""

    qpos: jax.Array          # (batch, 8) added to the joint angles
    qvel: jax.Array          # (batch, 8) added to the joint velocities
    friction_scale: jax.Array  # (batch,)
    terrain: jax.Array       # (batch,) uint32 seed of the trial's rough ground (terrain.heights);
                             # unused on flat terrain
    steer: jax.Array         # (batch,) the trial's command, +1 left, -1 right; used by the
                             # steered tasks only (the others command 0)


def commands(batch: int) -> jax.Array:
    """(batch,) turn commands +1, -1, +1, ...: a genome's adjacent trials (`score`) alternate."""
    return jnp.where(jnp.arange(batch) % 2 == 0, 1.0, -1.0)


def no_perturbation(batch: int) -> Perturbation:
    return Perturbation(qpos=jnp.zeros((batch, 8)), qvel=jnp.zeros((batch, 8)),
                        friction_scale=jnp.ones(batch), terrain=jnp.zeros(batch, jnp.uint32),
                        steer=commands(batch))


TERRAIN_STREAM = 3   # folded into a perturbation's key for its terrain seeds, so the start-state
                     # and friction draws are the same with or without rough ground


def sample_perturbation(key, batch: int, angle, velocity, friction) -> Perturbation:
    ka, kv, kf = jax.random.split(key, 3)
    return Perturbation(
        qpos=angle * jax.random.normal(ka, (batch, 8)),
        qvel=velocity * jax.random.normal(kv, (batch, 8)),
        friction_scale=jnp.maximum(1.0 + friction * jax.random.normal(kf, (batch,)), 0.0),
        terrain=jax.random.bits(jax.random.fold_in(key, TERRAIN_STREAM), (batch,), jnp.uint32),
        steer=commands(batch))


def heading(quat, xp=jnp):
    """Yaw (rad, in (-pi, pi]) of the torso's forward axis from (..., 4) quaternions (w, x, y, z):
    positive is a turn to the left."""
    w, x, y, z = (quat[..., i] for i in range(4))
    return xp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def heading_step(before, after, xp=jnp):
    """The heading change from yaw `before` to `after`, taken as the one under half a turn."""
    return xp.mod(after - before + xp.pi, 2 * xp.pi) - xp.pi


def facing(yaw, steer, bearing: float, xp=jnp):
    """How squarely a torso of heading `yaw` faces the bearing to the side `steer` commands:
    the cosine of the angle between them, 0 when it is 90 degrees or more."""
    return xp.maximum(xp.cos(yaw - steer * bearing), 0.0)


def along_bearing(bearing: float, dx, dy, steer):
    """Task "steer"'s progress: the displacement (dx, dy) along the angle `bearing` (rad) to the
    side `steer` commands (+1 left, -1 right) of the start heading."""
    return dx * math.cos(bearing) + steer * dy * math.sin(bearing)


# Name of the vmapped axis over runs (sweep programs), so that a trial can count every robot of
# the program: MJX-Warp sizes its contact buffers for all of them at once.
RUNS_AXIS = "runs"

# For each MJX-Warp model made here: (the MJX model, so the id stays its own; the native model,
# from which MJX-Warp builds a Data sized for the whole batch; MJX-JAX's contact slots and
# constraint rows for one robot). Keyed by id.
_WARP_NATIVE: dict[int, tuple] = {}

# MJX-Warp's CUDA-graph capture mode (warp.JaxCallableGraphMode), a speed setting with the same
# results: MJX_QUAD_WARP_GRAPH=none|jax|warp|warp_staged|warp_staged_ex; unset, MJX chooses
# (WARP on a GPU: the fastest measured, see benchmarks/RESULTS.md). Read when a model is made;
# evolve and sweeps cache their models per config, so set it before the first run of a process.
WARP_GRAPH_ENV = "MJX_QUAD_WARP_GRAPH"
WARP_GRAPH_MODES = ("none", "jax", "warp", "warp_staged", "warp_staged_ex")


class NondeterminismWarning(UserWarning):
    """Results of this run will not repeat bit for bit on this device."""


def _warp_graph_mode(on_gpu: bool):
    name = os.environ.get(WARP_GRAPH_ENV, "").strip().lower()
    if not name:
        return None
    if name not in WARP_GRAPH_MODES:
        raise ValueError(f"{WARP_GRAPH_ENV}={name!r}: use one of {', '.join(WARP_GRAPH_MODES)}")
    if name == "jax" and on_gpu:
        # measured (H200): CUDA_ERROR_NOT_SUPPORTED when the scan over steps runs
        raise ValueError(f"{WARP_GRAPH_ENV}=jax does not run inside a trial's lax.scan on a GPU; "
                         "use warp (the default) or warp_staged")
    import warp
    return getattr(warp.JaxCallableGraphMode, name.upper())


def make_mjx_model(cfg, mj_model=None):
    """The config's MJX model (solver settings and `cfg.impl` applied), from the default asset if
    not given."""
    for name in ("head_mass", "leg_scale", "leg_choices"):
        if mj_model is not None and getattr(cfg, name) is not None:
            raise ConfigError(f"Config.{name}={getattr(cfg, name)!r} reshapes the package's "
                              f"asset; a model of your own carries its body in its MJCF (leave "
                              f"{name} None)")
    m = body.configure(mj_model if mj_model is not None else body.load_for(cfg), cfg)
    if cfg.impl == "jax":
        return mjx.put_model(m)
    if importlib.util.find_spec("warp") is None:
        raise MissingPackageError("Config.impl='warp' needs NVIDIA Warp: pip install "
                                  "'mujoco-mjx[warp]' (the warp-lang package); or use impl='jax'")
    import warp
    from mujoco.mjx.third_party.mujoco_warp import OverflowType
    warp.config.log_level = warp.LOG_WARNING   # no line for each kernel module it loads
    on_gpu = jax.default_backend() == "gpu"
    if on_gpu:
        asked = warp.config.deterministic != warp.DeterministicMode.NOT_GUARANTEED
        warnings.warn("impl='warp' on a GPU is not deterministic: Warp's kernels sum with atomics, "
                      "so the same config and seed give another run each time (measured: a "
                      "walker's trial moved by up to 0.15 m of 3.4 m). "
                      + ("MJX_QUAD_WARP_DETERMINISTIC=1 (Warp's deterministic atomics) does not "
                         "make it repeat either (measured, H100: trials up to 1.16 m apart). "
                         if asked else "")
                      + "Use impl='jax' for reproducible runs", NondeterminismWarning, stacklevel=2)
    mx = mjx.put_model(m, impl="warp", graph_mode=_warp_graph_mode(on_gpu))
    # a solve that stops at the iteration cap is the setting, as in MJX-JAX, not an overflow
    capped = int(OverflowType.ITERATIONS | OverflowType.LS_ITERATIONS)
    quiet = int(mx.opt._impl.warn_overflow) & ~capped
    mx = mx.replace(opt=mx.opt.replace(_impl=mx.opt._impl.replace(warn_overflow=quiet)))
    room = mjx.make_data(m)   # MJX-JAX's, for one robot
    _WARP_NATIVE[id(mx)] = (mx, m, room._impl.contact.dist.shape[0], room._impl.efc_J.shape[0])
    return mx


def initial_data(cfg, mx, batch: int):
    """The Data every trial of a batch of `batch` starts from (before its pose is set). MJX-Warp
    gets the contact and constraint room that MJX-JAX allocates for one robot, for each robot of
    the batch (and of every run, inside a vmap over `RUNS_AXIS`)."""
    if cfg.impl == "jax":
        with rough_contact.colliding_as(cfg):   # its contact count
            return mjx.make_data(mx)
    if id(mx) not in _WARP_NATIVE:
        raise ValueError("an impl='warp' model must come from rollout.make_mjx_model")
    _, m, contacts, rows = _WARP_NATIVE[id(mx)]
    return mjx.make_data(m, impl="warp", naconmax=robots(batch) * contacts, njmax=rows)


def robots(batch: int) -> int:
    """Robots stepped together in the program being traced: `batch`, times the runs of a
    sweep's vmap over `RUNS_AXIS` around it."""
    try:
        return batch * jax.lax.axis_size(RUNS_AXIS)
    except NameError:   # not inside a sweep's vmap over runs
        return batch


def resolved(cfg, mx, batch: int):
    """`cfg` with `fused_newton=None` and `lanes=None` decided for a program stepping `batch`
    robots (and its sweep's runs): see `solver_loop.fused_newton_for` and `lanes_for`."""
    fused = solver_loop.fused_newton_for(mx, cfg.fused_newton, robots(batch))
    # as `step` will run it: never beside the fused solver, which holds these solves itself
    lanes = solver_loop.lanes_for(mx, cfg.lanes, fused, robots(batch))
    return dataclasses.replace(cfg, fused_newton=fused, lanes=lanes)


def loop_inputs(m):
    """For use inside a scan over steps: an MJX-Warp model with its JAX arrays behind an
    optimization barrier, so XLA cannot sink the model's constants into the loop body, where each
    constant of one repeated value becomes a broadcast kernel launched every step. MJX-Warp's
    rollout has 71 XLA kernels a step with it, 91 without (H100, batch 30; benchmarks/kernels.py);
    with the elementwise networks that came with it, 1-3% faster. An MJX-JAX model is returned as
    it is: on a GPU the barrier gave it more kernels (XLA no longer folds the constants into
    fusions)."""
    if m.impl != mjx.Impl.WARP:
        return m
    leaves, tree = jax.tree.flatten(m)
    at = [i for i, x in enumerate(leaves) if isinstance(x, jax.Array)]
    for i, x in zip(at, jax.lax.optimization_barrier([leaves[i] for i in at])):
        leaves[i] = x
    return jax.tree.unflatten(tree, leaves)


def trial_start(cfg, mx, phys, d0, pert_qpos, pert_qvel, friction_scale=None, terrain_seed=None,
                legs=None):
    """One robot's model for the scan over steps (`phys` applied to `mx`, the floor's friction
    scaled by `friction_scale` unless None, the rough ground of `terrain_seed` laid if the config
    asks for it, the body of leg choice `legs` with co-evolved legs) and its first Data: `d0` in
    the task's start pose with the perturbation added to the joints."""
    if legs is not None:
        mx = morphology.body_of(cfg, mx, legs)
    m = (body.apply_physics(mx, phys) if friction_scale is None
         else body.apply_physics(mx, phys, friction_scale))
    if cfg.terrain == "rough":
        m = terrain.on_rough_ground(m, terrain_seed, phys.rough_height)
    qpos0, qvel0 = body.start_pose(cfg.task, cfg.leg_scale)
    if legs is not None:
        qpos0 = morphology.start_qpos(cfg, legs)
    qpos0 = jnp.asarray(qpos0, jnp.float32).at[7:15].add(pert_qpos)
    qvel0 = jnp.asarray(qvel0, jnp.float32).at[6:14].add(pert_qvel)
    return loop_inputs(m), d0.replace(qpos=qpos0, qvel=qvel0)


def physics_step(cfg, m, d, u, carpet_mu=None):
    """One time step of the physics under control `u`, with the config's solver settings, on the
    carpet of friction `carpet_mu` from `cfg.carpet_at` on, if the config lays one."""
    if cfg.carpet_at is not None:
        m = body.on_carpet(m, d.geom_xpos, cfg.carpet_at, carpet_mu)
    with rough_contact.colliding_as(cfg):
        return solver_loop.step(m, d.replace(ctrl=u), cfg.unroll_solver, cfg.line_search,
                                cfg.fused_newton, cfg.static_sums, cfg.lanes)


def carpet_mu(phys, friction_scale=None):
    """The carpet's friction in a trial: scaled by the trial's floor-friction scale, if any."""
    return phys.carpet_friction if friction_scale is None else phys.carpet_friction * friction_scale


def _trial(cfg, mx, phys, d0, genome, pert_qpos, pert_qvel, friction_scale, terrain_seed, steer,
           per_robot=None):
    """One robot, one trial (vmapped by `simulate`), from `d0` (`initial_data`); `per_robot`,
    a `robot_flags` entry or None, is for `batched_as`."""
    scale = friction_scale if cfg.perturb_friction > 0 else None
    legs = None if cfg.leg_choices is None else morphology.level(cfg, genome)
    m, d = trial_start(cfg, mx, phys, d0, pert_qpos, pert_qvel, scale, terrain_seed, legs)
    mu = carpet_mu(phys, scale)
    x0, y0 = d.qpos[0], d.qpos[1]
    ctrl = policy.decode(cfg, genome)
    grav = body.gravity(phys.pitch)
    steps = cfg.steps
    half = steps // 2
    turn = cfg.task == "turn"
    faced = cfg.task == "steer" and cfg.facing
    steer = steer if cfg.steered else 0.0

    def step(carry, i):
        # acc: heights of the second half, (turn) heading steps or (steer, facing) the facings;
        # y: the CTRNN's state or None
        d, acc, peak, yaw, y = carry
        u, y = policy.control(cfg, ctrl, i * TIMESTEP, d.qpos, d.qvel, grav, phys.friction,
                              phys.strength, steer, y)
        d = physics_step(cfg, m, d, u, mu)
        if turn:
            new = heading(d.qpos[3:7])
            acc, yaw = acc + heading_step(yaw, new), new
        elif faced:
            acc = acc + facing(heading(d.qpos[3:7]), steer, cfg.bearing)
        else:
            acc = acc + jnp.where(i >= half, d.qpos[2], 0.0)
        return (d, acc, jnp.maximum(peak, torso_speed_sq(d.qvel)), yaw, y), None

    # the peak counts the start state too
    start = (d, jnp.float32(0), torso_speed_sq(d.qvel), heading(d.qpos[3:7]),
             policy.initial_state(cfg))
    start = batched_as(start, per_robot)
    (d, acc, peak, _, _), _ = jax.lax.scan(step, start, jnp.arange(steps), unroll=cfg.unroll)
    q = d.qpos
    unstable = is_unstable(q, d.qvel, peak)
    if turn:
        progress = steer * acc
    elif cfg.task == "steer":
        progress = along_bearing(cfg.bearing, q[0] - x0, q[1] - y0, steer)
        if faced:
            progress = progress * (acc / steps)
    else:
        progress = q[0] - x0
    distance = jnp.where(unstable, 0.0, progress)
    if cfg.task != "stand":
        fitness = jnp.maximum(distance, 0.0) ** 2
    else:
        mean_h = acc / (steps - half)
        low, high = ((body.folded_height(cfg.leg_scale), body.stand_height(cfg.leg_scale))
                     if legs is None else morphology.stand_heights(cfg, legs))
        frac = (mean_h - low) / (high - low)
        fitness = jnp.clip(frac, 0.0, 1.5)
    fitness = jnp.where(unstable, 0.0, fitness)
    return Outcome(distance=distance, fitness=fitness, unstable=unstable)


def simulate(cfg, mx, phys, genomes: jax.Array, pert: Perturbation) -> Outcome:
    """Run one trial for each row of `genomes` (batch, genome_size) under `pert`."""
    batch = genomes.shape[0]
    cfg = resolved(cfg, mx, batch)
    d0 = initial_data(cfg, mx, batch)
    return jax.vmap(functools.partial(_trial, cfg, mx, phys, d0))(
        genomes, pert.qpos, pert.qvel, pert.friction_scale, pert.terrain, pert.steer,
        robot_flags(cfg, genomes))


def robot_flags(cfg, genomes: jax.Array) -> jax.Array | None:
    """(batch,) bools batched as `genomes` is (per robot, and per run inside a sweep's vmap);
    their values do not matter. For `batched_as`; None with MJX-Warp, whose Data is the whole
    batch's."""
    return genomes[:, 0] == genomes[:, 0] if cfg.impl == "jax" else None


def batched_as(tree, flag):
    """`tree` unchanged, but every leaf batched as `flag` is (a `robot_flags` entry; None leaves
    it as it is). A trial's scan starts so: vmap's rule for a scan otherwise batches the traced
    step twice, once to learn which carries the steps make per robot (on a CPU 0.5 s of the
    paper chunk's first trace, 1.6 s of a sweep's; the same results to the bit)."""
    if flag is None:
        return tree
    # select(flag, a, a) is a; not jnp.where, which returns an empty array as it is
    return jax.tree.map(lambda a: jax.lax.select(jnp.broadcast_to(flag, jnp.shape(a)), a, a),
                        tree)


def score(cfg, mx, phys, genomes: jax.Array, key) -> tuple[jax.Array, Outcome]:
    """Fitness (pop,) of each genome: the mean over `cfg.trials` trials, perturbed by draws from
    `key` when the config perturbs. Also the per-trial outcomes, shaped (pop, trials)."""
    pop = genomes.shape[0]
    batch = pop * cfg.trials
    if cfg.perturbed:
        pert = sample_perturbation(key, batch, cfg.perturb_angle, cfg.perturb_velocity,
                                   cfg.perturb_friction)
    else:
        pert = no_perturbation(batch)
    rep = jnp.repeat(genomes, cfg.trials, axis=0)          # (pop * trials, G), trials adjacent
    out = simulate(cfg, mx, phys, rep, pert)
    out = jax.tree.map(lambda a: a.reshape(pop, cfg.trials), out)
    return out.fitness.mean(axis=1), out


def robot_steps(cfg, generations: int = 1) -> int:
    """Simulated robot-steps of `generations` generations."""
    return cfg.population * cfg.trials * cfg.steps * generations


__all__ = ["Outcome", "Perturbation", "make_mjx_model", "initial_data", "simulate", "score",
           "robot_steps", "no_perturbation", "sample_perturbation", "commands", "heading",
           "RUNS_AXIS",
           "NondeterminismWarning", "WARP_GRAPH_ENV"]
