"""The quadruped body: asset loading with name checks, start poses, and the physical parameters
the paper varies (paper: "The Body Plan", "Varying Floor Friction/Pitch/Muscle Strength").

Friction, pitch and joint strength are applied to an `mjx.Model` as array values, never by
re-reading XML, so one compiled program can `vmap` over them:
  friction  -> `pair_friction` of the explicit floor contact pairs (sliding, both directions)
  pitch     -> gravity tilted about y by atan(pitch): an infinite plane tilted by the slope is the
               same physics as a flat plane under tilted gravity, and x stays the along-slope axis
  strength  -> `actuator_forcerange` of the velocity servos (+-strength N m)
  rough     -> the floor's pairs on a height field (`terrain`), its heights set per trial
  carpet    -> each step, `pair_friction` of the pairs whose robot geom is at x >= carpet_at
               (`Config.carpet_at`) set to the carpet's friction: a change of terrain along the
               way, as the paper's "future work" asks ("floor and carpet")
"""

from __future__ import annotations

import os
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mjx_quad import terrain as terrain_lib
from mjx_quad.errors import AssetError
from mjx_quad.pytree import pytree_dataclass

ASSET = Path(__file__).resolve().parent.parent / "assets" / "quadruped.xml"
LEGS = ("fl", "fr", "rl", "rr")                      # front-left, front-right, rear-left, rear-right
JOINTS = tuple(f"{leg}_{j}" for leg in LEGS for j in ("hip", "knee"))   # qpos order after root
ACTUATORS = JOINTS
FEET = tuple(f"{leg}_foot" for leg in LEGS)
HEAD = "head"                                        # the head geom (`load_mj_model(head_mass=)`)
CONTACT_GEOMS = ("torso", HEAD) + FEET + tuple(f"{leg}_shin" for leg in LEGS)
ROOT_BODY = "torso"
ROOT_JOINT = "root"
FLOOR = "floor"
SENSORS = ("torso_quat",)
GRAVITY = 9.81
LIMB_LENGTH = 0.18            # thigh + shin (m), the "limb length" input
STAND_HEIGHT = 0.218          # torso centre height, legs straight down, feet on the floor
FOLDED_HEIGHT = 0.045         # torso centre height, legs folded flat alongside the body
FOLD_HIP = 1.55               # rad: the folded pose's hips (front legs forward, rear back)
LEG_SEGMENTS = ("thigh", "shin")   # the geoms `leg_scale` lengthens (and the shin body's offset)


def load_mj_model(path: str | os.PathLike | None = None, terrain: str = "flat",
                  head_mass: float | None = None, leg_scale: float | None = None
                  ) -> mujoco.MjModel:
    """Load the MJCF body and check that every joint, actuator, geom, pair and sensor exists.
    With `terrain="rough"`, the floor's contact pairs are moved onto rough ground (`terrain`).
    With `head_mass`, the head geom weighs that (kg); with `leg_scale`, every thigh and shin is
    that many times as long (`scale_legs`). MuJoCo's compiler then derives the masses, centres of
    mass and inertias, and every constant that depends on them, as for the asset."""
    path = Path(path) if path is not None else ASSET
    if not path.is_file():
        raise AssetError(f"MJCF file not found: {path}")
    if terrain not in ("flat", "rough"):
        raise AssetError(f"terrain={terrain!r}: 'flat' or 'rough'")
    try:
        if terrain == "flat" and head_mass is None and leg_scale is None:
            m = mujoco.MjModel.from_xml_path(str(path))
        else:
            spec = mujoco.MjSpec.from_file(str(path))
            if head_mass is not None:
                head = spec.geom(HEAD)
                if head is None:
                    raise AssetError(f"MJCF {path} has no geom '{HEAD}' to give head_mass")
                head.mass = float(head_mass)
            if leg_scale is not None:
                scale_legs(spec, float(leg_scale), path)
            if terrain == "rough":
                terrain_lib.add_to(spec, FLOOR)
            m = spec.compile()
    except AssetError:
        raise
    except Exception as e:  # mujoco raises ValueError with the parser's message
        raise AssetError(f"cannot load MJCF {path}: {e}") from None
    missing = []
    for kind, names in ((mujoco.mjtObj.mjOBJ_JOINT, JOINTS + (ROOT_JOINT,)),
                        (mujoco.mjtObj.mjOBJ_ACTUATOR, ACTUATORS),
                        (mujoco.mjtObj.mjOBJ_GEOM, CONTACT_GEOMS + (FLOOR,)),
                        (mujoco.mjtObj.mjOBJ_BODY, (ROOT_BODY,)),
                        (mujoco.mjtObj.mjOBJ_SENSOR, SENSORS)):
        for name in names:
            if mujoco.mj_name2id(m, kind, name) < 0:
                missing.append(f"{kind.name.removeprefix('mjOBJ_').lower()} '{name}'")
    if missing:
        raise AssetError(f"MJCF {path} lacks {', '.join(missing)}")
    for i, name in enumerate(JOINTS):
        if m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)] != 7 + i:
            raise AssetError(f"MJCF {path}: joint '{name}' must be hinge number {i} after the root")
        if m.actuator_trnid[i, 0] != mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name):
            raise AssetError(f"MJCF {path}: actuator {i} must drive joint '{name}'")
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM,
                              terrain_lib.NAME if terrain == "rough" else FLOOR)
    paired = {int(g) for g1, g2 in zip(m.pair_geom1, m.pair_geom2) for g in (g1, g2) if g != floor}
    for name in CONTACT_GEOMS:
        if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name) not in paired:
            raise AssetError(f"MJCF {path}: geom '{name}' needs a <pair> with '{FLOOR}'")
    return m


