"""Cheaper collisions of the robot with the rough ground's height field, by points
(`Config.box_contact="points"` for the torso's box, `Config.limb_contact="points"` for the head's
sphere, the shins' capsules and the feet's spheres; the defaults, "mjx", keep MJX's own).

MJX collides a geom with a height field by a convex test against each prism (two a cell) of the
cells around it, then keeps 4 of their contact points. For the torso's box that is a
separating-axis test against 50 prisms: 75% of a rough step's cost on a CPU
(`benchmarks/rough_pairs.py`), and the torso of a random genome lies on the ground in 3 of 4 of
its steps. Its candidates here are points instead:
- 32 points on the box's edges (its 8 corners and two more on each edge) against the ground under
  each: depth along the normal of the ground's triangle there;
- the height field's 25 grid points around the box against the box: a grid point inside it
  pushes it out through the nearest face.
The deepest point and 3 more within 1 mm of it (MJX's rule) that spread widest are its 4
contacts. (Keeping every point inside instead evolved walkers 0.72x as far, not significant over
8 seeds, against 0.96x with the rule: benchmarks/RESULTS.md, session 33.)

It misses a box edge that crosses a ground edge with all these points outside the other: the
cells are 0.1 m and the bumps at most 0.04 m, so such a crossing is shallow and short-lived.
A grid point pushes the box out through the face nearest to it, which is a side face when a bump
meets the box from the side (the push is sideways) and could be the top one only for a box sunk
more than half its height; unlike MJX's prisms, there is no internal face to be pushed through,
so MJX's guard against normals that point down (its "cracks") is not copied.

A sphere (head, foot) meets each triangle of the cells around it at the triangle's closest point
to its centre; its contacts are the deepest, and one more within 1 mm of it on another slope (so
that a foot in a crease between two triangles has both; on one plane, or an edge or vertex seen
from each of its triangles, it is one contact). A capsule (shin) is its two end spheres, one
contact each, as MJX's capsule meets a plane. So the limbs have 2 contacts a pair instead of
MJX's 4: 22 contacts and 96 constraint rows a robot instead of 40 and 168 (the plane: 17 and
76), which the solver's cost follows. A capsule's middle resting on a peak with both ends clear
is missed (a shin is 0.075 m, a cell 0.1 m).

These are different collisions, so trajectories differ from MJX's from the first touch: compare
walkers by their means over perturbed re-trials (`benchmarks/rough_contact.py`).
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
from mjx_quad.config import BOX_CONTACTS, LIMB_CONTACTS  # noqa: F401 (re-exported)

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


def _around(h, centre, reach, cells):
    """Column and row indices (cells[0] * cells[1],) of the grid points from `reach` before
    `centre` on, as MJX sizes a geom's subgrid (`cells`); not clipped to the field."""
    _, origin, (dx, dy) = _grid(h)
    c0 = jnp.floor((centre[0] - reach - origin[0]) / dx).astype(jnp.int32)
    r0 = jnp.floor((centre[1] - reach - origin[1]) / dy).astype(jnp.int32)
    return (c0 + jnp.tile(jnp.arange(cells[0]), cells[1]),
            r0 + jnp.repeat(jnp.arange(cells[1]), cells[0]))


def _vertex(h, c, r):
    """Grid points (c, r) of the field `h`, in its frame (n, 3)."""
    heights, origin, (dx, dy) = _grid(h)
    return jnp.stack([c * dx + origin[0], r * dy + origin[1], heights[r, c]], axis=-1)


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
    cs, rs = _around(h, pos, jnp.linalg.norm(half), cells)
    on = (cs >= 0) & (cs < h.ncol) & (rs >= 0) & (rs < h.nrow)
    g = _vertex(h, jnp.clip(cs, 0, h.ncol - 1), jnp.clip(rs, 0, h.nrow - 1))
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
    return _world(h, dist, p, n)


def _cell_triangles(h, centre, reach, cells):
    """The triangles (a, b, c), each (2 * cells[0] * cells[1], 3), of the cells around `centre`
    that a geom reaching `reach` from it can touch, counter-clockwise seen from above."""
    cs, rs = _around(h, centre, reach, cells)
    cs, rs = jnp.clip(cs, 0, h.ncol - 2), jnp.clip(rs, 0, h.nrow - 2)
    p00, p10 = _vertex(h, cs, rs), _vertex(h, cs + 1, rs)
    p01, p11 = _vertex(h, cs, rs + 1), _vertex(h, cs + 1, rs + 1)
    # MuJoCo's two triangles a cell: (00, 11, 01) and (00, 10, 11)
    return (jnp.concatenate([p00, p00]), jnp.concatenate([p11, p10]),
            jnp.concatenate([p01, p11]))


def _on_segment(p, a, b):
    """The closest point to `p` on each segment a-b."""
    ab = b - a
    t = jnp.clip(jnp.sum((p - a) * ab, -1) / jnp.sum(ab * ab, -1), 0.0, 1.0)
    return a + t[..., None] * ab


