"""MJX-JAX's scans over the body tree, traced body by body (`Config.straight_tree`).

MJX-JAX's smooth dynamics (kinematics, centre-of-mass frames, composite inertia, velocities and
bias forces) walk the kinematic tree with `mujoco.mjx._src.scan.body_tree`: bodies are grouped
by tree depth and joint types, each group runs one `vmap` of the stage's per-body function, and
gathers, scatter-adds and a final reordering carry values between the groups. For a tree as
small as this robot's (9 bodies over 3 levels), at batch 30 on a GPU, every one of those is a
kernel of a few microseconds, and a step's time is its kernel count.

Inside `straight_tree()`, `body_tree` and `scan.flat` (grouped by joints) instead call the same
per-body function once for each body in tree order, on static slices of its inputs, and stack
the results in the model's order: the same arithmetic on the same values, with no gathers,
scatters or reordering, so that XLA can fuse a stage into few kernels. MJX's `flat` grouped by
actuators or cameras is left as MJX's. The module is private to MJX: if its functions are not
where this expects them, nothing is patched and `INSTALLED` is False.
"""

from __future__ import annotations

import contextlib
import threading

import jax
import jax.numpy as jnp
import numpy as np

_state = threading.local()
_BODY_TREE = _FLAT = None   # MJX's own, once installed


@contextlib.contextmanager
def straight_tree(on: bool = True):
    """While tracing inside this context, MJX-JAX's tree scans run body by body."""
    before = getattr(_state, "on", False)
    _state.on = on
    try:
        yield
    finally:
        _state.on = before


def _take(x, ids):
    """x[ids] for static ids: a numpy array stays numpy; a contiguous run is a slice."""
    ids = np.atleast_1d(np.asarray(ids, dtype=np.int64))
    if isinstance(x, np.ndarray):
        return x[ids]
    if ids.size == 0:
        return x[:0]
    if (np.diff(ids) == 1).all():
        return x[int(ids[0]):int(ids[-1]) + 1]
    return x[ids]


def _ids(m, typ: str, body: int) -> np.ndarray:
    """The indices of type `typ` ('b' body, 'j' joint, 'v' dof, 'q' qpos) that belong to `body`."""
    if typ == "b":
        return np.array(body)
    if typ == "j":
        return np.nonzero(m.jnt_bodyid == body)[0]
    if typ == "v":
        return np.nonzero(m.dof_bodyid == body)[0]
    if typ == "q":
        return np.nonzero(_q_bodyid(m) == body)[0]
    raise ValueError(f"unknown scan type {typ!r}")


def _q_bodyid(m) -> np.ndarray:
    from mujoco.mjx._src.types import JointType
    width = {JointType.FREE: 7, JointType.BALL: 4}
    return np.concatenate([np.zeros(0, np.int64)] + [
        np.repeat(b, width.get(t, 1)) for t, b in zip(m.jnt_type, m.jnt_bodyid)])


def _arg(x, m, typ: str, body: int):
    ids = _ids(m, typ, body)
    if typ == "b":
        return x[body]
    return _take(x, ids)


def _gather(m, out_types: str, ys: dict, bodies):
    """Stacks (type 'b') or concatenates (other types) each output over `bodies`, in the model's
    order of that type; None where the per-body function returned None."""
    outs = []
    for i, typ in enumerate(out_types):
        parts = [(b, ys[b] if len(out_types) == 1 else ys[b][i]) for b in bodies]
        parts = [(b, y) for b, y in parts if y is not None]
        if typ == "b":
            outs.append(jax.tree.map(lambda *x: jnp.stack(x), *[y for _, y in parts]))
            continue
        ids = np.concatenate([_ids(m, typ, b) for b, _ in parts])
        y = jax.tree.map(lambda *x: jnp.concatenate(x), *[y for _, y in parts])
        order = np.argsort(ids, kind="stable")
        if not (order == np.arange(order.size)).all():
            y = jax.tree.map(lambda x: x[order], y)
        outs.append(y)
    return outs[0] if len(out_types) == 1 else outs


def body_tree(m, f, in_types: str, out_types: str, *args, reverse: bool = False):
    """`scan.body_tree`, one call of `f` a body (see the module docstring)."""
    if not getattr(_state, "on", False):
        return _BODY_TREE(m, f, in_types, out_types, *args, reverse=reverse)
    parent = np.asarray(m.body_parentid)
    ys = {}
    for b in (range(m.nbody - 1, -1, -1) if reverse else range(m.nbody)):
        if reverse:
            kids = [c for c in range(1, m.nbody) if parent[c] == b]
            carry = None
            for c in kids:
                carry = ys[c] if carry is None else jax.tree.map(jnp.add, carry, ys[c])
        else:
            carry = ys[parent[b]] if b > 0 else None
        ys[b] = f(carry, *[_arg(a, m, t, b) for a, t in zip(args, in_types)])
    return _gather(m, out_types, ys, range(m.nbody))


def flat(m, f, in_types: str, out_types: str, *args, group_by: str = "j"):
    """`scan.flat`; grouped by joints, one call of `f` a body (see the module docstring)."""
    if not getattr(_state, "on", False) or group_by != "j":
        return _FLAT(m, f, in_types, out_types, *args, group_by=group_by)
    ys, bodies = {}, []
    for b in range(m.nbody):
        if not any(_ids(m, t, b).size for t in out_types):
            continue   # MJX's flat skips a body that has no outputs
        bodies.append(b)
        ys[b] = f(*[_arg(a, m, t, b) for a, t in zip(args, in_types)])
    return _gather(m, out_types, ys, bodies)


def _install() -> bool:
    global _BODY_TREE, _FLAT
    try:
        from mujoco.mjx._src import scan
    except ImportError:
        return False
    if not (callable(getattr(scan, "body_tree", None)) and callable(getattr(scan, "flat", None))):
        return False
    if _BODY_TREE is None:
        _BODY_TREE, _FLAT = scan.body_tree, scan.flat
        scan.body_tree, scan.flat = body_tree, flat
    return True


INSTALLED = _install()
