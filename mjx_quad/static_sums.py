"""MJX-JAX's sums up the body tree as plain additions (`Config.static_sums`).

Walking the kinematic tree from the leaves to the root (subtree centres of mass, composite
inertias, the bias forces of `rne`), `mujoco.mjx._src.scan.body_tree` adds each group's values
into their parents with `jax.ops.segment_sum`, a scatter-add. Its indices are the model's, known
when tracing, but XLA does not use that: under deterministic GPU ops (`mjx_quad` turns them on)
it rewrites each scatter-add with repeated indices into about two kernels. Summed statically,
a fused step at batch 30 has 88 kernels instead of 136 and is 1.59x faster (H100): the rewritten
sums go, and the stages around them fuse (`benchmarks/RESULTS.md`, session 14).

Inside `static_sums()`, a `segment_sum` whose segment ids are a numpy array is instead the sum
of each segment's rows, added one after another in index order: the same sums (in a fixed order,
so as deterministic, and equal up to rounding), as elementwise additions that XLA fuses into the
neighbouring kernels. Anything else goes to JAX's `segment_sum`.

The same context makes MJX's `math.axis_angle_to_quat` (each hinge's rotation in `kinematics`,
and the free joint's in `euler`) a concatenation instead of `jp.insert`: XLA compiles that insert
as a scatter whose indices it cannot see are unique, which deterministic GPU ops rewrite as a
sort, a scan and a scatter. The quaternion is the same to the bit.

And it computes MJX's `smooth.transmission` from the model's indices when every actuator drives
a hinge or slide joint directly (this body's case): each length is the joint's position times
the gear, each moment row the gear at the joint's dof. MJX writes those rows with a scatter
whose indices are traced (a sort, a scan and a scatter again, every step, for numbers that are
the same every step). The lengths and moments are the same to the bit (float32, as the
package runs).

The modules patched are private to MJX: if they are not where this expects them, nothing is
patched and `INSTALLED` is False.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mjx_quad import tracing

_state = tracing.Settings(on=False, takes=False)


def static_sums(on: bool = True):
    """While tracing inside this context, MJX's tree scans sum with static additions."""
    return _state.set(on=bool(on))


def segment_sum(data, segment_ids, num_segments=None, *args, **kwargs):
    """`jax.ops.segment_sum`; with static ids (a numpy array) and `num_segments` inside
    `static_sums()`, each segment's rows added in index order."""
    if not (_state.on and isinstance(segment_ids, np.ndarray)
            and num_segments is not None and not args and not kwargs
            and segment_ids.ndim == 1 and len(segment_ids) == data.shape[0]):
        return jax.ops.segment_sum(data, segment_ids, num_segments, *args, **kwargs)
    if int(num_segments) == 0:
        return jnp.zeros((0,) + data.shape[1:], data.dtype)
    rows = []
    for s in range(int(num_segments)):
        members = np.nonzero(segment_ids == s)[0]
        if members.size == 0:
            rows.append(jnp.zeros(data.shape[1:], data.dtype))
            continue
        acc = data[int(members[0])]
        for k in members[1:]:
            acc = acc + data[int(k)]
        rows.append(acc)
    return jnp.stack(rows)


def axis_angle_to_quat(axis, angle):
    """MJX's `math.axis_angle_to_quat`, (cos(angle / 2), axis sin(angle / 2)); inside
    `static_sums()` built by concatenation, not `jp.insert` (a scatter)."""
    if _state.on and jnp.ndim(axis) == 1 and jnp.ndim(angle) == 0:
        s, c = jnp.sin(angle * 0.5), jnp.cos(angle * 0.5)
        return jnp.concatenate([jnp.reshape(c, (1,)), axis * s])
    return _mjx_axis_angle_to_quat(axis, angle)


_mjx_axis_angle_to_quat = None


