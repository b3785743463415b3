"""Replay one genome for one trial and record what happened, on the native C engine or on MJX
(paper: "Evolution of Walking": the amble gait, the lag of Figure 4).

Both engines use the same MJCF (`body.load_mj_model`, solver settings from `body.configure`), the
same physical parameters (`body.apply_physics_native` / `body.apply_physics`) and the same policy
code (`policy.rhythm`, `sense`, `network_inputs`, `act`, jitted, in float32):
  native  the C engine, `mujoco.mj_step` (float64)
  mjx     `mjx.step` inside a `lax.scan`, as `rollout` runs it (float32)
The body uses explicit Euler velocity servos (assets/quadruped.xml), which both engines integrate
the same way: one step with every servo saturated gives the same joint velocities on both
(tests/test_replay.py). They differ in float precision and in their contact solvers' rounding.

Time convention: record i holds the state at t = i * TIMESTEP (before step i), the oscillator,
network inputs and outputs computed from it, and the foot contacts of that state. A foot touches
the floor when its sphere's contact distance to the floor plane (z = 0) is <= 0, which is the
distance MuJoCo's sphere-plane collision computes; on rough ground, when its centre is within a
radius of the plane of the ground's triangle under it (`terrain.ground_distance`: MuJoCo's own
foot contacts at 99% of the steps of a walker on bumps of 0.03 m, tests/test_rough.py).

Single trajectories are chaotic (README "Determinism"), so compare engines with
`distances` over perturbed re-trials, never one trajectory against another.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mjx_quad import body, morphology, policy, rollout, terrain, xla
from mjx_quad.config import TIMESTEP

ENGINES = ("native", "mjx")


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """One recorded trial (T = cfg.steps records)."""

    engine: str
    time: np.ndarray        # (T,) s
    qpos: np.ndarray        # (T, 15) torso position (3), torso quaternion (4), 8 joint angles
    qvel: np.ndarray        # (T, 14) torso linear (3) and angular (3) velocity, 8 joint velocities
    osc: np.ndarray         # (T, 4) each leg's rhythm (FL, FR, RL, RR): the oscillator's square
                            # wave, or (neural rhythm) tanh of its first hidden unit's state
    inputs: np.ndarray      # (T, 4, n_in) per-leg network inputs, or (T, 1, n_in) one network
    outputs: np.ndarray     # (T, 4, 2) raw outputs (hip, knee) per leg, or (T, n_out)
    contacts: np.ndarray    # (T, 4) bool: foot touches the floor
    shin_contacts: np.ndarray  # (T, 4) bool: shin touches the floor (a leg walking on its knee)
    final_qpos: np.ndarray  # (15,) after the last step
    final_qvel: np.ndarray  # (14,)
    peak_speed_sq: float    # the torso's peak squared linear speed over the trial (m^2/s^2)
    ground: np.ndarray | None = None   # (NROW, NCOL) heights (m) of the trial's rough ground
                                       # (mjx_quad.terrain), None on the flat floor
    steer: float | None = None   # the command of a steered trial (+1 left, -1 right)
    bearing: float | None = None   # rad, a steer-task trial's: progress is along it, not turned
    facing: bool = False    # a steer trial's progress is scaled by the mean facing (`Config.facing`)

    @property
    def torso_pos(self) -> np.ndarray:
        return self.qpos[:, :3]

    @property
    def torso_quat(self) -> np.ndarray:
        return self.qpos[:, 3:7]

    @property
    def joint_pos(self) -> np.ndarray:
        return self.qpos[:, 7:15]

    @property
    def joint_vel(self) -> np.ndarray:
        return self.qvel[:, 6:14]

    @property
    def unstable(self) -> bool:
        return bool(_unstable(self.final_qpos, self.final_qvel, self.peak_speed_sq))

    @property
    def heading(self) -> np.ndarray:
        """(T + 1,) the torso's heading (rad, left positive) at each record and after the last
        step, unwrapped, so that it keeps counting past half a turn."""
        quat = np.concatenate([self.torso_quat, self.final_qpos[None, 3:7]])
        return np.unwrap(rollout.heading(quat, np))

    @property
    def turn(self) -> float:
        """The heading change over the trial (rad, left positive)."""
        h = self.heading
        return float(h[-1] - h[0])

    @property
    def distance(self) -> float:
        """The task's progress, 0 if unstable (as in `rollout`): forward x displacement (m), in
        a turn trial the heading change in the commanded direction (rad), in a steer trial the
        displacement along the commanded bearing (m; with `facing`, times `mean_facing`)."""
        if self.unstable:
            return 0.0
        dx, dy = self.final_qpos[:2] - self.qpos[0, :2]
        if self.bearing is not None:
            along = float(rollout.along_bearing(self.bearing, dx, dy, self.steer))
            return along * self.mean_facing if self.facing else along
        if self.steer is not None:
            return self.steer * self.turn
        return float(dx)

    @property
    def mean_facing(self) -> float:
        """A steer trial's mean facing towards its bearing over the steps (`rollout.facing`,
        after each step, as the rollout counts it)."""
        return float(np.mean(rollout.facing(self.heading[1:], self.steer, self.bearing, np)))

    @property
    def unit(self) -> str:
        return "rad" if self.steer is not None and self.bearing is None else "m"

    @property
    def duration(self) -> float:
        return len(self.time) * TIMESTEP

    @property
    def speed(self) -> float:
        return self.distance / self.duration


def _unstable(q: np.ndarray, v: np.ndarray, peak_speed_sq) -> np.ndarray:
    """rollout's instability test on (..., 15) / (..., 14) final states and peak speeds."""
    with np.errstate(invalid="ignore"):
        return rollout.is_unstable(q, v, np.asarray(peak_speed_sq), xp=np)


