"""Collisions with rough ground by points: the torso's (`Config.box_contact="points"`) and the
head's, shins' and feet's (`Config.limb_contact="points"`)."""

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco.mjx._src import collision_driver
from mujoco.mjx._src.collision_convex import collider
from mujoco.mjx._src.collision_types import FunctionKey
from mujoco.mjx._src.types import GeomType

from mjx_quad import Config, ConfigError, body, evolution, rollout, rough_contact, terrain
from mjx_quad.mjx_import import mjx

from conftest import TINY

HALF = np.array([0.15, 0.07, 0.04])   # the torso box's half sizes (assets/quadruped.xml)
AT = (30, 40)                          # the grid point (column, row) under the box: x 2, y 0 m


@pytest.fixture(scope="module")
def setup():
    """The rough model, its torso and field geoms, and both colliders as jitted functions of
    (box centre, box rotation, heights)."""
    m = body.load_mj_model(terrain="rough")
    mx = mjx.put_model(m)
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in (terrain.NAME, "torso")]
    np.testing.assert_allclose(m.geom_size[ids[1]], HALF)
    key = FunctionKey((GeomType.HFIELD, GeomType.BOX), (0, -1), 3, (5, 5))
    own = collision_driver._COLLISION_FUNC[key.types]   # MJX's, or the dispatcher: MJX's here
    points = collider(ncon=4)(rough_contact.box_heightfield)
    native = mujoco.MjData(m)
    mujoco.mj_kinematics(m, native)      # the field's geom where it is
    d0 = mjx.put_data(m, native)

    def make(fn):
        @jax.jit
        def run(pos, mat, heights):
            m2 = mx.replace(hfield_data=terrain.hfield_data(heights))
            d = d0.replace(geom_xpos=d0.geom_xpos.at[ids[1]].set(pos),
                           geom_xmat=d0.geom_xmat.at[ids[1]].set(mat))
            return fn(m2, d, key, jnp.array([ids]))
        return run
    return make(own), make(points)


def grid_xy(c, r):
    return terrain.X_RANGE[0] + terrain.CELL * c, -terrain.HALF_WIDTH + terrain.CELL * r


def rot_z(yaw):
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]], np.float32)


def rot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], np.float32)


def flat():
    return np.zeros((terrain.NROW, terrain.NCOL), np.float32)


def test_box_sunk_into_flat_ground_touches_at_its_four_bottom_corners(setup):
    own, points = setup
    x, y = grid_xy(*AT)
    ground = flat()
    mat = rot_z(0.6)
    pos = np.array([x + 0.03, y + 0.02, HALF[2] - 0.004], np.float32)
    dist, where, frame = (np.asarray(a) for a in points(pos, mat, ground))
    assert dist.shape == (4,) and where.shape == (4, 3) and frame.shape == (4, 3, 3)
    np.testing.assert_allclose(dist, -0.004, atol=1e-5)
    np.testing.assert_allclose(frame[:, 0], np.tile([0, 0, 1.0], (4, 1)), atol=1e-5)
    corners = pos[:2] + (np.array([[a, b] for a in (-1, 1) for b in (-1, 1)]) * HALF[:2]) @ mat[:2, :2].T
    np.testing.assert_allclose(np.sort(where[:, :2], axis=0), np.sort(corners, axis=0), atol=1e-5)
    np.testing.assert_allclose(where[:, 2], -0.002, atol=1e-5)    # midway into the ground
    mjx_dist = np.asarray(own(pos, mat, ground)[0])
    assert mjx_dist.min() == pytest.approx(-0.004, abs=1e-5)     # MJX's own: the same depth
    lifted = pos + np.array([0, 0, 0.005], np.float32)
    assert np.all(np.asarray(points(lifted, mat, ground)[0]) > 0)   # clear of it: no contact
    assert np.all(np.asarray(own(lifted, mat, ground)[0]) > 0)


def test_on_a_slope_the_depth_and_normal_are_the_triangles(setup):
    """A box sunk 4 mm into a 0.1 slope, its bottom parallel to it: 4 contacts 4 mm deep along
    the slope's normal (not the vertical depth), as MJX's own collider has it."""
    own, points = setup
    x, y = grid_xy(*AT)
    h = np.tile(0.1 * (terrain.grid_x() - x), (terrain.NROW, 1)).astype(np.float32)
    a = np.arctan(0.1)
    mat = rot_y(-a) @ rot_z(0.3)
    normal = np.array([-np.sin(a), 0, np.cos(a)], np.float32)
    pos = np.array([x + 0.03, y, 0.1 * 0.03], np.float32) + normal * (HALF[2] - 0.004)
    dist, _, frame = (np.asarray(v) for v in points(pos, mat, h))
    np.testing.assert_allclose(dist, -0.004, atol=5e-6)
    np.testing.assert_allclose(frame[:, 0], np.tile(normal, (4, 1)), atol=1e-4)
    d2, _, f2 = (np.asarray(v) for v in own(pos, mat, h))
    np.testing.assert_allclose(f2[np.argmin(d2), 0], normal, atol=1e-3)