def _sphere_triangles(centre, r, a, b, c):
    """A sphere against each triangle: distance (negative inside), contact point, normal (ground
    to sphere), and the triangle's own normal. A centre below a triangle's plane counts only
    over that triangle (elsewhere a neighbour holds it)."""
    n = jnp.cross(b - a, c - a)
    n = n / jnp.linalg.norm(n, axis=-1, keepdims=True)
    s = jnp.sum((centre - a) * n, -1)
    p = centre - s[:, None] * n

    def left(u, v):
        return jnp.sum(jnp.cross(v - u, p - u) * n, -1) >= 0

    over = left(a, b) & left(b, c) & left(c, a)
    edges = jnp.stack([_on_segment(centre, a, b), _on_segment(centre, b, c),
                       _on_segment(centre, c, a)])
    gap = jnp.linalg.norm(centre - edges, axis=-1)
    k = jnp.argmin(gap, axis=0)
    q = jnp.take_along_axis(edges, k[None, :, None], axis=0)[0]
    gap = jnp.take_along_axis(gap, k[None], axis=0)[0]
    toward = (centre - q) / jnp.maximum(gap, 1e-9)[:, None]
    dist = jnp.where(over, s - r, jnp.where(s >= 0, gap - r, FAR))
    normal = jnp.where(over[:, None], n, toward)
    return dist, centre - normal * (r + dist / 2)[:, None], normal, n


def _world(h, dist, p, n):
    return dist, p @ h.mat.T + h.pos, jax.vmap(mjx_math.make_frame)(n @ h.mat.T)


def sphere_heightfield(h, s, subgrid_size):
    """2 contacts of a sphere (MJX's `GeomInfo`) with the height field `h`: its deepest triangle
    and the next within 1 mm of it on another slope (else distance `FAR`). There is no ground
    beyond the field's edge (`terrain`): a sphere past it meets only the edge's triangles."""
    centre, r = h.mat.T @ (s.pos - h.pos), s.size[0]
    dist, p, n, plane = _sphere_triangles(centre, r, *_cell_triangles(h, centre, r, subgrid_size))
    i = jnp.argmin(dist)
    j = jnp.argmin(dist.at[i].set(jnp.inf))
    idx = jnp.array([i, j])
    d = dist[idx]
    # a second side is a crease's other slope: not a triangle in the same plane (flat ground seen
    # across an edge), nor the same edge or vertex seen from its other triangles
    other = (jnp.dot(plane[i], plane[j]) < 1 - 1e-5) & (jnp.dot(n[i], n[j]) < 1 - 1e-6)
    d = d.at[1].set(jnp.where((d[1] < jnp.minimum(0.0, d[0] + WINDOW)) & other, d[1], FAR))
    return _world(h, d, p[idx], n[idx])


def capsule_heightfield(h, cap, subgrid_size):
    """2 contacts of a capsule (MJX's `GeomInfo`) with the height field `h`: each end sphere's
    deepest triangle."""
    centre, mat = h.mat.T @ (cap.pos - h.pos), h.mat.T @ cap.mat
    r, half = cap.size[0], cap.size[1]
    tri = _cell_triangles(h, centre, r + half, subgrid_size)
    out = []
    for end in (-1.0, 1.0):
        dist, p, n, _ = _sphere_triangles(centre + end * half * mat[:, 2], r, *tri)
        i = jnp.argmin(dist)
        out.append((dist[i], p[i], n[i]))
    return _world(h, *(jnp.stack(x) for x in zip(*out)))


_state = tracing.Settings(box="mjx", limbs="mjx")
_LOCK = threading.Lock()
_INSTALLED = False


class _Dispatch:
    """An entry of MJX's collider table: MJX's own collider, or ours while `colliding` asks for
    it (read per thread); its contact count (`ncon`, which `mjx.make_data` reads) follows."""

    def __init__(self, own, points, setting: str):
        self.own, self.points, self.setting = own, points, setting

    def _pick(self):
        return self.points if getattr(_state, self.setting) == "points" else self.own

    @property
    def ncon(self):
        return self._pick().ncon

    def __call__(self, m, d, key, geom):
        return self._pick()(m, d, key, geom)


def _install():
    """Put dispatchers in MJX's table of colliders for height-field pairs with a box, a sphere
    and a capsule."""
    global _INSTALLED
    with _LOCK:
        if _INSTALLED:
            return
        try:
            from mujoco.mjx._src import collision_driver
            from mujoco.mjx._src.collision_convex import collider
            from mujoco.mjx._src.types import GeomType
            table = collision_driver._COLLISION_FUNC
            ours = {(GeomType.HFIELD, GeomType.BOX): ("box", 4, box_heightfield),
                    (GeomType.HFIELD, GeomType.SPHERE): ("limbs", 2, sphere_heightfield),
                    (GeomType.HFIELD, GeomType.CAPSULE): ("limbs", 2, capsule_heightfield)}
            own = {k: table[k] for k in ours}
        except (ImportError, AttributeError, KeyError) as e:
            raise RuntimeError("box_contact and limb_contact 'points' need MJX's collider table "
                               "(mujoco.mjx._src.collision_driver._COLLISION_FUNC), which this "
                               f"MJX lacks ({e!r}); use 'mjx'") from None
        for k, (setting, ncon, fn) in ours.items():
            table[k] = _Dispatch(own[k], collider(ncon=ncon)(fn), setting)
        _INSTALLED = True


@contextlib.contextmanager
def colliding(box: str = "mjx", limbs: str = "mjx"):
    """While a step is traced, or its Data made: the height field's pairs with the box collide by
    `box` (`BOX_CONTACTS`), those with spheres and capsules by `limbs` (`LIMB_CONTACTS`). It
    acts when the step is traced, so a jitted function must have both in its cache key (the
    package's programs key on the Config, which holds them)."""
    if "points" in (box, limbs):
        _install()
    with _state.set(box=box, limbs=limbs):
        yield


def colliding_as(cfg):
    """`colliding` as the config `cfg` asks (`box_contact`, `limb_contact`)."""
    return colliding(cfg.box_contact, cfg.limb_contact)