def scale_legs(spec: mujoco.MjSpec, k: float, path) -> None:
    """Every leg `k` times as long, in place: the thigh and shin capsules' ends, the knee's offset
    from the hip and the foot's from the knee. Radii stay, so each segment's mass (a capsule of
    the same material) scales by `k`; the feet keep theirs."""
    for leg in LEGS:
        shin, foot = spec.body(f"{leg}_shin"), spec.geom(f"{leg}_foot")
        segs = [spec.geom(f"{leg}_{s}") for s in LEG_SEGMENTS]
        if shin is None or foot is None or any(g is None for g in segs):
            raise AssetError(f"MJCF {path} lacks leg '{leg}'s shin body, thigh, shin or foot "
                             "geom to give leg_scale")
        shin.pos = np.asarray(shin.pos) * k
        foot.pos = np.asarray(foot.pos) * k
        for g in segs:
            g.fromto = np.asarray(g.fromto) * k
            g.mass = g.mass * k


def limb_length(leg_scale: float | None = None) -> float:
    """Thigh plus shin (m): the "limb length" input."""
    return LIMB_LENGTH * (1.0 if leg_scale is None else leg_scale)


def stand_height(leg_scale: float | None = None) -> float:
    """The torso centre's height with the legs straight down and the feet on the floor (m): the
    hips' offset below it and the feet's radius stay, the limbs scale."""
    if leg_scale is None:
        return STAND_HEIGHT        # the asset's exactly (a rounding here would move every trial)
    return STAND_HEIGHT + (leg_scale - 1.0) * LIMB_LENGTH


def folded_height(leg_scale: float | None = None) -> float:
    """The torso centre's height in the folded pose (m): the legs lie FOLD_HIP from straight
    down, their feet a little below the hips, so longer legs lift the torso by as much, and the
    feet keep the asset's clearance of the floor."""
    if leg_scale is None:
        return FOLDED_HEIGHT
    return FOLDED_HEIGHT + (leg_scale - 1.0) * LIMB_LENGTH * float(np.cos(FOLD_HIP))


def load_for(cfg) -> mujoco.MjModel:
    """`load_mj_model` of the package's asset for a config (its terrain, head and legs; with
    co-evolved legs the first choice's, which `morphology.body_of` turns into any other's)."""
    legs = cfg.leg_scale if cfg.leg_choices is None else float(cfg.leg_choices[0])
    return load_mj_model(terrain=cfg.terrain, head_mass=cfg.head_mass, leg_scale=legs)


def has_rough_ground(m) -> bool:
    """Whether a model (MjModel or MJX) was loaded with `terrain="rough"`."""
    return int(m.nhfield) > 0


def configure(m: mujoco.MjModel, cfg) -> mujoco.MjModel:
    """A copy of the model with a config's solver settings (static in MJX) and its actuators'
    target range at +-`max_joint_speed` (the asset's range would clip faster targets). Refuses a
    model whose time step is not the one trials and the oscillator are counted in."""
    from mjx_quad.config import TIMESTEP
    if abs(m.opt.timestep - TIMESTEP) > 1e-12:
        raise AssetError(f"the model's time step is {m.opt.timestep:g} s; trials, the oscillator "
                         f"and the policy are counted in steps of {TIMESTEP:g} s")
    if has_rough_ground(m) != (cfg.terrain == "rough"):
        raise AssetError(f"Config.terrain={cfg.terrain!r} needs a model loaded with "
                         f"body.load_mj_model(terrain={cfg.terrain!r})")
    m = _copy(m)
    m.opt.iterations = cfg.solver_iterations
    m.opt.ls_iterations = cfg.ls_iterations
    m.actuator_ctrllimited[:] = 1
    m.actuator_ctrlrange[:] = (-cfg.max_joint_speed, cfg.max_joint_speed)
    return m


def _copy(m: mujoco.MjModel) -> mujoco.MjModel:
    import copy
    return copy.copy(m)