def single_perturbation(qpos=None, qvel=None, friction_scale: float = 1.0,
                        terrain: int = 0, steer: float = 1.0) -> rollout.Perturbation:
    """A one-trial start perturbation: (8,) joint-angle and (8,) joint-velocity offsets, a
    friction scale, the seed of the trial's rough ground (used on rough terrain only) and the
    command (steered tasks only; +1 left, -1 right)."""
    z = np.zeros(8, np.float32)
    return rollout.Perturbation(qpos=np.asarray(z if qpos is None else qpos, np.float32),
                                qvel=np.asarray(z if qvel is None else qvel, np.float32),
                                friction_scale=np.float32(friction_scale),
                                terrain=np.uint32(terrain), steer=np.float32(steer))


def _batched(pert: rollout.Perturbation | None, k: int) -> rollout.Perturbation:
    if pert is None:
        return jax.device_get(rollout.no_perturbation(k))
    return rollout.Perturbation(qpos=np.asarray(pert.qpos, np.float32).reshape(k, 8),
                                qvel=np.asarray(pert.qvel, np.float32).reshape(k, 8),
                                friction_scale=np.asarray(pert.friction_scale, np.float32).reshape(k),
                                terrain=np.asarray(pert.terrain, np.uint32).reshape(k),
                                steer=np.asarray(pert.steer, np.float32).reshape(k))


def replay(cfg, genome, engine: str = "native", perturb: rollout.Perturbation | None = None,
           physics: body.Physics | None = None) -> Trajectory:
    """Run `genome` for one trial of `cfg` on `engine` (one of ENGINES) and record it.

    `perturb` (see `single_perturbation`) offsets the start joint angles and velocities, scales
    the floor friction, picks the rough ground (terrain seed 0 if not given) and gives a turn
    or steer task's command (+1, left, if not given); `physics`
    overrides the config's friction, pitch, strength, carpet friction and bump height.
    """
    check_engine(engine)
    cfg, genome = morphology.fixed(cfg, _check_genome(cfg, genome))
    genome = genome[None]
    phys = body.physics_from_config(cfg) if physics is None else physics
    pert = _batched(perturb, 1)
    if engine == "native":
        rec = _native(cfg, genome, pert, phys, record=True)
    else:
        rec = jax.device_get(_mjx_fn(cfg, True)(phys, jnp.asarray(genome), pert))
    return _trajectory(cfg, engine, phys, pert, rec, 0)


def native_replays(cfg, genomes) -> list[Trajectory]:
    """`replay` of each of (K, G) genomes (legs fixed: not with `leg_choices`), unperturbed, on
    the C engine, stepped in lockstep with one policy call a step for all: each trajectory is
    the one `replay(cfg, genomes[k])` records, to the bit (a trial has its own MjData, and the
    policy is elementwise per robot)."""
    g = _check_genomes(cfg, genomes)
    phys = body.physics_from_config(cfg)
    pert = _batched(None, len(g))
    rec = _native(cfg, g, pert, phys, record=True)
    return [_trajectory(cfg, "native", phys, pert, rec, k) for k in range(len(g))]