def test_contacts_are_those_within_1_mm_of_the_deepest(setup):
    """A box tilted so that one end is 3 mm deeper than the other (4 mm down against 1 mm):
    only points within 1 mm of the deepest are contacts (MJX's rule)."""
    _, points = setup
    x, y = grid_xy(*AT)
    pos = np.array([x, y, HALF[2] - 0.0025], np.float32)
    dist = np.asarray(points(pos, rot_y(0.003 / 0.3), flat())[0])
    inside = dist < 0
    assert dist.min() == pytest.approx(-0.004, abs=1e-5)
    assert inside.any() and dist[inside].max() <= dist.min() + 1e-3 + 1e-7, dist


def test_no_contact_off_the_field(setup):
    """A box over the field's edge at x = -1 m touches only where there is ground."""
    _, points = setup
    pos = np.array([terrain.X_RANGE[0] + 0.02, 0.0, HALF[2] - 0.004], np.float32)
    dist, where, _ = (np.asarray(v) for v in points(pos, np.eye(3, dtype=np.float32), flat()))
    assert (dist < 0).sum() >= 2 and np.all(where[dist < 0, 0] >= terrain.X_RANGE[0] - 1e-6)


@pytest.mark.parametrize("ahead, bump", [(0, 0.03), (2, 0.025)])
def test_a_bump_under_the_box_pushes_on_its_bottom(setup, ahead, bump):
    """A grid point up inside the box (1 cm under its centre, or 5 mm and 0.14 m ahead of it,
    1 cm from its front face), its corners and edges clear: one contact there, pushing it up."""
    own, points = setup
    h = flat()
    h[AT[1], AT[0] + ahead] = bump
    x, y = grid_xy(*AT)
    pos = np.array([x + 0.03 * ahead, y, 0.02 + HALF[2]], np.float32)
    dist, where, frame = (np.asarray(a) for a in points(pos, np.eye(3, dtype=np.float32), h))
    inside = dist < 0
    assert inside.sum() == 1, dist
    assert dist[inside][0] == pytest.approx(0.02 - bump, abs=1e-5)
    np.testing.assert_allclose(where[inside][0], [x + 0.1 * ahead, y, (0.02 + bump) / 2],
                               atol=1e-5)
    np.testing.assert_allclose(frame[inside][0, 0], [0, 0, 1.0], atol=1e-6)
    assert np.asarray(own(pos, np.eye(3, dtype=np.float32), h)[0]).min() == pytest.approx(
        0.02 - bump, abs=2e-3)                                # MJX's prisms: about as deep


def test_the_config_picks_the_collider_in_mjxs_collision_stage(setup):
    """MJX's whole collision stage, traced under `colliding(kind)`: the torso's contacts are
    MJX's own or the points', whichever was asked for (the dispatcher is in effect)."""
    m = body.load_mj_model(terrain="rough")
    h = np.asarray(terrain.heights(np.uint32(5), 0.04))
    terrain.lay(m, h)
    d = mujoco.MjData(m)
    d.qpos[:] = body.start_pose("walk")[0]
    d.qpos[:3] = [2.0, 0.3, HALF[2] + 0.01]       # the torso down on full-height bumps
    mujoco.mj_kinematics(m, d)
    mx, dx = mjx.put_model(m), mjx.put_data(m, d)
    torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "torso")
    pose = (d.geom_xpos[torso].astype(np.float32), d.geom_xmat[torso].reshape(3, 3).astype(np.float32),
            h.astype(np.float32))
    out = {}
    for kind, alone in zip(rough_contact.BOX_CONTACTS, setup):
        with rough_contact.colliding(box=kind):
            c = jax.jit(lambda a, b: collision_driver.collision(a, b))(mx, dx)._impl.contact
        mine = np.asarray(c.geom[:, 1] == torso)
        assert mine.sum() == 4
        out[kind] = np.asarray(c.dist)[mine]
        np.testing.assert_allclose(out[kind], np.asarray(alone(*pose)[0]), atol=1e-6)
    assert out["points"].min() < 0 and not np.allclose(out["mjx"], out["points"])