def _joint_actuators(m):
    """(qpos addresses, dof addresses) of the actuators' joints when every actuator has a joint
    transmission on a hinge or slide joint; else None."""
    from mujoco.mjx._src.types import Impl, JointType, TrnType
    if m.impl != Impl.JAX or not m.nu or not isinstance(m.actuator_trnid, np.ndarray):
        return None
    jnt = m.actuator_trnid[:, 0]
    direct = np.isin(m.actuator_trntype, (TrnType.JOINT, TrnType.JOINTINPARENT))
    if not direct.all() or not np.isin(m.jnt_type[jnt], (JointType.HINGE, JointType.SLIDE)).all():
        return None
    return m.jnt_qposadr[jnt], m.jnt_dofadr[jnt]


def _rows(x, idx: np.ndarray):
    """Rows `idx` (static, wrapping as MJX's takes do) of `x`, shaped `idx.shape + x.shape[1:]`:
    a slice for each run of consecutive indices, concatenated; no gather."""
    if not x.shape[0]:
        return x
    at = np.asarray(idx).reshape(-1) % x.shape[0]
    cuts = np.flatnonzero(np.diff(at) != 1) + 1
    parts = [x[int(r[0]):int(r[-1]) + 1] for r in np.split(at, cuts) if r.size]
    cat = np.concatenate if isinstance(x, np.ndarray) else jnp.concatenate   # static stays
    out = cat(parts) if len(parts) > 1 else (parts[0] if parts else x[:0])
    return out.reshape(np.shape(idx) + x.shape[1:])


def transmission(m, d):
    """MJX's `smooth.transmission`; inside `static_sums()`, for actuators that all drive hinge or
    slide joints directly, the same lengths and moments from static indices, without a
    scatter."""
    joints = _joint_actuators(m) if _state.on else None
    if joints is None:
        return _mjx_transmission(m, d)
    qadr, dof = joints
    gear = m.actuator_gear[:, 0]
    onehot = np.zeros((m.nu, m.nv), bool)
    onehot[np.arange(m.nu), dof] = True
    moment = jnp.where(onehot, gear[:, None], jnp.zeros((), d.qpos.dtype))
    return d.tree_replace({"actuator_length": _rows(d.qpos, qadr) * gear,
                           "_impl.actuator_moment": moment})


_mjx_transmission = None


def static_takes(on: bool = True):
    """Experimental, off everywhere (for an A/B on a GPU: `benchmarks/profile_step.py`'s `takes`
    variant): inside this context and `static_sums()`, MJX's scans take each group's rows with
    static slices and one concatenation, not a gather of constant indices (on a GPU its own
    kernel in each stage). The same rows; XLA may fuse around them differently, so a value can
    change by rounding (CPU: `subtree_com` by 2e-9, a step's positions, velocities and
    accelerations the same to the bit)."""
    return _state.set(takes=bool(on))


def take(obj, idx: np.ndarray):
    """MJX's `scan._take` (rows `idx` of each leaf, indices wrapping); with `static_takes` on,
    slices of consecutive runs of `idx`, concatenated."""
    if not (_state.on and _state.takes) or isinstance(obj, np.ndarray):
        return _mjx_take(obj, idx)
    return jax.tree_util.tree_map(lambda x: _rows(x, idx), obj)


_mjx_take = None


class _Ops:
    """`jax.ops`, with `segment_sum` above."""

    segment_sum = staticmethod(segment_sum)

    def __getattr__(self, name):
        return getattr(jax.ops, name)


class _Jax:
    """`jax`, with `_Ops` for `ops`."""

    ops = _Ops()

    def __getattr__(self, name):
        return getattr(jax, name)


def _install() -> bool:
    global _mjx_axis_angle_to_quat, _mjx_transmission, _mjx_take
    try:
        from mujoco.mjx._src import math, scan, smooth
    except ImportError:
        return False
    if isinstance(scan.jax, _Jax):
        return True
    if (scan.jax is not jax or not callable(getattr(scan, "body_tree", None))
            or not callable(getattr(math, "axis_angle_to_quat", None))
            or not callable(getattr(smooth, "transmission", None))
            or not callable(getattr(scan, "_take", None))):
        return False
    _mjx_axis_angle_to_quat, _mjx_transmission = math.axis_angle_to_quat, smooth.transmission
    math.axis_angle_to_quat, smooth.transmission = axis_angle_to_quat, transmission
    _mjx_take, scan._take = scan._take, take
    scan.jax = _Jax()
    return True


INSTALLED = _install()
