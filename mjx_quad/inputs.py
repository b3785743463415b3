"""Named network inputs (paper: "Neural Network Architecture", the maximum input set).

An input is either a *body* input, seen the same way by every leg's network (bias, tilt, the
joint positions of all legs, ...), or a *leg* input, which each leg's network reads for its own leg
(its oscillator phase, its own hip and knee angle and velocity). With one network for the whole
robot (`symmetry="single"` or `"shared_outputs"`) the leg inputs of all four legs are concatenated.

Presets, whose weight counts match the paper exactly:
  full    13 inputs x 6 hidden x 2 outputs, two networks -> 180 weights
  minimal  6 inputs x 4 hidden x 2 outputs, two networks ->  64 weights
"""

from __future__ import annotations

# name -> (scope, width)
INPUTS: dict[str, tuple[str, int]] = {
    "bias": ("body", 1),
    "pitch_tilt": ("body", 1),     # front/rear tilt: forward axis against gravity's "up"
    "roll_tilt": ("body", 1),      # left/right tilt: lateral axis against "up"
    "height": ("body", 1),         # torso height above the floor (m)
    "joint_pos": ("body", 8),      # hip and knee angles of all four legs (FL, FR, RL, RR)
    "joint_vel": ("body", 8),      # their velocities, divided by max_joint_speed
    "limb_length": ("body", 1),    # thigh + shin (m)
    "friction": ("body", 1),       # floor friction coefficient
    "strength": ("body", 1),       # joint strength (N m)
    "oscillator": ("leg", 1),      # this leg's square wave, +1 / -1
    "hip_pos": ("leg", 1),         # own hip angle (rad)
    "knee_pos": ("leg", 1),        # own knee angle (rad)
    "hip_vel": ("leg", 1),         # own hip velocity / max_joint_speed
    "knee_vel": ("leg", 1),        # own knee velocity / max_joint_speed
    "steer": ("leg", 1),           # the trial's command (tasks "turn", "steer": +1 left, -1 right;
                                   # other tasks 0), signed by side: +command on the left legs,
                                   # -command on the right, so the copied networks can differ
}

PRESETS: dict[str, tuple[str, ...]] = {
    "full": ("bias", "oscillator", "joint_pos", "hip_vel", "knee_vel", "pitch_tilt"),
    "minimal": ("bias", "oscillator", "hip_pos", "knee_pos", "hip_vel", "knee_vel"),
}
PRESET_HIDDEN: dict[str, int] = {"full": 6, "minimal": 4}


def resolve(inputs: str | tuple[str, ...]) -> tuple[str, ...]:
    """Input names of a preset name or an explicit tuple; raises ValueError naming the problem."""
    if isinstance(inputs, str):
        if inputs not in PRESETS:
            raise ValueError(f"a preset in {sorted(PRESETS)} or a tuple of input names")
        return PRESETS[inputs]
    if not isinstance(inputs, tuple) or not inputs:
        raise ValueError(f"a preset in {sorted(PRESETS)} or a non-empty tuple of input names")
    if not all(isinstance(n, str) for n in inputs):
        raise ValueError("input names must be strings")
    unknown = [n for n in inputs if n not in INPUTS]
    if unknown:
        raise ValueError(f"unknown input name(s) {unknown}; known: {sorted(INPUTS)}")
    if len(set(inputs)) != len(inputs):
        raise ValueError("input names must not repeat")
    return inputs


def num_inputs(names: tuple[str, ...], symmetry: str) -> int:
    """Width of one network's input vector."""
    body = sum(INPUTS[n][1] for n in names if INPUTS[n][0] == "body")
    leg = sum(INPUTS[n][1] for n in names if INPUTS[n][0] == "leg")
    return body + (leg if symmetry == "two_networks" else 4 * leg)