@pytree_dataclass
class Physics:
    """Array-valued physical parameters; a sweep may give each field a leading run axis."""

    friction: jax.Array   # () floor friction coefficient
    pitch: jax.Array      # () floor slope along x (rise/run), >0 up hill
    strength: jax.Array   # () joint strength (N m)
    carpet_friction: jax.Array   # () of the carpet that Config.carpet_at lays, if any
    rough_height: jax.Array      # () m, the bumps of Config.terrain="rough", if it is


def physics_from_config(cfg) -> Physics:
    return Physics(friction=jnp.float32(cfg.friction), pitch=jnp.float32(cfg.pitch),
                   strength=jnp.float32(cfg.joint_strength),
                   carpet_friction=jnp.float32(cfg.carpet_friction),
                   rough_height=jnp.float32(cfg.rough_height))


def gravity(pitch: jax.Array) -> jax.Array:
    """Gravity in the floor frame for a floor of slope `pitch` along x (up hill for pitch > 0)."""
    theta = jnp.arctan(pitch)
    return GRAVITY * jnp.stack([-jnp.sin(theta), jnp.zeros_like(theta), -jnp.cos(theta)])


def apply_physics(mx, phys: Physics, friction_scale: jax.Array | float = 1.0):
    """The MJX model with friction, pitch and strength set as array values."""
    mu = phys.friction * friction_scale
    pf = mx.pair_friction.at[:, 0].set(mu).at[:, 1].set(mu)
    fr = jnp.broadcast_to(jnp.stack([-phys.strength, phys.strength]), mx.actuator_forcerange.shape)
    return mx.replace(pair_friction=pf, actuator_forcerange=fr.astype(mx.actuator_forcerange.dtype),
                      opt=mx.opt.replace(gravity=gravity(phys.pitch).astype(mx.opt.gravity.dtype)))


def pair_robot_geoms(m) -> np.ndarray:
    """(npair,) the robot geom of each floor contact pair (the one not on the world body), from
    an MjModel or an MJX model (whose integer fields are static numpy arrays)."""
    g1, g2 = np.asarray(m.pair_geom1), np.asarray(m.pair_geom2)
    return np.where(np.asarray(m.geom_bodyid)[g1] == 0, g2, g1)


def on_carpet(m, geom_xpos: jax.Array, carpet_at: float, carpet_mu: jax.Array):
    """The MJX model for one step with the carpet laid: the pairs whose robot geom is at
    x >= `carpet_at` slide with friction `carpet_mu`, the others keep the model's floor friction.
    `geom_xpos` is the Data's, so the kinematics of the state before the last step (at the first
    step, before any kinematics, every geom counts as at x = 0); the native replay does the same."""
    on = geom_xpos[pair_robot_geoms(m), 0] >= carpet_at
    mu = jnp.where(on, jnp.asarray(carpet_mu, m.pair_friction.dtype), m.pair_friction[:, 0])
    return m.replace(pair_friction=m.pair_friction.at[:, 0].set(mu).at[:, 1].set(mu))


def on_carpet_native(m: mujoco.MjModel, d: mujoco.MjData, geoms: np.ndarray, carpet_at: float,
                     floor_mu: float, carpet_mu: float) -> None:
    """`on_carpet` for the C engine: sets `m.pair_friction` in place before `mj_step(m, d)`;
    `geoms` is `pair_robot_geoms(m)`, found once (this runs every step)."""
    mu = np.where(d.geom_xpos[geoms, 0] >= carpet_at, carpet_mu, floor_mu)
    m.pair_friction[:, 0] = mu
    m.pair_friction[:, 1] = mu


def apply_physics_native(m: mujoco.MjModel, phys: Physics, friction_scale: float = 1.0) -> mujoco.MjModel:
    """The same parameters on a native MjModel copy (for replay in the C engine)."""
    m = _copy(m)
    mu = float(phys.friction) * friction_scale
    m.pair_friction[:, 0] = mu
    m.pair_friction[:, 1] = mu
    s = float(phys.strength)
    m.actuator_forcerange[:] = np.array([-s, s])
    m.opt.gravity[:] = np.asarray(gravity(jnp.float32(phys.pitch)))
    return m


def start_pose(task: str, leg_scale: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(qpos, qvel) at the start of a trial: legs straight down and standing (walk, turn), or legs
    folded flat alongside the body with the torso on the floor (stand); `leg_scale` as the
    body's (`load_mj_model`), so that the feet start on the floor."""
    qpos = np.zeros(15)
    qpos[3] = 1.0  # identity quaternion
    if task == "stand":
        qpos[2] = folded_height(leg_scale)
        # hips: front legs point forward, rear legs backward; knees straight
        qpos[7:15] = np.array([-1, 0, -1, 0, 1, 0, 1, 0]) * FOLD_HIP
    else:
        qpos[2] = stand_height(leg_scale)
    return qpos, np.zeros(14)