def _trajectory(cfg, engine, phys, pert, rec: dict, k: int) -> Trajectory:
    """Trial `k` of a record (arrays with a leading trial axis) as a Trajectory."""
    rec = {n: np.asarray(v)[k] for n, v in rec.items()}
    ground = (_ground(pert.terrain[k], phys.rough_height) if cfg.terrain == "rough" else None)
    rec.pop("turn")   # Trajectory.turn and .mean_facing have them from the record
    rec.pop("facing")
    steer = float(pert.steer[k]) if cfg.steered else None
    return Trajectory(engine=engine, time=np.arange(cfg.steps) * TIMESTEP, ground=ground,
                      steer=steer, bearing=cfg.bearing if cfg.task == "steer" else None,
                      facing=cfg.task == "steer" and cfg.facing,
                      contacts=rec.pop("contacts").astype(bool),
                      shin_contacts=rec.pop("shin_contacts").astype(bool),
                      peak_speed_sq=float(rec.pop("peak_speed_sq")), **rec)


def distances(cfg, genome, pert: rollout.Perturbation, engine: str = "native",
              physics: body.Physics | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Distance (K,) and unstable flag (K,) of `genome` on K trials perturbed by `pert`
    (fields with a leading (K,) axis, as from `rollout.sample_perturbation`). `genome` is one
    genome for all K trials, or (K, G), one a trial (its legs fixed: not with `leg_choices`,
    whose genomes `morphology.fixed` resolves one at a time). The distance is
    the task's progress, as `rollout.Outcome.distance`: in a turn task, radians turned as
    commanded; in a steer task, metres along the commanded bearing (times the mean facing, with
    `Config.facing`)."""
    check_engine(engine)
    k = np.asarray(pert.friction_scale).reshape(-1).shape[0]
    genome = np.asarray(genome, np.float32)
    if genome.ndim not in (1, 2):
        raise ValueError(f"genome must have shape ({cfg.genome_size},), or ({k}, "
                         f"{cfg.genome_size}) for one a trial; got {genome.shape}")
    if genome.ndim == 2:
        genomes = _check_genomes(cfg, genome, k)
    else:
        cfg, genome = morphology.fixed(cfg, _check_genome(cfg, genome))
        genomes = np.broadcast_to(genome, (k, genome.shape[0]))
    phys = body.physics_from_config(cfg) if physics is None else physics
    pert = _batched(pert, k)
    if engine == "native":
        rec = _native(cfg, genomes, pert, phys, record=False)
    else:
        rec = _mjx_final(cfg, np.ascontiguousarray(genomes), pert, phys)
    q, v = rec["final_qpos"], rec["final_qvel"]
    bad = _unstable(q, v, rec["peak_speed_sq"])
    if cfg.task == "turn":
        return np.where(bad, 0.0, pert.steer * rec["turn"]), bad
    x0, y0 = np.float32(body.start_pose(cfg.task, cfg.leg_scale)[0][:2])
    if cfg.task == "steer":
        along = rollout.along_bearing(cfg.bearing, q[:, 0] - x0, q[:, 1] - y0,
                                      np.asarray(pert.steer))
        if cfg.facing:
            along = along * rec["facing"] / cfg.steps
        return np.where(bad, 0.0, along), bad
    return np.where(bad, 0.0, q[:, 0] - x0), bad


def check_engine(engine: str) -> None:
    """ValueError unless `engine` is one of `ENGINES`."""
    if engine not in ENGINES:
        raise ValueError(f"engine={engine!r} is invalid: one of {ENGINES}")


def _check_genome(cfg, genome) -> np.ndarray:
    g = np.asarray(genome, np.float32)
    if g.shape != (cfg.genome_size,):
        raise ValueError(f"genome must have shape ({cfg.genome_size},) for this config; got {g.shape}")
    return g


def _check_genomes(cfg, genomes, k: int | None = None) -> np.ndarray:
    """(K, G) genomes, one a trial (K = `k` when given), of a config whose legs are fixed."""
    if cfg.leg_choices is not None:
        raise ValueError("one genome a trial needs the legs fixed: resolve each genome with "
                         "morphology.fixed, and group the trials by its config")
    g = np.asarray(genomes, np.float32)
    if g.ndim != 2 or g.shape[1] != cfg.genome_size or (k is not None and g.shape[0] != k):
        raise ValueError(f"genomes must have shape ({'K' if k is None else k}, "
                         f"{cfg.genome_size}), one a trial; got {g.shape}")
    return g


def lockstep_slices(items, size: int) -> list[tuple]:
    """[(config, [(key, genome), ...])]: `(key, cfg, genome)` items grouped by their config
    with the legs resolved (`morphology.fixed`) and the seed set aside, so that the C engine can
    step each group's trials side by side, in slices of at most `size`."""
    groups: dict = {}
    for key, cfg, genome in items:
        c, g = morphology.fixed(cfg, genome)
        groups.setdefault(dataclasses.replace(c, seed=0), []).append((key, g))
    return [(c, members[s:s + size]) for c, members in groups.items()
            for s in range(0, len(members), size)]


# ---- policy, shared by both engines -----------------------------------------------------------
def _policy_record(cfg, genome, i, qpos, qvel, grav, friction, strength, steer, state):
    """rollout's policy step (`policy.control`), also returning what it computed on the way, and
    the next CTRNN state (the neural rhythm; None otherwise)."""
    c = policy.decode(cfg, genome)
    osc = policy.rhythm(cfg, c, i * TIMESTEP, state)
    steer = steer if cfg.steered else 0.0
    s = policy.sense(cfg, qpos, qvel, grav, osc, friction, strength, steer)
    x = policy.network_inputs(cfg, s)
    u, out, state = policy.act(cfg, c, x, state)
    return u, osc, x, out, state


def _native_policy_fn(cfg):
    """Jitted policy for K robots at once: (K, G) genomes, step i, (K, 15), (K, 14) states;
    one per compiled-program config (`evolution._program_config`: not per seed, friction, ...)."""
    from mjx_quad import evolution
    return _native_policy_for(evolution._program_config(cfg))


@functools.lru_cache(maxsize=16)
def _native_policy_for(cfg):
    fn = functools.partial(_policy_record, cfg)
    return xla.jit(jax.vmap(fn, in_axes=(0, None, 0, 0, None, None, None, 0, 0)))


@dataclasses.dataclass(frozen=True)
class _Legs:
    """Geom ids and sizes of the feet (spheres) and shins (capsules along their local z)."""

    feet: np.ndarray
    foot_radius: np.ndarray
    shins: np.ndarray
    shin_radius: np.ndarray
    shin_half: np.ndarray


def _legs(m: mujoco.MjModel) -> _Legs:
    gid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)
    feet = np.array([gid(f) for f in body.FEET])
    shins = np.array([gid(f"{leg}_shin") for leg in body.LEGS])
    return _Legs(feet=feet, foot_radius=m.geom_size[feet, 0], shins=shins,
                 shin_radius=m.geom_size[shins, 0], shin_half=m.geom_size[shins, 1])


