"""The controller: square-wave oscillator and per-leg sigmoid networks decoded from a flat genome
(paper: "Neural Network Architecture", "Evolution of Walking").

Genome layout (float32, length `cfg.genome_size`):
  [net_0 W_in (n_in x hidden), net_0 W_out (hidden x n_out), net_1 ..., period, lr_offset, fr_offset]
then, with co-evolved legs (`cfg.leg_choices`), one more gene: the legs' choice (`morphology`).
The bias is an input node (no per-node biases), so the paper's weight counts come out exactly.
Nodes are tanh, a symmetric sigmoid, so outputs can be negative; an output of +-1 asks for
+-max_joint_speed. Phase offsets are fractions of the period.

Neural rhythm (`cfg.rhythm == "neural"`, the paper's future work: "true neural CPGs ... without
the need for externally imposed oscillator signals"): no square wave. Each leg's hidden layer is a
continuous-time recurrent network (CTRNN) with state y (hidden,), integrated by Euler at the time
step dt:
  y <- y + dt / tau * (-y + x W_in + tanh(y) W_rec + w_lr tanh(y_lr) + w_fr tanh(y_fr))
where y_lr is the state of the leg across (FL <-> FR, RL <-> RR) and y_fr of the leg fore or aft
on the same side; the outputs are tanh(tanh(y) W_out) of the new state. Each network's block then
ends with W_rec (hidden x hidden), and the three trailing genes are tau (s), w_lr and w_fr. With
tau = dt and no recurrent or coupling weights the network is the feedforward one. Every hidden
state of the left legs starts at +0.5 and of the right legs at -0.25: identical networks on a
left/right symmetric body started alike would stay in step forever, and started at opposite states
(an odd network: no bias) in opposition; from neither, the coupling chooses the gait.

Phenotype (symmetry modes):
  two_networks    front net drives FL and FR, rear net RL and RR, each leg with its own inputs
  single          one net sees the whole robot and drives all eight joints
  shared_outputs  one net with (hip, knee) outputs for the front pair and for the rear pair,
                  each fed to both legs of the pair (the paper's first working standing design)
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mjx_quad import body, morphology
from mjx_quad.config import TIMESTEP
from mjx_quad.inputs import INPUTS
from mjx_quad.pytree import pytree_dataclass

LEG_NET = np.array([0, 0, 1, 1])   # genotype network of each leg (FL, FR, RL, RR)
SIDE = np.array([1.0, -1.0, 1.0, -1.0], np.float32)   # +1 on the left (+y) legs


@pytree_dataclass
class Controller:
    """A decoded genome."""

    w_in: jax.Array     # (nets, n_in, hidden)
    w_out: jax.Array    # (nets, hidden, n_out)
    period: jax.Array   # () seconds; neural rhythm: tau, the time constant (s)
    lr_offset: jax.Array  # () fraction of a period; neural rhythm: w_lr, the left/right coupling
    fr_offset: jax.Array  # () fraction of a period; neural rhythm: w_fr, the front/rear coupling
    w_rec: jax.Array | None = None   # (nets, hidden, hidden) neural rhythm only
    limb: jax.Array | None = None    # () co-evolved legs only: the chosen legs' limb length (m)


LR_PARTNER = np.array([1, 0, 3, 2])   # the leg across from FL, FR, RL, RR
FR_PARTNER = np.array([2, 3, 0, 1])   # the leg fore or aft on the same side
NEURAL_START = np.array([0.5, -0.25, 0.5, -0.25], np.float32)   # FL, FR, RL, RR at t = 0


def weight_slices(cfg) -> list[tuple[slice, slice, slice]]:
    """Per network: slices of W_in, W_out and W_rec (empty unless the rhythm is neural) in the
    flat genome."""
    n_in, h, n_out = cfg.num_inputs, cfg.hidden_size, cfg.num_outputs
    n_rec = h * h if cfg.rhythm == "neural" else 0
    out, start = [], 0
    for _ in range(cfg.num_networks):
        a = slice(start, start + n_in * h)
        b = slice(a.stop, a.stop + h * n_out)
        r = slice(b.stop, b.stop + n_rec)
        out.append((a, b, r))
        start = r.stop
    return out


def output_weight_mask(cfg) -> np.ndarray:
    """(genome_size,) bool: genes that are weights onto the output layer."""
    mask = np.zeros(cfg.genome_size, bool)
    for _, b, _ in weight_slices(cfg):
        mask[b] = True
    return mask


def decode(cfg, genome: jax.Array) -> Controller:
    n_in, h, n_out = cfg.num_inputs, cfg.hidden_size, cfg.num_outputs
    sl = weight_slices(cfg)
    w_in = jnp.stack([genome[a].reshape(n_in, h) for a, _, _ in sl])
    w_out = jnp.stack([genome[b].reshape(h, n_out) for _, b, _ in sl])
    w_rec = (jnp.stack([genome[r].reshape(h, h) for _, _, r in sl]) if cfg.rhythm == "neural"
             else None)
    g = cfg.num_weights
    limb = (None if cfg.leg_choices is None   # else each genome's own legs (`morphology`)
            else morphology.limb_length(cfg, morphology.level(cfg, jnp.asarray(genome))))
    return Controller(w_in=w_in, w_out=w_out, period=genome[g], lr_offset=genome[g + 1],
                      fr_offset=genome[g + 2], w_rec=w_rec, limb=limb)


def initial_state(cfg) -> jax.Array | None:
    """(4, hidden) CTRNN states at t = 0 (neural rhythm), None for the square wave (no state)."""
    if cfg.rhythm != "neural":
        return None
    return jnp.asarray(np.repeat(NEURAL_START[:, None], cfg.hidden_size, axis=1))


def leg_offsets(c: Controller) -> jax.Array:
    """(4,) phase offsets: FL bare, FR lr, RL fr, RR lr + fr."""
    z = jnp.zeros_like(c.lr_offset)
    return jnp.stack([z, c.lr_offset, c.fr_offset, c.lr_offset + c.fr_offset])


def oscillator(t: jax.Array, c: Controller) -> jax.Array:
    """(4,) square waves of equal halves: +1 for the first half of each period, then -1."""
    phase = jnp.mod(t / c.period + leg_offsets(c), 1.0)
    return jnp.where(phase < 0.5, 1.0, -1.0)


@pytree_dataclass
class Senses:
    """What the networks can read at one instant."""

    joint_pos: jax.Array   # (8,) hip/knee angles, legs FL, FR, RL, RR
    joint_vel: jax.Array   # (8,) their velocities (rad/s)
    up: jax.Array          # (3,) "up" (against gravity) in the torso frame
    height: jax.Array      # () torso height above the floor
    osc: jax.Array         # (4,) oscillator signal of each leg
    friction: jax.Array    # ()
    strength: jax.Array    # ()
    steer: jax.Array       # () the left/right command, +1 left, -1 right, 0 none
    limb: jax.Array | None = None   # () the limb length, where it is each robot's own


def sense(cfg, qpos: jax.Array, qvel: jax.Array, grav: jax.Array, osc: jax.Array,
          friction: jax.Array, strength: jax.Array, steer=0.0, limb=None) -> Senses:
    up_world = -grav / jnp.linalg.norm(grav)
    up = _rotate_inverse(qpos[3:7], up_world)
    return Senses(joint_pos=qpos[7:15], joint_vel=qvel[6:14], up=up, height=qpos[2], osc=osc,
                  friction=friction, strength=strength, steer=jnp.asarray(steer, jnp.float32),
                  limb=limb)


def _rotate_inverse(quat: jax.Array, v: jax.Array) -> jax.Array:
    """Rotate world vector v into the frame of unit quaternion (w, x, y, z)."""
    w, xyz = quat[0], -quat[1:]
    t = 2.0 * jnp.cross(xyz, v)
    return v + w * t + jnp.cross(xyz, t)


def _features(cfg, s: Senses) -> tuple[dict, dict]:
    """Body inputs (name -> (width,)) and leg inputs (name -> (4, width))."""
    vs = 1.0 / cfg.max_joint_speed
    body_f = {
        "bias": jnp.ones(1),
        "pitch_tilt": s.up[0:1],          # > 0 nose up (relative to gravity)
        "roll_tilt": s.up[1:2],           # > 0 left side up
        "height": s.height[None],
        "joint_pos": s.joint_pos,
        "joint_vel": s.joint_vel * vs,
        "limb_length": (jnp.full(1, body.limb_length(cfg.leg_scale)) if s.limb is None
                        else s.limb[None]),
        "friction": s.friction[None],
        "strength": s.strength[None],
    }
    leg_f = {
        "oscillator": s.osc[:, None],
        "hip_pos": s.joint_pos[0::2, None],
        "knee_pos": s.joint_pos[1::2, None],
        "hip_vel": s.joint_vel[0::2, None] * vs,
        "knee_vel": s.joint_vel[1::2, None] * vs,
        "steer": (s.steer * SIDE)[:, None],
    }
    return body_f, leg_f


def network_inputs(cfg, s: Senses) -> jax.Array:
    """(4, n_in) per-leg input vectors (two_networks) or (1, n_in) for one whole-body network,
    in the order of `cfg.input_names`."""
    body_f, leg_f = _features(cfg, s)
    if cfg.symmetry == "two_networks":
        cols = [jnp.broadcast_to(body_f[n], (4, INPUTS[n][1])) if INPUTS[n][0] == "body"
                else leg_f[n] for n in cfg.input_names]
        return jnp.concatenate(cols, axis=1)
    cols = [body_f[n] if INPUTS[n][0] == "body" else leg_f[n].reshape(-1)
            for n in cfg.input_names]
    return jnp.concatenate(cols)[None]


def _layer(x: jax.Array, w: jax.Array) -> jax.Array:
    """tanh(x @ w) over the trailing axes, as products and a sum rather than a matrix product: a
    step's few tiny layers then fuse into elementwise kernels instead of launching GEMMs."""
    return jnp.tanh(jnp.sum(x[..., :, None] * w, axis=-2))