@pytest.mark.parametrize("field", ["box_contact", "limb_contact"])
def test_contact_settings_are_checked(field):
    with pytest.raises(ConfigError, match=field):
        Config(terrain="rough", **{field: "spheres"})
    with pytest.raises(ConfigError, match=f"{field}.*terrain='flat'"):
        Config(**{field: "points"})
    with pytest.raises(ConfigError, match=f"{field}.*impl='warp'"):
        Config(terrain="rough", impl="warp", **{field: "points"})
    a = Config(terrain="rough", **{field: "points"})
    assert evolution._program_config(a) != evolution._program_config(
        dataclasses.replace(a, **{field: "mjx"}))
    older = Config.from_dict({k: v for k, v in Config().to_dict().items() if k != field})
    assert getattr(older, field) == "mjx"      # a run saved before the field: MJX's own


def test_a_trial_whose_torso_stays_clear_is_the_same_to_the_bit():
    """Standing in the flat start zone the torso touches nothing, and the two collisions give
    the same trial to the bit (a contact that does not touch adds nothing to the physics)."""
    cfg = dataclasses.replace(TINY, terrain="rough", rough_height=0.04, trial_seconds=0.4)
    genomes = jnp.zeros((2, cfg.genome_size))
    pert = rollout.no_perturbation(2)
    out = {}
    for box in rough_contact.BOX_CONTACTS:
        c = dataclasses.replace(cfg, box_contact=box)
        mx = evolution._default_model(c)
        out[box] = rollout.simulate(c, mx, body.physics_from_config(c), genomes, pert).distance
    np.testing.assert_array_equal(out["mjx"], out["points"])


# ---- the limbs: spheres (head, feet) and capsules (shins) ---------------------------------------

@pytest.fixture(scope="module")
def limbs():
    """The height field of the rough model on given heights, and the sphere and capsule
    colliders on it as jitted functions of (centre, rotation, heights)."""
    from mujoco.mjx._src import mesh
    from mujoco.mjx._src.collision_types import GeomInfo
    m = body.load_mj_model(terrain="rough")
    mx = mjx.put_model(m)
    native = mujoco.MjData(m)
    mujoco.mj_kinematics(m, native)
    field = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, terrain.NAME)
    at = (jnp.asarray(native.geom_xpos[field]), jnp.asarray(native.geom_xmat[field].reshape(3, 3)))

    def make(fn, size, cells):
        @jax.jit
        def run(pos, mat, heights):
            h = mesh.hfield(mx.replace(hfield_data=terrain.hfield_data(heights)), 0)
            return fn(h.replace(pos=at[0], mat=at[1]), GeomInfo(pos, mat, jnp.asarray(size)), cells)
        return run
    foot, shin = (m.geom_size[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)] for n in
                  ("fl_foot", "fl_shin"))
    return (make(rough_contact.sphere_heightfield, foot, (2, 2)), foot[0],
            make(rough_contact.capsule_heightfield, shin, (2, 2)), shin[:2])


def test_a_foot_on_flat_ground_has_one_contact_under_it(limbs):
    sphere, r, _, _ = limbs
    x, y = grid_xy(*AT)
    centre = np.array([x + 0.03, y + 0.07, r - 0.002], np.float32)   # inside one triangle
    dist, where, frame = (np.asarray(a) for a in sphere(centre, np.eye(3, dtype=np.float32), flat()))
    assert dist.shape == (2,) and frame.shape == (2, 3, 3)
    assert dist[0] == pytest.approx(-0.002, abs=1e-6) and dist[1] == rough_contact.FAR
    np.testing.assert_allclose(frame[0, 0], [0, 0, 1.0], atol=1e-6)
    np.testing.assert_allclose(where[0], [centre[0], centre[1], -0.001], atol=1e-6)
    lifted = centre + np.array([0, 0, 0.003], np.float32)
    assert np.all(np.asarray(sphere(lifted, np.eye(3, dtype=np.float32), flat())[0]) > 0)


@pytest.mark.parametrize("where", ["diagonal", "grid line", "grid point"])
def test_a_foot_on_an_edge_of_flat_ground_has_one_contact(limbs, where):
    """On a cell's diagonal, a grid line or a grid point, every triangle there finds the same
    point and normal: that is one contact, not two."""
    sphere, r, _, _ = limbs
    x, y = grid_xy(*AT)
    off = {"diagonal": (0.04, 0.04), "grid line": (0.0, 0.04), "grid point": (0.0, 0.0)}[where]
    centre = np.array([x + off[0], y + off[1], r - 0.002], np.float32)
    dist = np.asarray(sphere(centre, np.eye(3, dtype=np.float32), flat())[0])
    assert dist[0] == pytest.approx(-0.002, abs=1e-6) and dist[1] == rough_contact.FAR


