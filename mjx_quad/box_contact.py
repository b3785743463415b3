"""A cheaper collision of a box (the torso) with the rough ground's height field, by points
(`Config.box_contact="points"`; the default, "mjx", keeps MJX's own).

MJX collides a box with a height field by a separating-axis test against each of the 50 prisms
(two a cell) of the 5 x 5 cells around it, then keeps 4 of their contact points: 75% of a rough
step's cost on a CPU (`benchmarks/rough_pairs.py`), and the torso of a random genome lies on the
ground in 3 of 4 of its steps. Here the candidates are points instead:
- 32 points on the box's edges (its 8 corners and two more on each edge) against the ground under
  each: depth along the normal of the ground's triangle there;
- the height field's 25 grid points around the box against the box: a grid point inside it
  pushes it out through the nearest face.
The deepest point and 3 more within 1 mm of it (MJX's rule) that spread widest are its 4
contacts. (Keeping every point inside instead evolved walkers 0.72x as far, not significant over
8 seeds, against 0.95x with the rule: benchmarks/RESULTS.md, session 33.)

It misses a box edge that crosses a ground edge with all these points outside the other: the
cells are 0.1 m and the bumps at most 0.04 m, so such a crossing is shallow and short-lived.
A grid point pushes the box out through the face nearest to it, which is a side face when a bump
meets the box from the side (the push is sideways) and could be the top one only for a box sunk
more than half its height; unlike MJX's prisms, there is no internal face to be pushed through,
so MJX's guard against normals that point down (its "cracks") is not copied.
It is a different collision, so trajectories differ from MJX's from the first touch: compare
walkers by their means over perturbed re-trials (`benchmarks/box_contact.py`).
"""

from __future__ import annotations

import contextlib
import itertools
import threading

import jax
import jax.numpy as jnp
import numpy as np
from mujoco.mjx._src import math as mjx_math

from mjx_quad import terrain, tracing
from mjx_quad.config import BOX_CONTACTS  # noqa: F401 (the choices, re-exported)

WINDOW = 1e-3    # m: points this close to the deepest make the contact set (MJX's rule)
FAR = 1.0        # m: the distance given to a candidate that does not touch


def _edge_points() -> np.ndarray:
    """(32, 3) points on a box's edges, in units of its half sizes: corners and thirds."""
    corners = [c for c in itertools.product((-1.0, 1.0), repeat=3)]
    thirds = []
    for axis in range(3):
        for t in (-1 / 3, 1 / 3):
            for a, b in itertools.product((-1.0, 1.0), repeat=2):
                p = [a, b]
                p.insert(axis, t)
                thirds.append(p)
    return np.array(corners + thirds, np.float32)


EDGE_POINTS = _edge_points()


class _Heights:
    """A height field's heights (m) indexed [row, column] as `terrain` indexes its own, read
    from MJX's column-major data where they are used (no copy of the field each step)."""

    def __init__(self, h):
        self.shape, self._data, self._scale = (h.nrow, h.ncol), h.data, h.size[2]

    def __getitem__(self, rc):
        r, c = rc
        return self._data[c, r] * self._scale


def _grid(h):
    """A height field's (MJX's `HFieldInfo`) heights, its grid point (0, 0) in its frame and
    its cells' size."""
    dx = 2 * h.size[0] / (h.ncol - 1)
    dy = 2 * h.size[1] / (h.nrow - 1)
    return _Heights(h), (-h.size[0], -h.size[1]), (dx, dy)


def ground_under(h, xy):
    """Height (m) and unit normal of the height field `h` at points `xy` (n, 2) of its frame,
    on MuJoCo's two triangles a cell; and whether each point is over the field."""
    heights, origin, cell = _grid(h)
    height, gx, gy = terrain._triangle(heights, xy[:, 0], xy[:, 1], jnp, origin, cell)
    n = jnp.stack([-gx, -gy, jnp.ones_like(height)], axis=-1)
    lo, hi = jnp.asarray(origin), jnp.asarray(origin) + jnp.asarray(cell) * jnp.array(
        [h.ncol - 1, h.nrow - 1])
    over = jnp.all((xy >= lo) & (xy <= hi), axis=-1)
    return height, n / jnp.linalg.norm(n, axis=-1, keepdims=True), over


def _box_points(h, pos, mat, half):
    """The box's edge points against the ground: distance (negative inside), contact point and
    normal (ground to box), each (32, ...)."""
    p = pos + (EDGE_POINTS * half) @ mat.T
    height, n, over = ground_under(h, p[:, :2])
    dist = (p[:, 2] - height) * n[:, 2]
    dist = jnp.where(over, dist, FAR)
    return dist, p - n * (dist / 2)[:, None], n


