from pathlib import Path

import numpy as np
import pytest

from mjx_quad import gait
from mjx_quad.gait import PATTERNS, classify, synthetic_contacts

DT = 0.005


@pytest.mark.parametrize("name,duty", [("walk", 0.7), ("trot", 0.45), ("pace", 0.5),
                                       ("bound", 0.35), ("pronk", 0.3), ("gallop", 0.3)])
def test_canonical_patterns(name, duty):
    g = classify(synthetic_contacts(PATTERNS[name], duty=duty, period=0.6), DT)
    assert g.name == name, g.describe()
    assert g.period == pytest.approx(0.6, abs=DT)
    np.testing.assert_allclose(g.duty, duty, atol=0.02)
    assert g.regularity > 0.99


@pytest.mark.parametrize("name,duty", [("walk", 0.92), ("trot", 0.9), ("pace", 0.9),
                                       ("bound", 0.08), ("gallop", 0.08)])
def test_extreme_duty_factors(name, duty):
    """Swings (or stances) shorter than the stride-scale cleaning's gap are still steps: at duty
    0.9 these were 'stand', at 0.08 'none'."""
    g = classify(synthetic_contacts(PATTERNS[name], duty=duty, period=0.6), DT)
    assert g.name == name, g.describe()
    np.testing.assert_allclose(g.duty, duty, atol=0.02)


def test_amble_is_a_four_beat_walk_with_short_stance():
    c = synthetic_contacts(PATTERNS["walk"], duty=0.4, period=0.5)
    assert classify(c, DT).name == "amble"
    # the diagonal-sequence walk is a four-beat gait as well
    assert classify(synthetic_contacts((0, 0.5, 0.25, 0.75), duty=0.7), DT).name == "walk"


def test_near_pace_and_rotary_gallop():
    # an amble close to a pace (the paper: "many of the emergent amble gaits were almost pace")
    assert classify(synthetic_contacts((0, 0.5, 0.08, 0.58), 0.6), DT).name == "pace"
    assert classify(synthetic_contacts((0, 0.5, 0.2, 0.7), 0.6), DT).name == "walk"
    assert classify(synthetic_contacts((0, 0.12, 0.62, 0.5), 0.3), DT).name == "gallop"
    # half-bound: rear legs together, front legs split
    assert classify(synthetic_contacts((0, 0.15, 0.5, 0.5), 0.3), DT).name == "gallop"


def test_phases_are_recovered_under_jitter():
    rng = np.random.default_rng(0)
    c = synthetic_contacts(PATTERNS["walk"], duty=0.65, period=0.8, seconds=20)
    flip = rng.random(c.shape) < 0.01            # contact noise: single-record blips
    g = classify(c ^ flip, DT)
    assert g.name == "walk"
    np.testing.assert_allclose(g.phase, PATTERNS["walk"], atol=0.02)


def chatter(c: np.ndarray, seed: int = 0) -> np.ndarray:
    """Simulated-contact noise: each stance broken by many 1-6 record gaps (5-30 ms), and a
    stray 3-record tap in the middle of some swings."""
    rng = np.random.default_rng(seed)
    gaps = np.zeros_like(c)
    for start in np.flatnonzero(rng.random(len(c)) < 0.06):
        gaps[start:start + rng.integers(1, 7)] = rng.random(4) < 0.5
    taps = np.zeros_like(c)
    for j in range(4):
        starts, lengths, vals = gait._runs(c[:, j])
        for s, n in zip(starts[~vals], lengths[~vals]):
            if rng.random() < 0.3:
                taps[s + n // 2:s + n // 2 + 3, j] = True
    return (c & ~gaps) | taps


@pytest.mark.parametrize("name,duty", [("walk", 0.7), ("trot", 0.45), ("pace", 0.5),
                                       ("bound", 0.35), ("pronk", 0.3), ("gallop", 0.3)])
def test_chattering_contacts_classify_like_clean_ones(name, duty):
    clean = synthetic_contacts(PATTERNS[name], duty=duty, period=0.6)
    noisy = chatter(clean)
    # the 20 ms debounce alone is defeated by the chatter
    assert classify(noisy, DT, merge_gap=0, min_stance=0).name == "irregular"
    assert gait.stride_period(noisy, DT) == pytest.approx(0.6, abs=2 * DT)
    g = classify(noisy, DT)
    assert g.name == classify(clean, DT).name == name, g.describe()
    assert g.period == pytest.approx(0.6, abs=2 * DT)
    np.testing.assert_allclose(g.phase, PATTERNS[name], atol=0.03)


def test_example_walker_is_periodic():
    """The evolved walker of examples/ (front feet in antiphase, rear legs stepping on their
    shins, chattering contacts) walks with a clear ~0.7 s stride."""
    from mjx_quad import Result, replay
    r = Result.load(Path(__file__).parents[1] / "examples" / "walk-h100-seed3")
    tr = replay.replay(r.config, r.best_genome, engine="native")
    for contacts in (tr.contacts, tr.contacts | tr.shin_contacts):
        g = classify(contacts, DT)
        assert g.name not in ("irregular", "none"), g.describe()
        assert 0.5 <= g.period <= 0.8, g.describe()
        assert abs(g.phase[gait.FR] - 0.5) < 0.1, g.describe()     # front feet in antiphase


def test_stand_none_and_irregular():
    t = int(10 / DT)
    assert classify(np.ones((t, 4), bool), DT).name == "stand"
    assert classify(np.zeros((t, 4), bool), DT).name == "none"
    rng = np.random.default_rng(1)
    noise = np.repeat(rng.random((t // 20, 4)) < 0.5, 20, axis=0)   # random 0.1 s contacts
    assert classify(noise, DT).name == "irregular"
    # legs at different rhythms
    fast = synthetic_contacts(PATTERNS["trot"], 0.5, period=0.4)
    slow = synthetic_contacts(PATTERNS["trot"], 0.5, period=0.7)
    assert classify(np.c_[fast[:, :2], slow[:, 2:]], DT).name == "irregular"
    # wheelbarrow: front feet planted, only the hind legs step
    wb = synthetic_contacts(PATTERNS["pace"], 0.5)
    wb[:, :2] = True
    g = classify(wb, DT)
    assert g.name == "irregular" and g.stepping == (False, False, True, True)


def test_too_few_strides_is_few_steps_and_a_low_torso_is_lying():
    """A short record of a real gait is "few_steps", not "stand" or "none"; four planted feet
    under a torso on the floor are "lying"; an empty record is a clear error."""
    for name, duty in (("walk", 0.75), ("trot", 0.4)):
        g = classify(synthetic_contacts(PATTERNS[name], duty, seconds=1.5), DT)
        assert g.name == "few_steps" and "fewer than 3 strides" in g.describe()
    t = int(4 / DT)
    planted = np.ones((t, 4), bool)
    assert classify(planted, DT, torso_height=np.full(t, 0.04)).name == "lying"
    assert classify(planted, DT, torso_height=np.full(t, 0.2)).name == "stand"
    with pytest.raises(ValueError, match="too short"):
        classify(np.zeros((0, 4), bool), DT)


def test_debounce_fills_gaps_and_drops_blips():
    x = np.array([1, 1, 0, 1, 1, 1, 0, 0, 0, 0, 1, 0, 0, 0], bool)[:, None].repeat(4, 1)
    y = gait.debounce(x, 2)[:, 0].astype(int).tolist()
    assert y == [1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0]


def test_bad_shape():
    with pytest.raises(ValueError, match="shape"):
        classify(np.ones((10, 3), bool), DT)