def _touching(legs: _Legs, geom_xpos, geom_axis, xp=np, ground=None):
    """(4,) foot and (4,) shin contacts from geom positions and the z axes of their frames
    (ngeom, 3): the sphere's / capsule's distance to the floor plane z = 0 is <= 0; with `ground`
    (rough heights), the distance of the sphere's centre (of either end of the capsule's axis)
    from the plane of the ground's triangle under it is at most the radius."""
    if ground is None:
        foot = geom_xpos[legs.feet, 2] - legs.foot_radius <= 0.0
        shin_low = geom_xpos[legs.shins, 2] - xp.abs(geom_axis[legs.shins, 2]) * legs.shin_half
        return foot, shin_low - legs.shin_radius <= 0.0
    dist = lambda p: terrain.ground_distance(ground, p[:, 0], p[:, 1], p[:, 2], xp)
    foot = dist(geom_xpos[legs.feet]) <= legs.foot_radius
    c, a = geom_xpos[legs.shins], geom_axis[legs.shins] * legs.shin_half[:, None]
    shin = xp.minimum(dist(c + a), dist(c - a)) <= legs.shin_radius
    return foot, shin


def _ground(seed, rough_height) -> np.ndarray:
    """(NROW, NCOL) heights (m) of one trial's rough ground, as the programs lay it."""
    return np.asarray(jax.device_get(terrain.heights(np.uint32(seed), np.float32(rough_height))))


