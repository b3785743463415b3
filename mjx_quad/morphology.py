"""Co-evolved legs (beyond the paper; its future work's morphology): `Config.leg_choices`.

A genome ends with one more gene, g in [0, K - 1] for K choices, and its robot's legs are
`leg_choices[round(g)]` times the asset's (as `Config.leg_scale` makes them for a whole run).
The gene starts with each choice equally likely (uniform over [-0.5, K - 0.5], clipped to the
range [0, K - 1]: uniform over the range itself would give the two end choices, which round from
half-width intervals, half the share of the others), mutates with the others' probability by
N(0, mutation_scale) x (K - 1) / 4, and is clipped to the range (`ga`).

Each choice is a body MuJoCo compiles (`body.load_for` with that leg_scale: masses, inertias,
the constraints' weights, all as the compiler derives them), so a robot steps the physics of a
run with that fixed leg_scale (to rounding: about 1e-8 m apart after 0.3 s;
tests/test_coevolve.py). MJX steps the whole batch at once: the model arrays that the legs'
length changes (about 20 of the model's 124, each a few floats) are stacked over the choices
and each robot takes its own (`body_of`); the start pose, the stand task's heights and the
`limb_length` input follow, from the same table. Everywhere after evolution (replays on either
engine, analysis, videos) a genome is `fixed`: its config's leg_scale set to its choice and the
gene dropped.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


def gene_top(cfg) -> int:
    """The top of the legs' gene's range [0, K - 1]."""
    return len(cfg.leg_choices) - 1


def level(cfg, genome):
    """The choice index a genome's (or a batch of genomes') legs' gene selects (jnp or numpy)."""
    xp = jnp if isinstance(genome, jax.Array) else np
    g = genome[..., cfg.controller_size]
    return xp.clip(xp.round(g), 0, gene_top(cfg)).astype(xp.int32)


def choice(cfg, genome) -> float:
    """The leg scale one genome chose."""
    return float(cfg.leg_choices[int(level(cfg, np.asarray(genome, np.float32)))])


def share_key(scale: float) -> str:
    """The history column of the population's share on legs `scale` (`shares`)."""
    return f"legs_share_{scale:g}"


def shares(cfg, genomes) -> dict:
    """The share of a population (pop, G) on each choice's legs: {share_key(scale): share}, for
    each generation's history (jnp inside the GA's program, or numpy)."""
    lv = level(cfg, genomes)
    xp = jnp if isinstance(lv, jax.Array) else np
    return {share_key(k): xp.mean((lv == i).astype(xp.float32))
            for i, k in enumerate(cfg.leg_choices)}


def shares_by_generation(cfg, history) -> np.ndarray | None:
    """(generations, K) the population's share on each choice, generation by generation; None
    for a history without them (no co-evolved legs, or a run saved before they were kept)."""
    keys = [share_key(k) for k in cfg.leg_choices or ()]
    if not keys or any(k not in history for k in keys):
        return None
    return np.stack([np.asarray(history[k], np.float64) for k in keys], axis=1)


def fixed(cfg, genome):
    """(cfg, genome) with the legs' gene resolved: the config of a run with the genome's legs as
    a fixed leg_scale, and the controller's genes. Unchanged without `leg_choices`."""
    if cfg.leg_choices is None:
        return cfg, genome
    scale = choice(cfg, genome)
    return (dataclasses.replace(cfg, leg_choices=None, leg_scale=scale),
            np.asarray(genome, np.float32)[..., :cfg.controller_size])


def choice_configs(cfg) -> list:
    """The config of each choice: `cfg` with that fixed leg_scale."""
    return [dataclasses.replace(cfg, leg_choices=None, leg_scale=float(k))
            for k in cfg.leg_choices]


class _Table(NamedTuple):
    """What differs between the choices, stacked over them (K, ...)."""

    at: tuple[int, ...]             # positions of the MJX model leaves the legs change
    stacked: tuple[np.ndarray, ...]  # those leaves, one (K, ...) array each
    qpos: np.ndarray                # (K, 15) the task's start qpos
    low: np.ndarray                 # (K,) the stand task's folded torso height
    high: np.ndarray                # (K,) and its standing one
    limb: np.ndarray                # (K,) the `limb_length` input


@functools.lru_cache(maxsize=8)
def _table(cfg) -> _Table:
    """The choices' `_Table`, built eagerly even when first asked for inside a trace."""
    with jax.ensure_compile_time_eval():
        return _build_table(cfg)


def _build_table(cfg):
    from mjx_quad import body, rollout
    cfgs = choice_configs(cfg)
    models = [rollout.make_mjx_model(c) for c in cfgs]
    # a static (numpy) field the legs change, used only to collide with a height field (which
    # the flat floor has not, and `Config` refuses rough ground with co-evolved legs)
    static = "_impl.geom_rbound_hfield"
    if hasattr(models[0]._impl, "geom_rbound_hfield"):
        models = [m.tree_replace({static: models[0]._impl.geom_rbound_hfield}) for m in models]
    flat = [jax.tree.flatten(m) for m in models]
    tree = flat[0][1]
    if any(t != tree for _, t in flat):
        raise ValueError("the leg choices' MJX models differ in a static field (this MJX "
                         "keeps more of the model as constants): co-evolved legs cannot run")
    leaves = [leaves for leaves, _ in flat]
    at = [i for i, x in enumerate(leaves[0]) if isinstance(x, jax.Array)
          and any(not np.array_equal(np.asarray(x), np.asarray(ls[i])) for ls in leaves[1:])]
    stacked = [np.stack([np.asarray(ls[i]) for ls in leaves]) for i in at]
    per = lambda f: np.array([f(c.leg_scale) for c in cfgs], np.float32)
    return _Table(at=tuple(at), stacked=tuple(stacked),
                  qpos=np.stack([body.start_pose(cfg.task, c.leg_scale)[0] for c in cfgs]
                                ).astype(np.float32),
                  low=per(body.folded_height), high=per(body.stand_height),
                  limb=per(body.limb_length))


def body_of(cfg, mx, lvl):
    """One robot's MJX model: `mx` (any choice's, configured as `rollout.make_mjx_model` makes
    them) with the leaves that the legs change taken from choice `lvl` (a traced int)."""
    t = _table(cfg)
    leaves, tree = jax.tree.flatten(mx)
    for i, table in zip(t.at, t.stacked):
        leaves[i] = jnp.asarray(table)[lvl].astype(leaves[i].dtype)
    return jax.tree.unflatten(tree, leaves)


def start_qpos(cfg, lvl):
    """(15,) the task's start qpos for choice `lvl` (traced)."""
    return jnp.asarray(_table(cfg).qpos)[lvl]


def stand_heights(cfg, lvl):
    """The stand task's (folded, standing) torso heights for choice `lvl` (traced)."""
    t = _table(cfg)
    return jnp.asarray(t.low)[lvl], jnp.asarray(t.high)[lvl]


def limb_length(cfg, lvl):
    """The `limb_length` input for choice `lvl` (traced)."""
    return jnp.asarray(_table(cfg).limb)[lvl]
