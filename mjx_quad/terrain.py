"""Rough ground (`Config.terrain="rough"`), the paper's future work ("Rather than experiment with
rough terrain, which would be a good avenue to pursue for future work, we chose to experiment with
altering the friction of the flat floor"): the floor plane's contact pairs moved onto a MuJoCo
height field of random bumps, drawn afresh for every trial from its perturbation
(`rollout.Perturbation.terrain`), so a walker cannot learn one terrain by heart.

The field is a grid of `CELL` m squares from x = `X_RANGE[0]` to `X_RANGE[1]` and |y| <=
`HALF_WIDTH`; there is no ground beyond it (a robot that walks off falls, and its trial is
unstable once it is 1 m down). Each grid point's height is uniform in [0, `rough_height`]; the
ground is flat (z = 0, the paper's floor) up to x = `FLAT_UNTIL`, under the standing robot, and
reaches its full roughness over the next `RAMP` m. MuJoCo interpolates linearly between grid
points (two triangles a cell). The heights are an array (`hfield_data`) of the MJX model, set per
trial inside the program, so `rough_height` is an array field a sweep stacks; the grid's shape is
static.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mjx_quad.config import ROUGH_MAX

CELL = 0.1                 # m between grid points
X_RANGE = (-1.0, 13.0)     # m: the field's extent along x (the example walker, 3.4 m in
                           # 10 s, would go 6.8 m in a 20 s trial)
HALF_WIDTH = 4.0           # m: and along y, either side of the start (walkers veer: one
                           # of the example walker's re-trials reached y = 2.9 m in 10 s)
FLAT_UNTIL = 0.4           # m: flat ground under the standing robot (head at x = 0.255 m)
RAMP = 0.4                 # m over which the bumps grow to their full height
MAX_HEIGHT = ROUGH_MAX     # m: the height field's elevation scale, the largest rough_height
BASE = 0.05                # m of solid ground below z = 0
NCOL = int(round((X_RANGE[1] - X_RANGE[0]) / CELL)) + 1   # grid points along x
NROW = int(round(2 * HALF_WIDTH / CELL)) + 1              # and along y
NAME = "rough"             # the height field asset and its geom in the model


def add_to(spec: mujoco.MjSpec, floor: str) -> None:
    """Add the height field to a model spec and move every contact pair from `floor` onto it.
    Its heights start at zero; `heights` gives a trial's."""
    hf = spec.add_hfield()
    hf.name, hf.nrow, hf.ncol = NAME, NROW, NCOL
    hf.size = [(X_RANGE[1] - X_RANGE[0]) / 2, HALF_WIDTH, MAX_HEIGHT, BASE]
    hf.userdata = [0.0] * (NROW * NCOL)
    g = spec.worldbody.add_geom()
    g.name, g.type, g.hfieldname = NAME, mujoco.mjtGeom.mjGEOM_HFIELD, NAME
    g.pos = [(X_RANGE[0] + X_RANGE[1]) / 2, 0.0, 0.0]
    g.contype = g.conaffinity = 0      # it touches the robot through the pairs alone
    g.rgba = [0.5, 0.43, 0.33, 1.0]           # earth, so the bumps show in the shading
    spec.geom(floor).pos = [0.0, 0.0, -BASE]   # in sight beyond the field only; no pairs now
    for p in spec.pairs:
        if p.geomname1 == floor:
            p.geomname1 = NAME
        elif p.geomname2 == floor:
            p.geomname2 = NAME


def grid_x() -> np.ndarray:
    """(NCOL,) x of the grid's columns (m)."""
    return X_RANGE[0] + CELL * np.arange(NCOL)


def heights(seed, rough_height) -> jax.Array:
    """(NROW, NCOL) ground heights (m) of the trial whose terrain seed is `seed` (a uint32):
    uniform in [0, rough_height] past the flat start and its ramp."""
    key = jax.random.fold_in(jax.random.PRNGKey(0), seed)
    ramp = jnp.clip((jnp.asarray(grid_x(), jnp.float32) - FLAT_UNTIL) / RAMP, 0.0, 1.0)
    return jax.random.uniform(key, (NROW, NCOL)) * ramp * jnp.asarray(rough_height, jnp.float32)


def hfield_data(h) -> jax.Array:
    """MuJoCo's `hfield_data` (NROW * NCOL,) for heights `h` (m): row-major, in units of the
    field's elevation scale."""
    return (jnp.asarray(h, jnp.float32) / MAX_HEIGHT).reshape(-1)


def on_rough_ground(m, seed, rough_height):
    """The MJX model with the trial's terrain laid (`m` has the height field, `add_to`)."""
    return m.replace(hfield_data=hfield_data(heights(seed, rough_height)).astype(m.hfield_data.dtype))


def lay(m: mujoco.MjModel, h) -> None:
    """Lay heights `h` (m) on a native model with the height field (`add_to`), in place: for the
    C engine and the renderer (which uploads the field when it is made, so lay them first)."""
    m.hfield_data[:] = np.asarray(hfield_data(h))


def _triangle(h, x, y, xp, origin=(X_RANGE[0], -HALF_WIDTH), cell=(CELL, CELL)):
    """The ground's height under points (x, y) on heights `h` (rows along y, columns along x;
    grid point (0, 0) at `origin`, `cell` apart), and its slopes (dh/dx, dh/dy) there, on
    MuJoCo's two triangles a cell (the diagonal runs from grid point (c, r) to (c+1, r+1));
    outside the field, the nearest edge cell's plane."""
    nrow, ncol = h.shape
    u = (x - origin[0]) / cell[0]
    v = (y - origin[1]) / cell[1]
    c = xp.clip(xp.floor(u), 0, ncol - 2).astype(xp.int32)
    r = xp.clip(xp.floor(v), 0, nrow - 2).astype(xp.int32)
    fu, fv = u - c, v - r
    h00, h10, h01, h11 = h[r, c], h[r, c + 1], h[r + 1, c], h[r + 1, c + 1]
    upper = fv > fu                                    # triangle (00, 11, 01), else (00, 10, 11)
    du = xp.where(upper, h11 - h01, h10 - h00)
    dv = xp.where(upper, h01 - h00, h11 - h10)
    return h00 + fu * du + fv * dv, du / cell[0], dv / cell[1]


def ground_height(h, x, y, xp=np):
    """The ground's height (m) under points (x, y) on heights `h`, as MuJoCo interpolates it.
    `xp` is numpy or jax.numpy."""
    return _triangle(h, x, y, xp)[0]


def ground_distance(h, x, y, z, xp=np):
    """Signed distance (m) of points (x, y, z) from the plane of the ground's triangle under
    them: a sphere of radius r there touches that triangle when it is <= r."""
    z0, gx, gy = _triangle(h, x, y, xp)
    return (z - z0) / xp.sqrt(1.0 + gx * gx + gy * gy)