def _native(cfg, genomes: np.ndarray, pert: rollout.Perturbation, phys: body.Physics,
            record: bool) -> dict[str, np.ndarray]:
    """K native trials stepped in lockstep; the policy of all K is one jitted call a step."""
    base = body.configure(body.load_for(cfg), cfg)
    models = [body.apply_physics_native(base, phys, float(s)) for s in pert.friction_scale]
    grounds = [None] * len(models)
    if cfg.terrain == "rough":
        grounds = [_ground(t, phys.rough_height) for t in pert.terrain]
        for m, h in zip(models, grounds):
            terrain.lay(m, h)
    carpet_geoms = body.pair_robot_geoms(base)
    # each trial's (floor, carpet) friction, both scaled by its friction scale
    mus = [(float(m.pair_friction[0, 0]), float(phys.carpet_friction) * float(s))
           for m, s in zip(models, pert.friction_scale)]
    legs = _legs(base)
    qpos0, qvel0 = body.start_pose(cfg.task, cfg.leg_scale)
    # the start state as rollout builds it, in float32, then widened for the C engine
    datas = []
    for j, m in enumerate(models):
        d = mujoco.MjData(m)
        d.qpos[:] = np.asarray(qpos0, np.float32) + np.r_[np.zeros(7, np.float32), pert.qpos[j]]
        d.qvel[:] = np.asarray(qvel0, np.float32) + np.r_[np.zeros(6, np.float32), pert.qvel[j]]
        datas.append(d)
    step = _native_policy_fn(cfg)
    grav = body.gravity(jnp.float32(phys.pitch))
    fric, strength = jnp.float32(phys.friction), jnp.float32(phys.strength)
    g = jnp.asarray(genomes)
    names = ("qpos", "qvel", "osc", "inputs", "outputs", "contacts", "shin_contacts")
    rec = {n: [] for n in names} if record else None
    peak = np.zeros(len(datas))
    steer = jnp.asarray(pert.steer, jnp.float32)
    turning = cfg.task == "turn"   # only a turn trial's heading is followed, step by step
    faced = cfg.task == "steer" and cfg.facing   # and a facing steer trial's facing
    commands = np.asarray(pert.steer)
    yaw = rollout.heading(np.stack([d.qpos[3:7] for d in datas]), np) if turning else None
    turn, face = np.zeros(len(datas)), np.zeros(len(datas))
    y0 = policy.initial_state(cfg)
    y = None if y0 is None else jnp.broadcast_to(y0, (len(datas), *y0.shape))
    for i in range(cfg.steps):
        qpos = np.stack([d.qpos for d in datas])
        qvel = np.stack([d.qvel for d in datas])
        peak = np.maximum(peak, rollout.torso_speed_sq(qvel))
        u, osc, x, out, y = step(g, np.int32(i), qpos.astype(np.float32), qvel.astype(np.float32),
                                 grav, fric, strength, steer, y)
        u, osc, x, out = jax.device_get((u, osc, x, out))
        for j, (m, d) in enumerate(zip(models, datas)):
            d.ctrl[:] = u[j]
            if cfg.carpet_at is not None:
                body.on_carpet_native(m, d, carpet_geoms, cfg.carpet_at, *mus[j])
            mujoco.mj_step(m, d)
        if turning or faced:
            new = rollout.heading(np.stack([d.qpos[3:7] for d in datas]), np)
            if turning:
                turn, yaw = turn + rollout.heading_step(yaw, new, np), new
            else:
                face = face + rollout.facing(new, commands, cfg.bearing, np)
        if record:
            # geom_xpos after mj_step are the kinematics of the state before it
            touch = [_touching(legs, d.geom_xpos, d.geom_xmat[:, 2::3], np, h)
                     for d, h in zip(datas, grounds)]
            for n, v in (("qpos", qpos), ("qvel", qvel), ("osc", osc), ("inputs", x),
                         ("outputs", out), ("contacts", np.stack([f for f, _ in touch])),
                         ("shin_contacts", np.stack([h for _, h in touch]))):
                rec[n].append(v)
    final_qvel = np.stack([d.qvel.copy() for d in datas])
    final = {"final_qpos": np.stack([d.qpos.copy() for d in datas]), "final_qvel": final_qvel,
             "peak_speed_sq": np.maximum(peak, rollout.torso_speed_sq(final_qvel)), "turn": turn,
             "facing": face}
    if not record:
        return final
    return {**{n: np.stack(v, axis=1) for n, v in rec.items()}, **final}


# ---- MJX ---------------------------------------------------------------------------------------
MJX_BATCH = 16   # MJX re-trials run in batches of this size (padded), so one compilation serves all


