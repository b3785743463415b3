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


def test_debounce_fills_gaps_and_drops_blips():
    x = np.array([1, 1, 0, 1, 1, 1, 0, 0, 0, 0, 1, 0, 0, 0], bool)[:, None].repeat(4, 1)
    y = gait.debounce(x, 2)[:, 0].astype(int).tolist()
    assert y == [1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0]


def test_bad_shape():
    with pytest.raises(ValueError, match="shape"):
        classify(np.ones((10, 3), bool), DT)
