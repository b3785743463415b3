"""Morphology (the paper's future work): the head's mass and the legs' length, `Config.head_mass`
and `Config.leg_scale`."""

import dataclasses
from pathlib import Path

import jax
import mujoco
import numpy as np
import pytest

from mjx_quad import Config, ConfigError, Result, analysis, body, replay, rollout

WALKER = Path(__file__).parents[1] / "examples" / "walk-h100-seed3"
DERIVED = ("body_mass", "body_inertia", "body_ipos", "body_iquat", "body_subtreemass",
           "body_invweight0", "dof_invweight0")


def test_head_mass_reshapes_the_torso_as_the_compiler_would():
    """The asset's own mass gives the asset's model bit for bit; a heavier head adds its mass to
    the torso, moves the torso's centre of mass forward and changes the constants MuJoCo derives
    from the masses (on rough ground too); a model of one's own is refused."""
    asset, same, heavy = (body.load_mj_model(head_mass=h) for h in (None, 0.5, 1.0))
    for f in DERIVED:
        np.testing.assert_array_equal(getattr(same, f), getattr(asset, f), err_msg=f)
    t = mujoco.mj_name2id(asset, mujoco.mjtObj.mjOBJ_BODY, body.ROOT_BODY)
    assert heavy.body_mass[t] == pytest.approx(asset.body_mass[t] + 0.5)
    assert heavy.body_subtreemass[t] == pytest.approx(asset.body_subtreemass[t] + 0.5)
    assert heavy.body_ipos[t, 0] > asset.body_ipos[t, 0] + 0.02     # towards the head
    assert not np.allclose(heavy.dof_invweight0, asset.dof_invweight0)
    rough = body.load_mj_model(terrain="rough", head_mass=1.0)
    np.testing.assert_array_equal(rough.body_mass, heavy.body_mass)
    assert body.has_rough_ground(rough)
    with pytest.raises(ConfigError, match="head_mass"):
        rollout.make_mjx_model(Config(head_mass=1.0), asset)


def test_engines_agree_on_the_walker_with_a_heavier_head():
    """Native and MJX over the same 16 perturbed re-trials of the evolved walker given a head of
    1 kg: they agree, and the heavy head stops the walker that evolved for 0.5 kg (both engines
    under half its distance with the asset's head), so an engine that ignored the mass would
    disagree."""
    r = Result.load(WALKER)
    cfg = dataclasses.replace(r.config, head_mass=1.0)
    pert = analysis.perturbations(jax.random.PRNGKey(5), replay.MJX_BATCH, r.config.retrial_angle)
    s = analysis.engine_summaries(cfg, r.best_genome, pert)
    assert s["mjx"]["unstable"] == 0 and analysis.agree(s["native"], s["mjx"]), s
    own = analysis.summarize(*replay.distances(r.config, r.best_genome, pert, engine="native"))
    assert max(s["native"]["mean"], s["mjx"]["mean"]) < 0.5 * own["mean"], (s, own)


def _feet_bottoms(m: mujoco.MjModel, qpos: np.ndarray) -> np.ndarray:
    """(4,) the heights of the feet's (spheres') lowest points in a pose; in both start poses the
    feet are the legs' lowest points."""
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_forward(m, d)
    feet = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f) for f in body.FEET]
    return d.geom_xpos[feet, 2] - m.geom_size[feet, 0]


def test_leg_scale_lengthens_the_legs_and_starts_them_on_the_floor():
    """A scale of 1 gives the asset's model bit for bit and the asset's start poses; longer legs
    move the knee and foot down, weigh their segments' share more, raise the standing torso so
    the feet start on the floor, keep the folded pose's clearance, and lengthen the limb-length
    input; a model of one's own is refused."""
    asset, same = body.load_mj_model(), body.load_mj_model(leg_scale=1.0)
    for f in DERIVED + ("body_pos", "geom_pos", "geom_size", "geom_quat"):
        np.testing.assert_array_equal(getattr(same, f), getattr(asset, f), err_msg=f)
    for task in ("walk", "stand"):
        np.testing.assert_array_equal(body.start_pose(task, None)[0], body.start_pose(task)[0])
    clearance = _feet_bottoms(asset, body.start_pose("stand")[0])
    assert np.all(clearance > 0.002), clearance
    for k in (0.5, 1.5, 2.0):
        m = body.load_mj_model(leg_scale=k)
        shin = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "fl_shin")
        assert m.body_pos[shin, 2] == pytest.approx(k * asset.body_pos[shin, 2])
        legs = 4 * (0.08 + 0.05)                       # the asset's thighs and shins (kg)
        assert m.body_subtreemass[1] == pytest.approx(asset.body_subtreemass[1] + (k - 1) * legs)
        np.testing.assert_allclose(_feet_bottoms(m, body.start_pose("walk", k)[0]), 0.0,
                                   atol=1e-9)
        np.testing.assert_allclose(_feet_bottoms(m, body.start_pose("stand", k)[0]), clearance,
                                   atol=1e-9)
        assert body.limb_length(k) == pytest.approx(k * body.LIMB_LENGTH)
    with pytest.raises(ConfigError, match="leg_scale"):
        rollout.make_mjx_model(Config(leg_scale=1.5), asset)


def test_engines_agree_on_the_walker_with_longer_legs():
    """Native and MJX over the same 16 perturbed re-trials of the evolved walker on legs 1.25
    times as long: they agree and neither is unstable, and the longer legs change the walk (the
    mean differs from the walker's own by more than its spread allows), so an engine that kept
    the asset's legs would disagree."""
    r = Result.load(WALKER)
    cfg = dataclasses.replace(r.config, leg_scale=1.25)
    pert = analysis.perturbations(jax.random.PRNGKey(5), replay.MJX_BATCH, r.config.retrial_angle)
    s = analysis.engine_summaries(cfg, r.best_genome, pert)
    assert s["mjx"]["unstable"] == s["native"]["unstable"] == 0, s
    assert analysis.agree(s["native"], s["mjx"]), s
    own = analysis.summarize(*replay.distances(r.config, r.best_genome, pert, engine="native"))
    assert not analysis.agree(own, s["native"]), (s, own)
