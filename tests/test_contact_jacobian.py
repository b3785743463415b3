"""The contacts' Jacobians over only their bodies' dofs (`mjx_quad.contact_jacobian`, the
benchmark knob `MJX_QUAD_CONTACT_JACOBIAN=chains`): MJX's own rows to rounding, on flat and on
rough ground, and a whole step."""

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjx_quad import contact_jacobian as cj
from mjx_quad import rollout, rough_contact, solver_loop

from conftest import TINY, crashing_states, tumbled_states


def test_rows_are_mjx_rows_on_flat_and_rough_ground():
    """`slots` names the geoms of every contact MJX makes, in its order; the rows' J is MJX's to
    rounding (each nonzero of MJX's J inside the contact's chains); the other fields are
    MJX's own."""
    from mujoco import mjx
    assert cj.INSTALLED
    for cfg in (TINY, dataclasses.replace(TINY, terrain="rough", box_contact="points",
                                          limb_contact="points")):
        mx = rollout.make_mjx_model(cfg)
        with rough_contact.colliding_as(cfg):
            slots = cj.slots(mx)

            def both(s):
                d = mjx.forward(mx, s)
                c = d._impl.contact
                ids, mapped = cj._mapped(mx, d, 3)
                active = (c.dist[ids] - c.includemargin[ids]) < 0
                ours = cj.jacobian(mx, d, c.pos[ids], c.frame[ids], c.friction[ids], mapped)
                theirs = cj._PYRAMIDAL(mx, d, 3).J
                return c.geom, ours * jnp.repeat(active, 4)[:, None], theirs

            geoms, ours, theirs = (np.asarray(a) for a in jax.jit(jax.vmap(both))(
                tumbled_states(mx, 32, seed=2)))
        assert [tuple(g) for g in geoms[0]] == [s[1:] for s in slots], cfg.terrain
        assert (geoms == geoms[:1]).all()
        live = (theirs != 0).any((0, 2))
        assert live.mean() > 0.5, (cfg.terrain, live.mean())    # most contacts touched the floor
        err = np.abs(ours - theirs).max((1, 2)) / np.maximum(np.abs(theirs).max((1, 2)), 1e-30)
        assert err.max() < 1e-6, (cfg.terrain, err.max())
        assert not np.any(ours[theirs == 0] != 0)               # the zeros are exact zeros


def test_step_with_chains_is_mjx_step(monkeypatch):
    """A step from contact-rich states with the knob on: MJX's own to rounding (not to the bit),
    and a repeat that is exact; an unknown value is refused with the values it takes."""
    mx = rollout.make_mjx_model(TINY)
    states = crashing_states(mx, 8, seed=3)
    step = lambda: np.asarray(jax.jit(jax.vmap(
        lambda s: solver_loop.step(mx, s, False, "exact").qacc))(states))
    monkeypatch.setenv(cj.JACOBIAN_ENV, "mjx")
    plain = step()
    monkeypatch.setenv(cj.JACOBIAN_ENV, "chains")
    got = step()
    assert np.abs(plain).max() > 1.0
    err = (np.abs(got - plain).max(-1) / np.abs(plain).max(-1)).max()
    assert 0 < err < 1e-4, err                       # other code: rounding moved
    np.testing.assert_array_equal(step(), got)
    monkeypatch.delenv(cj.JACOBIAN_ENV)
    with solver_loop._state.set(lanes=True):
        assert cj.setting() == "mjx"                                  # this CPU's default
    monkeypatch.setenv(cj.JACOBIAN_ENV, "sparse")
    with pytest.raises(ValueError, match="mjx or chains"):
        cj.setting()


def test_unmapped_contacts_keep_mjx_rows(monkeypatch):
    """Elliptic cones, condim 4, a culled contact list and contacts that MJX's collision did not
    make (`mjx.put_data`'s, in MuJoCo's order) are left to MJX; disabled contacts have no slots."""
    from mujoco import mjx
    from mujoco.mjx._src import collision_driver, constraint
    mx = rollout.make_mjx_model(TINY)
    d = collision_driver.collision(mx, mjx.make_data(mx))
    assert cj._mapped(mx, d, 3) is not None and cj._mapped(mx, d, 4) is None
    assert cj._mapped(mx, mjx.make_data(mx), 3) is None         # not from MJX's collision
    elliptic = mx.replace(opt=mx.opt.replace(cone=mjx.ConeType.ELLIPTIC))
    assert cj._mapped(elliptic, d, 3) is None
    off = mx.replace(opt=mx.opt.replace(disableflags=mx.opt.disableflags
                                        | mjx.DisableBit.CONTACT))
    assert cj.slots(off) == []
    # three spheres stacked on the floor: MuJoCo's two contacts packed into MJX's six slots
    m = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><geom type="plane" size="2 2 .1"/>'
        '<body pos="0 0 0.04"><freejoint/><geom type="sphere" size=".05"/></body>'
        '<body pos="0.09 0 0.3"><freejoint/><geom type="sphere" size=".05"/></body>'
        '<body pos="0 0 0.13"><freejoint/><geom type="sphere" size=".05"/></body>'
        '</worldbody></mujoco>')
    data = mujoco.MjData(m)
    mujoco.mj_forward(m, data)
    small, packed = mjx.put_model(m), mjx.put_data(m, data)
    jac = {}
    for how in ("mjx", "chains"):
        monkeypatch.setenv(cj.JACOBIAN_ENV, how)
        jac[how] = np.asarray(jax.jit(lambda a: constraint.make_constraint(small, a)._impl.efc_J)(
            packed))
    assert np.abs(jac["mjx"]).max() > 0.5
    np.testing.assert_array_equal(jac["chains"], jac["mjx"])
    spec = mujoco.MjModel.from_xml_string(
        '<mujoco><custom><numeric name="max_contact_points" data="2"/></custom><worldbody>'
        '<geom type="plane" size="1 1 1"/><body pos="0 0 0.1"><freejoint/>'
        '<geom type="sphere" size="0.05"/></body></worldbody></mujoco>')
    assert cj.slots(mjx.put_model(spec)) is None
