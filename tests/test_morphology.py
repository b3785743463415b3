"""Morphology (the paper's future work): the head's mass, `Config.head_mass`."""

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
    s = {e: analysis.summarize(*replay.distances(cfg, r.best_genome, pert, engine=e))
         for e in replay.ENGINES}
    assert s["mjx"]["unstable"] == 0 and analysis.agree(s["native"], s["mjx"]), s
    own = analysis.summarize(*replay.distances(r.config, r.best_genome, pert, engine="native"))
    assert max(s["native"]["mean"], s["mjx"]["mean"]) < 0.5 * own["mean"], (s, own)
