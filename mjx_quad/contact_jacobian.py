"""The contacts' constraint rows with their Jacobians from constant chain masks: the default
on a GPU where the step runs the `lanes` solver (1.16x a rollout at 16,384 robots on an H200,
session 38); a knob, `JACOBIAN_ENV`, read when a program is traced.

MJX-JAX's `_efc_contact_pyramidal` builds a contact's Jacobian as `support.jac` does for any
body: both bodies' (nv, 3) translation Jacobians over every dof, masked by the body's chain, then
the contact frame's product with their difference. The contacts' bodies are known when the
program is traced (MJX's collision groups, `slots`), so here the chains' masks and the roots'
indices are constants, the floor's side (the world body, no dofs) is left out, and the frame's
product is a multiply-and-sum: one elementwise expression over all contacts in place of MJX's
per-contact masks, gathers and small matrix products. Every other field of the rows
(distance, activity, weights, impedance) is MJX's own; so is the whole of any contact this does
not map (condim 4 or 6, a culled contact list).
"""

from __future__ import annotations

import collections

import jax
import jax.numpy as jnp
import numpy as np

from mjx_quad import xla

JACOBIAN_ENV = "MJX_QUAD_CONTACT_JACOBIAN"   # a knob: mjx (MJX's), chains (`jacobian`)
# The contact geoms arrays MJX's collision returned lately (strong references, so an id is never
# reused): contacts of any other provenance (e.g. `mjx.put_data`'s, in MuJoCo's order) keep
# MJX's rows, since `slots` is MJX's collision's order only.
_COLLIDED = collections.deque(maxlen=16)


def setting() -> str:
    """`JACOBIAN_ENV`'s value: mjx (MJX's own rows) or chains (`rows`); unset, chains on a GPU
    inside a step that runs `lanes` (`solver_loop`, programs of 4,096 robots or more), where it
    was measured, and mjx elsewhere (no faster on a CPU; smaller programs, the paper run's fused
    ones among them, keep the trajectories they had)."""
    from mjx_quad import solver_loop
    gpu_lanes = jax.default_backend() == "gpu" and solver_loop.lanes_running()
    return xla.knob(JACOBIAN_ENV, ("mjx", "chains"), "chains" if gpu_lanes else "mjx")


def slots(m):
    """(condim, geom1, geom2) of each contact MJX-JAX's collision makes, in its order (its
    collision groups, each pair repeated by its function's contact count, then sorted by
    condim), or None where MJX culls contacts (`max_geom_pairs`, `max_contact_points`) or its
    internals are not the ones read here. `rough_contact`'s functions, while installed, are
    counted as they run."""
    from mujoco.mjx._src import collision_driver as cd
    from mujoco.mjx._src.types import DisableBit
    if m.opt.disableflags & DisableBit.CONTACT:
        return []
    try:
        if cd._numeric(m, "max_geom_pairs") > -1 or cd._numeric(m, "max_contact_points") > -1:
            return None
        groups = cd._geom_groups(m)
        counts = {key: int(cd._COLLISION_FUNC[key.types].ncon) for key in groups}
    except (AttributeError, KeyError, TypeError):   # another MJX's internals
        return None
    out = [(int(key.condim), int(g1), int(g2)) for key, pairs in groups.items()
           for g1, g2, _ in pairs for _ in range(counts[key])]
    return sorted(out, key=lambda s: s[0])          # stable: MJX concatenates by condim


def chain(m, body: int) -> np.ndarray:
    """The dofs of `body` and its ancestors (none for the world body): where `support.jac`'s
    mask is on."""
    parent = np.asarray(m.body_parentid)
    bodies = set()
    while body > 0:
        bodies.add(int(body))
        body = parent[body]
    return np.isin(np.asarray(m.dof_bodyid), sorted(bodies))


