import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad import Config, policy


def controller(period=1.0, lr=0.25, fr=0.5, cfg=Config(), seed=0):
    g = np.random.default_rng(seed).uniform(-1, 1, cfg.genome_size).astype(np.float32)
    g[cfg.num_weights:] = [period, lr, fr]
    return g, policy.decode(cfg, jnp.asarray(g))


def test_oscillator_square_wave_and_leg_offsets():
    _, c = controller(period=1.0, lr=0.25, fr=0.5)
    t = np.arange(0, 2, 0.005)
    waves = np.stack([np.asarray(policy.oscillator(jnp.float32(x), c)) for x in t])  # (T, 4)
    assert set(np.unique(waves)) == {-1.0, 1.0}
    # equal halves: +1 for half the time on every leg
    np.testing.assert_allclose((waves > 0).mean(axis=0), 0.5, atol=0.01)
    # FL is bare: +1 on [0, 0.5), -1 on [0.5, 1)
    assert waves[t < 0.49, 0].min() == 1 and waves[(t > 0.51) & (t < 0.99), 0].max() == -1
    # FR leads by lr (0.25 period), RL by fr (0.5), RR by lr + fr (0.75)
    for leg, off in ((1, 0.25), (2, 0.5), (3, 0.75)):
        shift = int(round(off / 0.005))
        np.testing.assert_array_equal(waves[:200, leg], waves[shift:shift + 200, 0])


def test_genome_layout_round_trip():
    cfg = Config(inputs="full")
    g, c = controller(cfg=cfg)
    assert c.w_in.shape == (2, 13, 6) and c.w_out.shape == (2, 6, 2)
    flat = np.concatenate([np.concatenate([c.w_in[i].ravel(), c.w_out[i].ravel()]) for i in range(2)])
    np.testing.assert_array_equal(flat, g[:180])
    assert policy.output_weight_mask(cfg).sum() == 2 * 6 * 2


def _outputs(cfg, g, x):
    c = policy.decode(cfg, jnp.asarray(g))
    return np.asarray(policy.act(cfg, c, jnp.asarray(x))[0]).reshape(4, 2)


def test_phenotype_copies_front_and_rear_networks():
    cfg = Config()
    g, _ = controller(cfg=cfg)
    x = np.tile(np.random.default_rng(1).normal(size=(1, cfg.num_inputs)), (4, 1))
    out = _outputs(cfg, g, x)
    np.testing.assert_array_equal(out[0], out[1])       # same input -> FL == FR (front net)
    np.testing.assert_array_equal(out[2], out[3])       # RL == RR (rear net)
    assert not np.allclose(out[0], out[2])              # front and rear nets differ
    g2 = g.copy()
    g2[32:64] += 0.5                                    # change only the rear network
    out2 = _outputs(cfg, g2, x)
    np.testing.assert_array_equal(out2[:2], out[:2])
    assert not np.allclose(out2[2:], out[2:])
    x2 = x.copy(); x2[1, 1] = -x2[1, 1] + 0.3           # each leg its own inputs
    assert not np.allclose(_outputs(cfg, g, x2)[1], out[1])


def test_shared_outputs_feed_both_legs_of_a_pair():
    cfg = Config(symmetry="shared_outputs")
    g, c = controller(cfg=cfg)
    x = np.random.default_rng(2).normal(size=(1, cfg.num_inputs))
    u, raw, _ = policy.act(cfg, c, jnp.asarray(x))
    u = np.asarray(u).reshape(4, 2)
    np.testing.assert_array_equal(u[0], u[1])
    np.testing.assert_array_equal(u[2], u[3])
    assert raw.shape == (4,)


@pytest.mark.parametrize("symmetry", ["two_networks", "single", "shared_outputs"])
def test_control_in_speed_range(symmetry):
    cfg = Config(symmetry=symmetry, inputs="full" if symmetry == "two_networks" else "minimal")
    g, c = controller(cfg=cfg)
    qpos = np.zeros(15, np.float32); qpos[3] = 1; qpos[2] = 0.2
    u, _ = policy.control(cfg, c, 0.3, jnp.asarray(qpos), jnp.zeros(14),
                          jnp.array([0, 0, -9.81]), jnp.float32(0.2), jnp.float32(1.0))
    assert u.shape == (8,) and np.all(np.abs(np.asarray(u)) <= cfg.max_joint_speed)


def test_tilt_sensor_reads_gravity():
    # nose up by 0.2 rad: the forward axis points up, pitch_tilt = sin(0.2) > 0
    a = 0.2
    quat = np.array([np.cos(-a / 2), 0, np.sin(-a / 2), 0])   # rotation about y by -a = nose up
    qpos = np.zeros(15, np.float32); qpos[3:7] = quat
    cfg = Config(inputs=("bias", "pitch_tilt", "roll_tilt"))
    s = policy.sense(cfg, jnp.asarray(qpos), jnp.zeros(14), jnp.array([0., 0., -9.81]),
                     jnp.ones(4), 0.2, 1.0)
    np.testing.assert_allclose(np.asarray(s.up[:2]), [np.sin(a), 0.0], atol=1e-6)


@pytest.mark.parametrize("symmetry", ["two_networks", "single", "shared_outputs"])
def test_networks_are_tanh_matrix_products_per_leg(symmetry):
    """The fused elementwise layers compute each leg's tanh(tanh(x W_in) W_out), with FL and FR
    on the front network and RL and RR on the rear one (checked against float64 matmuls)."""
    cfg = Config(symmetry=symmetry, inputs="full" if symmetry == "two_networks" else "minimal")
    g, c = controller(cfg=cfg, seed=3)
    rows = 4 if symmetry == "two_networks" else 1
    x = np.random.default_rng(4).normal(size=(rows, cfg.num_inputs))
    _, out, _ = policy.act(cfg, c, jnp.asarray(x, jnp.float32))
    w_in, w_out = np.asarray(c.w_in, np.float64), np.asarray(c.w_out, np.float64)
    nets = policy.LEG_NET if symmetry == "two_networks" else [0]
    want = np.stack([np.tanh(np.tanh(x[r] @ w_in[n]) @ w_out[n]) for r, n in enumerate(nets)])
    np.testing.assert_allclose(np.asarray(out).reshape(want.shape), want, atol=2e-6)