def _grid_points(h, pos, mat, half, cells):
    """The height field's grid points around the box against it: (cells[0] * cells[1], ...)."""
    heights, origin, (dx, dy) = _grid(h)
    reach = jnp.linalg.norm(half)
    c0 = jnp.floor((pos[0] - reach - origin[0]) / dx).astype(jnp.int32)
    r0 = jnp.floor((pos[1] - reach - origin[1]) / dy).astype(jnp.int32)
    cs = c0 + jnp.tile(jnp.arange(cells[0]), cells[1])
    rs = r0 + jnp.repeat(jnp.arange(cells[1]), cells[0])
    on = (cs >= 0) & (cs < h.ncol) & (rs >= 0) & (rs < h.nrow)
    ci, ri = jnp.clip(cs, 0, h.ncol - 1), jnp.clip(rs, 0, h.nrow - 1)
    g = jnp.stack([ci * dx + origin[0], ri * dy + origin[1], heights[ri, ci]], axis=-1)
    q = (g - pos) @ mat            # in the box's frame
    room = half - jnp.abs(q)       # (n, 3): how far inside, through each pair of faces
    inside = on & jnp.all(room > 0, axis=-1)
    axis = jnp.argmin(room, axis=-1)
    depth = jnp.take_along_axis(room, axis[:, None], axis=-1)[:, 0]
    sign = jnp.where(jnp.take_along_axis(q, axis[:, None], axis=-1) >= 0, 1.0, -1.0)
    face = mat.T[axis] * sign      # the nearest face's outward normal
    dist = jnp.where(inside, -depth, FAR)
    return dist, g + face * (depth / 2)[:, None], -face


def _spread(pos, keep, normal, a):
    """Indices of 4 points among `keep` that span a wide area: `a`, the farthest from it, the
    farthest from their line, and the farthest on that line's other side."""
    off = jnp.where(keep, 0.0, -1e6)
    b = jnp.argmax(jnp.sum((pos - pos[a]) ** 2, axis=-1) + off)
    side = (pos - pos[a]) @ jnp.cross(normal, pos[b] - pos[a])
    c = jnp.argmax(jnp.abs(side) + off)
    other = jnp.where(side[c] >= 0, -side, side)
    d = jnp.argmax(other + off)
    return jnp.array([a, b, c, d])


def box_heightfield(h, box, subgrid_size):
    """Up to 4 contacts (distance, point, normal from the ground to the box, in world frame) of
    the box `box` (MJX's `ConvexInfo`) with the height field `h`; those beyond 4 are given
    distance `FAR`."""
    pos = h.mat.T @ (box.pos - h.pos)
    mat = h.mat.T @ box.mat
    half = box.size
    d1, p1, n1 = _box_points(h, pos, mat, half)
    d2, p2, n2 = _grid_points(h, pos, mat, half, subgrid_size)
    dist = jnp.concatenate([d1, d2])
    p = jnp.concatenate([p1, p2])
    n = jnp.concatenate([n1, n2])
    deepest = jnp.argmin(dist)
    keep = (dist < jnp.minimum(0.0, dist.min() + WINDOW)).at[deepest].set(True)
    idx = _spread(p, keep, jnp.mean(jnp.where(keep[:, None], n, 0.0), axis=0), deepest)
    dist, p, n = dist[idx], p[idx], n[idx]
    first = jnp.tril(idx[:, None] == idx[None, :]).sum(axis=1) == 1
    dist = jnp.where(first, dist, FAR)     # (`_spread` picks kept points only)
    p = p @ h.mat.T + h.pos
    n = n @ h.mat.T
    return dist, p, jax.vmap(mjx_math.make_frame)(n)


_state = tracing.Settings(kind="mjx")
_MJX = None   # MJX's own box-height field collider, once the dispatcher is installed
_LOCK = threading.Lock()


def _install():
    """Put a dispatcher in MJX's table of colliders for (height field, box) pairs: MJX's own
    collider, or `box_heightfield` inside `colliding("points")`."""
    with _LOCK:
        _install_once()


def _install_once():
    global _MJX
    if _MJX is not None:
        return
    try:
        from mujoco.mjx._src import collision_driver
        from mujoco.mjx._src.collision_convex import collider
        from mujoco.mjx._src.types import GeomType
        table, key = collision_driver._COLLISION_FUNC, (GeomType.HFIELD, GeomType.BOX)
        mjx_own = table[key]
    except (ImportError, AttributeError, KeyError) as e:
        raise RuntimeError("box_contact='points' needs MJX's collider table "
                           "(mujoco.mjx._src.collision_driver._COLLISION_FUNC), which this "
                           f"MJX lacks ({e!r}); use box_contact='mjx'") from None
    points = collider(ncon=4)(box_heightfield)

    def dispatch(m, d, key, geom):
        return (points if _state.kind == "points" else mjx_own)(m, d, key, geom)

    dispatch.ncon = mjx_own.ncon
    table[key] = dispatch
    _MJX = mjx_own


@contextlib.contextmanager
def colliding(kind: str):
    """While a step is traced: its box-height field pairs collide by `kind` (`BOX_CONTACTS`).
    It acts when the step is traced, so a jitted function must have `kind` in its cache key
    (the package's programs key on the Config, `box_contact` included)."""
    if kind == "mjx":
        with _state.set(kind=kind):
            yield
        return
    _install()
    with _state.set(kind=kind):
        yield