def act(cfg, c: Controller, x: jax.Array, state=None):
    """Target joint velocities (8,), the raw network outputs and the next CTRNN state, from
    inputs `x` and `state` ((4, hidden) with the neural rhythm; None, passed on, otherwise)."""
    if cfg.rhythm == "neural":
        return _act_neural(cfg, c, x, state)
    if cfg.symmetry == "two_networks":
        # legs in LEG_NET order: FL, FR on net 0, RL, RR on net 1, as (net, leg of the pair)
        xs = x.reshape(2, 2, -1)
        out = _layer(_layer(xs, c.w_in[:, None]), c.w_out[:, None]).reshape(4, -1)   # (4, 2)
        targets = out.reshape(8)
    else:
        out = _layer(_layer(x[0], c.w_in[0]), c.w_out[0])                  # (8,) or (4,)
        targets = out if cfg.symmetry == "single" else out[jnp.array([0, 1, 0, 1, 2, 3, 2, 3])]
    return targets * cfg.max_joint_speed, out, state


def _act_neural(cfg, c: Controller, x: jax.Array, y: jax.Array):
    """`act` for the neural rhythm (module docstring): x (4, n_in), y (4, hidden)."""
    net = jnp.asarray(LEG_NET)
    a = jnp.tanh(y)
    drive = (jnp.sum(x[:, :, None] * c.w_in[net], axis=1)
             + jnp.sum(a[:, :, None] * c.w_rec[net], axis=1)
             + c.lr_offset * a[LR_PARTNER] + c.fr_offset * a[FR_PARTNER])
    y = y + (TIMESTEP / c.period) * (drive - y)
    out = _layer(jnp.tanh(y), c.w_out[net])                                  # (4, 2)
    return out.reshape(8) * cfg.max_joint_speed, out, y


def rhythm(cfg, c: Controller, t, state=None) -> jax.Array:
    """(4,) each leg's rhythm at time t: the square wave, or (neural) tanh of the first hidden
    unit's state, which is what a trace of the CPG shows."""
    return oscillator(t, c) if cfg.rhythm != "neural" else jnp.tanh(state[:, 0])


def control(cfg, c: Controller, t, qpos, qvel, grav, friction, strength, steer=0.0, state=None):
    """One policy step: (8,) target joint velocities at time t under turn command `steer`, and
    the next CTRNN `state` (None without the neural rhythm)."""
    s = sense(cfg, qpos, qvel, grav, rhythm(cfg, c, t, state), friction, strength, steer, c.limb)
    u, _, state = act(cfg, c, network_inputs(cfg, s), state)
    return u, state