def _mjx_trial(cfg, mx, phys, legs, record, d0, genome, pert_qpos, pert_qvel, friction_scale,
               terrain_seed, steer, per_robot=None):
    """`rollout._trial`'s trial (one robot; vmapped) with the friction scale always applied,
    returning the per-step record when `record`. Checked against rollout in tests/test_replay.py."""
    m, d = rollout.trial_start(cfg, mx, phys, d0, pert_qpos, pert_qvel, friction_scale,
                               terrain_seed)
    ground = (terrain.heights(terrain_seed, phys.rough_height) if cfg.terrain == "rough"
              else None)
    grav = body.gravity(phys.pitch)

    def step(carry, i):
        d, peak, yaw, turn, face, y = carry
        u, osc, x, out, y = _policy_record(cfg, genome, i, d.qpos, d.qvel, grav, phys.friction,
                                           phys.strength, steer, y)
        d2 = rollout.physics_step(cfg, m, d, u, rollout.carpet_mu(phys, friction_scale))
        if cfg.task == "turn":   # only a turn trial's heading is followed
            new = rollout.heading(d2.qpos[3:7])
            yaw, turn = new, turn + rollout.heading_step(yaw, new)
        elif cfg.task == "steer" and cfg.facing:   # and a facing steer trial's facing
            face = face + rollout.facing(rollout.heading(d2.qpos[3:7]), steer, cfg.bearing)
        carry = (d2, jnp.maximum(peak, rollout.torso_speed_sq(d2.qvel)), yaw, turn, face, y)
        if not record:
            return carry, None
        # d2's kinematics are those of the state d
        foot, shin = _touching(legs, d2.geom_xpos, d2.geom_xmat[:, :, 2], jnp, ground)
        return carry, {"qpos": d.qpos, "qvel": d.qvel, "osc": osc, "inputs": x, "outputs": out,
                       "contacts": foot, "shin_contacts": shin}

    start = rollout.batched_as((d, rollout.torso_speed_sq(d.qvel), rollout.heading(d.qpos[3:7]),
                                jnp.float32(0), jnp.float32(0), policy.initial_state(cfg)),
                               per_robot)
    (d, peak, _, turn, face, _), rec = jax.lax.scan(step, start, jnp.arange(cfg.steps))
    return {**(rec or {}), "final_qpos": d.qpos, "final_qvel": d.qvel, "peak_speed_sq": peak,
            "turn": turn, "facing": face}


def _mjx_fn(cfg, record: bool):
    """Jitted MJX trials of `cfg`, recorded or not: one per compiled-program config, as evolve's."""
    from mjx_quad import evolution
    return _mjx_fn_for(evolution._program_config(cfg), record)


@functools.lru_cache(maxsize=16)
def _mjx_fn_for(cfg, record: bool):
    from mjx_quad import evolution   # its compiled-model cache, shared with evolve()
    mx = evolution._default_model(cfg)
    legs = _legs(body.load_for(cfg))
    legs = _Legs(feet=legs.feet, shins=legs.shins,
                 **{f: legs.__dict__[f].astype(np.float32)
                    for f in ("foot_radius", "shin_radius", "shin_half")})

    @xla.jit
    def run(phys, genomes, pert):
        c = rollout.resolved(cfg, mx, genomes.shape[0])
        d0 = rollout.initial_data(c, mx, genomes.shape[0])
        trial = functools.partial(_mjx_trial, c, mx, phys, legs, record, d0)
        return jax.vmap(trial)(genomes, pert.qpos, pert.qvel, pert.friction_scale, pert.terrain,
                               pert.steer, rollout.robot_flags(c, genomes))

    return run


def _mjx_final(cfg, genomes: np.ndarray, pert: rollout.Perturbation, phys) -> dict[str, np.ndarray]:
    """Final states of K MJX trials, run in padded batches of MJX_BATCH."""
    k, run, outs = genomes.shape[0], _mjx_fn(cfg, False), []
    for a in range(0, k, MJX_BATCH):
        idx = np.minimum(np.arange(a, a + MJX_BATCH), k - 1)   # pad by repeating the last
        p = jax.tree.map(lambda x: np.asarray(x)[idx], pert)
        outs.append(jax.device_get(run(phys, jnp.asarray(genomes[idx]), p)))
    return {f: np.concatenate([o[f] for o in outs])[:k]
            for f in ("final_qpos", "final_qvel", "peak_speed_sq", "turn", "facing")}