def _mapped(m, d, condim):
    """(the indices, the slots) of `d`'s contacts of `condim`, or None where `slots` does not
    map them (among those, contacts that MJX's collision did not make in this trace)."""
    from mujoco.mjx._src.types import ConeType
    geom = d._impl.contact.geom
    if condim != 3 or m.opt.cone != ConeType.PYRAMIDAL or not any(g is geom for g in _COLLIDED):
        return None
    every = slots(m)
    dims = np.asarray(d._impl.contact.dim)
    if every is None or len(every) != dims.size or any(s[0] != k for s, k in zip(every, dims)):
        return None
    ids = np.nonzero(dims == condim)[0]
    return ids, [every[i] for i in ids]


def jacobian(m, d, pos, frame, friction, mapped):
    """(4 n, nv) pyramid rows of n condim-3 contacts (their points, frames and 5-d frictions,
    as MJX's `Contact` holds them), whose slots are `mapped`: MJX's J before its activity mask,
    to rounding. One vectorised expression over the contacts: each body's chain is a constant
    mask and its root a constant index, and a side whose body is the world drops out."""
    geom_body, root = np.asarray(m.geom_bodyid), np.asarray(m.body_rootid)
    ang, lin = d.cdof[:, :3], d.cdof[:, 3:]
    diff = [0.0, 0.0, 0.0]                                  # (n, nv) each: x, y, z
    for side, sign in ((1, -1.0), (2, 1.0)):                # J = frame (jac2 - jac1)
        bodies = [int(geom_body[s[side]]) for s in mapped]
        mask = np.stack([chain(m, b) for b in bodies]).astype(np.float32)      # (n, nv)
        if not mask.any():
            continue
        off = pos - jnp.take(d.subtree_com, root[bodies], axis=0)             # (n, 3)
        a = [ang[None, :, c] for c in range(3)]
        o = [off[:, c, None] for c in range(3)]
        cross = (a[1] * o[2] - a[2] * o[1], a[2] * o[0] - a[0] * o[2], a[0] * o[1] - a[1] * o[0])
        for c in range(3):
            diff[c] = diff[c] + sign * (lin[None, :, c] + cross[c]) * mask
    if all(isinstance(x, float) for x in diff):             # no contact has a body with dofs
        return jnp.zeros((4 * len(mapped), m.nv), pos.dtype)
    proj = [sum(frame[:, r, c, None] * diff[c] for c in range(3)) for r in range(3)]
    f0, f1 = friction[:, 0, None], friction[:, 1, None]
    edges = (proj[0] + proj[1] * f0, proj[0] - proj[1] * f0,
             proj[0] + proj[2] * f1, proj[0] - proj[2] * f1)
    return jnp.stack(edges, axis=1).reshape(-1, m.nv)       # contact by contact, 4 rows each


def rows(m, d, condim):
    """Drop-in for `mujoco.mjx._src.constraint._efc_contact_pyramidal`: MJX's rows, their J
    from `jacobian` with `JACOBIAN_ENV=chains` where `_mapped`."""
    efc = _PYRAMIDAL(m, d, condim)
    if efc is None or setting() == "mjx":
        return efc
    found = _mapped(m, d, condim)
    if found is None:
        return efc
    ids, mapped = found
    c = d._impl.contact
    active = (c.dist[ids] - c.includemargin[ids]) < 0
    j = jacobian(m, d, c.pos[ids], c.frame[ids], c.friction[ids], mapped)
    j = j * jnp.repeat(active, 4)[:, None]
    return efc.replace(J=j)


def _collision(m, d):
    """MJX's `collision_driver.collision`, noting the contacts it made (`_COLLIDED`)."""
    d = _COLLISION(m, d)
    _COLLIDED.append(d._impl.contact.geom)
    return d


def _install() -> bool:
    global _PYRAMIDAL, _COLLISION
    try:
        from mujoco.mjx._src import collision_driver, constraint
    except ImportError:
        return False
    if getattr(constraint, "_efc_contact_pyramidal", None) is rows:
        return True
    if not (callable(getattr(constraint, "_efc_contact_pyramidal", None))
            and callable(getattr(collision_driver, "collision", None))):
        return False
    _PYRAMIDAL, _COLLISION = constraint._efc_contact_pyramidal, collision_driver.collision
    constraint._efc_contact_pyramidal, collision_driver.collision = rows, _collision
    return True


INSTALLED = _install()