def test_a_foot_just_off_a_diagonal_is_pushed_up_only(limbs):
    """Sunk 0.3 mm, 0.1 mm from a diagonal: the neighbour triangle's edge point is nearly as
    close but under the centre's plane; only the upward contact counts. Lifted 0.5 mm: none."""
    sphere, r, _, _ = limbs
    x, y = grid_xy(*AT)
    e = 0.0001 / np.sqrt(2)
    for z, touching in ((r - 0.0003, True), (r + 0.0005, False)):
        centre = np.array([x + 0.05 - e, y + 0.05 + e, z], np.float32)
        dist, _, frame = (np.asarray(v) for v in sphere(centre, np.eye(3, dtype=np.float32),
                                                        flat()))
        assert dist[1] == rough_contact.FAR
        if touching:
            assert dist[0] < 0 and frame[0, 0, 2] > 0.999
        else:
            assert dist[0] > 0


def test_a_foot_in_a_crease_touches_both_sides(limbs):
    """A valley along y (the ground rising 0.2 either side of the grid line x = x0): a foot
    sunk into it touches both slopes, each along its own normal, at the same depth."""
    sphere, r, _, _ = limbs
    x, y = grid_xy(*AT)
    h = np.tile(0.2 * np.abs(terrain.grid_x() - x), (terrain.NROW, 1)).astype(np.float32)
    a = np.arctan(0.2)
    centre = np.array([x, y + 0.05, (r - 0.002) / np.cos(a)], np.float32)
    dist, _, frame = (np.asarray(v) for v in sphere(centre, np.eye(3, dtype=np.float32), h))
    np.testing.assert_allclose(dist, -0.002, atol=1e-5)
    normals = frame[:, 0]
    np.testing.assert_allclose(np.sort(normals[:, 0]), [-np.sin(a), np.sin(a)], atol=1e-5)
    np.testing.assert_allclose(normals[:, 2], np.cos(a), atol=1e-5)


def test_a_shin_lying_on_the_ground_touches_at_both_ends(limbs):
    _, _, capsule, (r, half) = limbs
    x, y = grid_xy(*AT)
    lying = rot_y(np.pi / 2) @ rot_z(0.0)        # its axis (local z) along x
    centre = np.array([x + 0.04, y + 0.03, r - 0.001], np.float32)
    dist, where, frame = (np.asarray(v) for v in capsule(centre, lying, flat()))
    np.testing.assert_allclose(dist, -0.001, atol=1e-6)
    np.testing.assert_allclose(np.sort(where[:, 0]), [centre[0] - half, centre[0] + half], atol=1e-6)
    np.testing.assert_allclose(frame[:, 0], np.tile([0, 0, 1.0], (2, 1)), atol=1e-6)
    upright = np.array([x + 0.04, y + 0.03, half + r - 0.001], np.float32)
    d2 = np.asarray(capsule(upright, np.eye(3, dtype=np.float32), flat())[0])
    assert d2.min() == pytest.approx(-0.001, abs=1e-6) and d2.max() > 0.05   # its top end clear


def test_limb_points_have_two_contacts_a_pair_in_the_data():
    """`mjx.make_data` inside `colliding(limbs="points")` (as `rollout.initial_data` makes it)
    has 2 contacts for each limb's pair, against MJX's 4: 22 contacts and 96 rows, not 40 and
    168 (the plane's: 17 and 76)."""
    mx = evolution._default_model(Config(terrain="rough"))
    sizes = {}
    for limbs in rough_contact.LIMB_CONTACTS:
        cfg = Config(terrain="rough", limb_contact=limbs)
        d = rollout.initial_data(cfg, mx, 1)
        sizes[limbs] = (d._impl.contact.dist.shape[0], d._impl.efc_J.shape[0])
    assert sizes == {"mjx": (40, 168), "points": (22, 96)}
    assert mjx.make_data(mx)._impl.contact.dist.shape[0] == 40   # outside: MJX's own again


def test_a_rough_trial_runs_with_the_limbs_by_points():
    cfg = dataclasses.replace(TINY, terrain="rough", rough_height=0.04, trial_seconds=0.3)
    pert = rollout.no_perturbation(2)
    out = {}
    for limbs in rough_contact.LIMB_CONTACTS:
        c = dataclasses.replace(cfg, limb_contact=limbs)
        mx = evolution._default_model(c)
        out[limbs] = np.asarray(rollout.simulate(c, mx, body.physics_from_config(c),
                                                 jnp.zeros((2, c.genome_size)), pert).distance)
    assert np.all(np.isfinite(out["points"])) and not np.array_equal(out["mjx"], out["points"])
