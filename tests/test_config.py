import dataclasses

import pytest
from hypothesis import given, settings, strategies as st

from mjx_quad import Config, ConfigError, preset


def test_paper_weight_counts():
    assert Config().num_weights == 64            # 6 inputs, 4 hidden, 2 outputs, 2 networks
    assert Config(inputs="full").num_weights == 180   # 13 inputs, 6 hidden
    assert Config(inputs="full").num_inputs == 13
    assert Config().num_inputs == 6
    assert Config().genome_size == 67
    assert Config(inputs="full").genome_size == 183


def test_paper_defaults():
    c = Config()
    assert (c.population, c.num_elites, c.trial_seconds, c.friction, c.task) == (30, 3, 10.0, 0.2, "walk")
    assert c.steps == 2000
    assert dataclasses.replace(c, inputs="full").hidden_size == 6


def test_other_symmetries_sizes():
    single = Config(symmetry="single")
    # bias once + the 5 leg inputs of each of 4 legs = 21 inputs, 8 outputs
    assert single.num_inputs == 21 and single.num_outputs == 8
    assert single.num_weights == 21 * 4 + 4 * 8
    shared = Config(symmetry="shared_outputs")
    assert shared.num_outputs == 4 and shared.num_networks == 1


@pytest.mark.parametrize("field,value", [
    ("population", 3), ("population", 0), ("elite_fraction", 1.0), ("elite_fraction", -0.1),
    ("trial_seconds", 0.0), ("trial_seconds", -1.0), ("generations", 0), ("friction", -0.1),
    ("pitch", 0.9), ("joint_strength", 0.0), ("inputs", "huge"), ("inputs", ("bias", "nose")),
    ("inputs", (["bias"],)),
    ("task", "run"), ("symmetry", "radial"), ("hidden", 0), ("trials", 0), ("mutation_rate", 1.5),
    ("init_period", (1.0, 0.5)), ("seed", -1), ("population", 2.5), ("friction", float("nan")),
    ("head_mass", 0.0), ("head_mass", 6.0), ("head_mass", float("inf")),
    ("leg_scale", 0.4), ("leg_scale", 2.5), ("leg_scale", "long"),
])
def test_invalid_values_name_the_field(field, value):
    kwargs = {field: value}
    if field == "population" and value == 3:
        kwargs["elite_fraction"] = 0.9   # 3 elites of 3
    with pytest.raises(ConfigError, match=field):
        Config(**kwargs)


def test_replace_validates_too():
    with pytest.raises(ConfigError, match="joint_strength"):
        dataclasses.replace(Config(), joint_strength=-1.0)


def test_round_trip_dict():
    c = Config(inputs=("bias", "oscillator", "hip_pos"), hidden=3, init_period=(0.5, 0.6))
    assert Config.from_dict(c.to_dict()) == c
    with pytest.raises(ConfigError, match="unknown"):
        Config.from_dict({"populaton": 30})


def test_presets_are_fresh_and_valid():
    assert preset("walk").perturbed and preset("walk").rescore_elites
    assert preset("paper") == Config() and not Config().perturbed
    with pytest.raises(ConfigError, match="preset"):
        preset("nope")


@settings(max_examples=60, deadline=None)
@given(population=st.integers(-5, 80), elite=st.floats(-0.5, 1.5), seconds=st.floats(-2, 30),
       friction=st.floats(-1, 3), pitch=st.floats(-1, 1), strength=st.floats(-1, 5))
def test_random_configs_accepted_iff_valid(population, elite, seconds, friction, pitch, strength):
    valid = (population >= 2 and 0 <= elite < 1 and round(elite * population) < population
             and seconds > 0 and round(seconds / 0.005) >= 1 and friction >= 0
             and -0.45 <= pitch <= 0.45 and strength > 0)
    kwargs = dict(population=population, elite_fraction=elite, trial_seconds=seconds,
                  friction=friction, pitch=pitch, joint_strength=strength)
    if valid:
        assert Config(**kwargs).population == population
    else:
        with pytest.raises(ConfigError):
            Config(**kwargs)
