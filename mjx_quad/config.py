"""Run configuration: a frozen, validated dataclass with the paper's defaults.

Paper sections "Genetic Algorithm" and "Neural Network Architecture": population 30, 10% elitism,
10 s trials, floor friction 0.2, the 6-input/4-hidden network. Everything that changes array shapes
(population, network sizes, trial length, task) is static here; the numbers a sweep may vary
(friction, pitch, strength, mutation) are copied into `Params` pytrees by `ga.params_from_config`
and `body.physics_from_config`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from mjx_quad import inputs as inputs_lib
from mjx_quad.errors import ConfigError, MissingPackageError  # noqa: F401  (raised from here)

TASKS = ("walk", "stand", "turn", "steer")
STEERED = ("turn", "steer")   # the tasks whose trials carry a left/right command (`steer` input)
SYMMETRIES = ("two_networks", "single", "shared_outputs")
RHYTHMS = ("square", "neural")
# the three genes after the weights, by rhythm: the oscillator's, or the neural CPG's
RHYTHM_GENES = {"square": ("period", "lr_offset", "fr_offset"), "neural": ("tau", "w_lr", "w_fr")}
INIT_TAU = (0.05, 0.2)      # Config.init_tau's default (s)
TAU_BOUNDS = (0.02, 2.0)    # Config.tau_bounds' default (s)
TAU_MIN = 0.01              # s: tau_bounds' floor, two time steps, where Euler's leak stays stable
IMPLS = ("jax", "warp")
LINE_SEARCHES = ("zoom", "exact")
CARPET_FRICTION = 0.6       # Config.carpet_friction's default
TERRAINS = ("flat", "rough")
BOX_CONTACTS = ("mjx", "points")   # Config.box_contact's choices (mjx_quad.rough_contact)
LIMB_CONTACTS = ("mjx", "points")  # Config.limb_contact's choices (mjx_quad.rough_contact)
ROUGH_HEIGHT = 0.02         # Config.rough_height's default (m)
BEARING = math.pi / 4       # Config.bearing's default (rad)
HEAD_MAX = 5.0              # kg, twice the whole robot's 2.35 kg: a bound on head_mass
LEG_SCALE_RANGE = (0.5, 2.0)   # leg_scale's bounds: limbs of 0.09 to 0.36 m (the asset's 0.18)
ROUGH_MAX = 0.1             # its largest value: the height field's elevation scale (terrain.py)
PITCH_RANGE = (-0.45, 0.45)  # supported slopes (rise over run); the paper used -0.3 .. 0.2


def _fail(field: str, value: Any, allowed: str) -> None:
    raise ConfigError(f"Config.{field}={value!r} is invalid: {allowed}")


@dataclasses.dataclass(frozen=True)
class Config:
    """One evolutionary run. Defaults follow the paper; `dataclasses.replace` makes variants."""

    # genetic algorithm
    population: int = 30
    elite_fraction: float = 0.1          # top 10%: the top 3 of 30 pass unchanged
    generations: int = 100
    seed: int = 0
    mutation_rate: float = 0.2           # probability that a gene is mutated
    mutation_scale: float = 0.2          # std of the Gaussian added to a mutated weight
    init_weight_scale: float = 1.0       # input->hidden weights start uniform in +-this
    init_output_scale: float = 0.1       # hidden->output weights start small (the paper's fix)
    init_period: tuple[float, float] = (0.4, 1.2)   # seconds, uniform
    period_bounds: tuple[float, float] = (0.1, 4.0)  # mutation keeps the period inside
    # trial
    task: str = "walk"                   # "walk", "stand", "turn" or "steer": turn, or walk
                                         # towards `bearing`, as the trial's command asks (+1
                                         # left, -1 right; alternate trials) (future work)
    bearing: float = BEARING             # rad, task "steer": walk towards this angle left or
                                         # right of the start heading (pi/4)
    facing: bool = False                 # task "steer": scale the progress by how squarely the
                                         # torso faced the bearing, on average (rollout)
    trial_seconds: float = 10.0
    trials: int = 1                      # perturbed trials a genome; fitness is their mean
    perturb_angle: float = 0.0           # std of initial joint-angle noise (rad)
    perturb_velocity: float = 0.0        # std of initial joint-velocity noise (rad/s)
    perturb_friction: float = 0.0        # relative std of per-trial floor friction noise
    retrials: int = 16                   # perturbed re-trials of the final best (fragility)
    retrial_angle: float = 0.01          # their perturbation (rad, rad/s)
    # controller
    inputs: str | tuple[str, ...] = "minimal"
    hidden: int | None = None            # None: the preset's size (4 minimal, 6 full)
    symmetry: str = "two_networks"
    rhythm: str = "square"               # "square": the paper's imposed oscillator input (period
                                         # and phase genes); "neural": none, each leg network's
                                         # hidden layer is a coupled recurrent network that must
                                         # make its own rhythm (a neural CPG; future work)
    init_tau: tuple[float, float] = INIT_TAU        # neural rhythm: time constant (s), uniform
    tau_bounds: tuple[float, float] = TAU_BOUNDS    # mutation keeps it inside
    max_joint_speed: float = 6.0         # rad/s for a network output of +-1
    # body and world
    friction: float = 0.2
    pitch: float = 0.0                   # floor slope along x (rise/run), >0 is up hill
    joint_strength: float = 1.0          # actuator force limit (N m)
    carpet_at: float | None = None       # x (m) from which the floor is carpet, all the way on
                                         # (the paper's future work: a change of terrain);
                                         # None: one floor, as in the paper
    carpet_friction: float = CARPET_FRICTION   # the carpet's friction coefficient
    terrain: str = "flat"                # "flat" (the paper's floor) or "rough": random bumps,
                                         # new for each trial (mjx_quad.terrain; future work)
    rough_height: float = ROUGH_HEIGHT   # m: the bumps' heights are uniform in [0, this]
    box_contact: str = "mjx"             # how the torso's box collides with rough ground:
                                         # "mjx" (MJX's own) or "points" (mjx_quad.rough_contact:
                                         # 2.7x a rough rollout at 16,384 on an H100; other
                                         # contacts, so other trajectories; MJX-JAX only)
    limb_contact: str = "mjx"            # and the head, shins and feet: "mjx" or "points" (2
                                         # contacts a pair instead of 4; mjx_quad.rough_contact)
    head_mass: float | None = None       # kg of the head (a morphology knob, the paper's future
                                         # work); None: the asset's 0.5 kg, as in the paper
    leg_scale: float | None = None       # every thigh and shin this many times as long (their
                                         # mass too; morphology); None: the asset's legs
    leg_choices: tuple[float, ...] | None = None   # co-evolved legs: leg_scale values a genome
                                         # chooses from with one more gene (mjx_quad.morphology)
    solver_iterations: int = 4
    ls_iterations: int = 6
    unroll: int = 1                      # time steps per iteration of the trial's lax.scan
                                         # (an XLA speed knob; results may differ in rounding)
    unroll_solver: bool | None = None    # MJX-JAX's solver and line-search trips traced with no
                                         # loop (same physics; None: on a GPU, where it is 1.14-
                                         # 1.29x faster, not on a CPU, where it is slower)
    line_search: str | None = None       # the solver's line search: "zoom" (MJX's, iterative, to
                                         # ls_iterations) or "exact" (mjx_quad.line_search: the
                                         # same minimum in one pass; MJX-JAX only); None: exact
                                         # on a GPU (1.35x there), zoom on a CPU (no faster)
    fused_newton: bool | str | None = None  # the Newton solver as one GPU kernel a robot
                                         # (mjx_quad.newton; MJX-JAX only; with the zoom search,
                                         # or "gradient", only its linear solves); None: on a
                                         # GPU at up to 2,048 robots a program (1.47x at 30)
    lanes: bool | None = None            # where the solver is not fused, its Cholesky solves and
                                         # J v, J' f products as elementwise code (mjx_quad.lanes;
                                         # same physics to rounding); None: on a GPU from 4,096
                                         # robots a program (1.18x at 16,384, H100)
    static_sums: bool | None = None      # MJX-JAX's sums up the body tree as additions, not
                                         # scatter-adds (mjx_quad.static_sums; same physics to
                                         # rounding); None: on a GPU (1.59x at batch 30, H100)
    impl: str = "jax"                    # MJX physics: "jax" (MJX-JAX) or "warp" (MJX-Warp,
                                         # needs the `warp-lang` package; NVIDIA GPUs or CPU)
    # loop
    chunk: int = 10                      # generations per jitted call (progress granularity)
    checkpoint_every: int = 10           # generations between checkpoints (rounded up to whole
                                         # chunks; 0: only the last) when evolve has a directory
    keep_checkpoints: int = 3            # the newest checkpoints kept on disk

    def __post_init__(self) -> None:
        _validate(self)

    # ---- derived, static sizes -------------------------------------------------------------
    @property
    def input_names(self) -> tuple[str, ...]:
        return inputs_lib.resolve(self.inputs)

    @property
    def hidden_size(self) -> int:
        if self.hidden is not None:
            return self.hidden
        return inputs_lib.PRESET_HIDDEN.get(self.inputs, 4) if isinstance(self.inputs, str) else 4

    @property
    def num_inputs(self) -> int:
        """Inputs of one network (bias included)."""
        return inputs_lib.num_inputs(self.input_names, self.symmetry)

    @property
    def num_outputs(self) -> int:
        return {"two_networks": 2, "single": 8, "shared_outputs": 4}[self.symmetry]

    @property
    def num_networks(self) -> int:
        """Networks in the genotype: front and rear, or one."""
        return 2 if self.symmetry == "two_networks" else 1

    @property
    def num_weights(self) -> int:
        per_net = self.num_inputs * self.hidden_size + self.hidden_size * self.num_outputs
        if self.rhythm == "neural":
            per_net += self.hidden_size ** 2     # the recurrent weights
        return self.num_networks * per_net

    @property
    def controller_size(self) -> int:
        """Weights plus the three rhythm genes: the oscillator's period, left/right and front/rear
        offset, or (neural rhythm) tau and the left/right and front/rear couplings."""
        return self.num_weights + 3

    @property
    def genome_size(self) -> int:
        """The controller's genes, then, with `leg_choices`, the legs' gene."""
        return self.controller_size + (self.leg_choices is not None)

    @property
    def num_elites(self) -> int:
        """elite_fraction x population, rounded half to even (Python's round): 3 of 30."""
        return int(round(self.elite_fraction * self.population))

    @property
    def steps(self) -> int:
        return int(round(self.trial_seconds / TIMESTEP))

    @property
    def unit(self) -> str:
        """The unit of the task's progress (`rollout.Outcome.distance`): m, or rad turned."""
        return "rad" if self.task == "turn" else "m"

    @property
    def steered(self) -> bool:
        """Whether each trial carries a left/right command (tasks "turn" and "steer")."""
        return self.task in STEERED

    @property
    def rescore_elites(self) -> bool:
        """Elites are re-scored on fresh perturbations when trials are perturbed; otherwise their
        deterministic score is carried forward (never re-scored at a new batch position)."""
        return self.perturbed

    @property
    def perturbed(self) -> bool:
        """Whether each trial is drawn afresh: start-state or friction noise, or rough ground
        (a new terrain each trial)."""
        return (max(self.perturb_angle, self.perturb_velocity, self.perturb_friction) > 0
                or self.terrain == "rough")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Config":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(f"unknown Config field(s) {unknown}; known fields: {sorted(known)}")
        d = {**ADDED_FIELDS, **d}   # a config saved before a field existed ran with its old value
        for name in ("init_period", "period_bounds", "init_tau", "tau_bounds"):
            if name in d:
                d[name] = tuple(d[name])
        for name in ("inputs", "leg_choices"):
            if isinstance(d.get(name), list):
                d[name] = tuple(d[name])
        return cls(**d)


# Fields added after checkpoints were first written, with the value a checkpoint lacking them
# implies, so that older runs still resume.
ADDED_FIELDS = {"impl": "jax", "unroll": 1, "unroll_solver": None, "line_search": "zoom",
                "fused_newton": False, "static_sums": False, "lanes": False, "carpet_at": None,
                "carpet_friction": CARPET_FRICTION, "terrain": "flat", "rough_height": ROUGH_HEIGHT,
                "box_contact": "mjx", "limb_contact": "mjx",
                "head_mass": None, "leg_scale": None, "rhythm": "square", "init_tau": INIT_TAU,
                "tau_bounds": TAU_BOUNDS, "leg_choices": None, "bearing": BEARING,
                "facing": False}

# Fields that do not change what a run computes: a resumed run may set them differently.
RESUME_FREE = ("checkpoint_every", "keep_checkpoints")

TIMESTEP = 0.005  # the body's time step (assets/quadruped.xml); trials are counted in it

_TURN = {"task": "turn", "trials": 2, "inputs": ("bias", "oscillator", "hip_pos", "knee_pos",
                                                 "hip_vel", "knee_vel", "steer"),
         "perturb_angle": 0.02, "perturb_velocity": 0.05, "mutation_scale": 0.4,
         "mutation_rate": 0.4}

PRESETS: dict[str, dict[str, Any]] = {
    # The paper as written: one unperturbed trial a genome, carried-forward elite scores.
    "paper": {},
    # The default walk preset: each genome's trial starts from a perturbed pose (elites are
    # re-scored on fresh perturbations every generation), so a lucky trajectory does not stay
    # on top, and mutation is stronger than the paper-neutral default. On an H100, 7/8 seeds
    # past the core issue's bar (6/8 on CPU), against 3/8 for 4 perturbed trials a genome at
    # the default mutation, at a quarter of the compute (benchmarks/RESULTS.md).
    "walk": {"perturb_angle": 0.02, "perturb_velocity": 0.05, "mutation_scale": 0.4,
             "mutation_rate": 0.4},
    # The 13-input / 6-hidden network (180 weights) of the paper's first design.
    "full": {"inputs": "full"},
    # Standing from a folded pose with the two-network design.
    "stand": {"task": "stand", "trial_seconds": 5.0},
    # Turning on command (the paper's future work): the minimal network with the "steer" input,
    # each genome tried once asked to turn left and once right, from perturbed poses as in walk.
    "turn": _TURN,
    # Walking while turning (beyond the paper): as turn, but each trial scores the walk's fitness
    # along a bearing 45 degrees to the commanded side of the start heading, scaled by how
    # squarely the torso faced it (without `facing`, evolution found walking backwards pays).
    "steer": {**_TURN, "task": "steer", "facing": True},
    # A neural CPG (the paper's future work): no oscillator input; the minimal network's hidden
    # layers are recurrent and coupled between legs, and must make their own rhythm. Perturbed
    # poses and mutation as in walk.
    "cpg": {"rhythm": "neural", "inputs": ("bias", "hip_pos", "knee_pos", "hip_vel", "knee_vel"),
            "perturb_angle": 0.02, "perturb_velocity": 0.05, "mutation_scale": 0.4,
            "mutation_rate": 0.4},
    # A CPU demo that finishes in a few minutes on two cores.
    "demo": {"generations": 50},
}


def preset(name: str, **overrides: Any) -> Config:
    """A fresh Config from a named preset (`PRESETS`), with field overrides."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    return Config(**{**PRESETS[name], **overrides})


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check_gene_range(c: Config, init: str, bounds: str, floor_ok, floor: str) -> None:
    """A time gene's initial range and mutation bounds: pairs (low, high) of seconds whose low
    passes `floor_ok`, the initial range inside the bounds."""
    for name in (init, bounds):
        v = getattr(c, name)
        if (not isinstance(v, tuple) or len(v) != 2 or not all(_is_num(x) for x in v)
                or not (floor_ok(v[0]) and v[0] <= v[1])):
            _fail(name, v, f"a pair (low, high) of seconds with {floor} <= high")
    lo, hi = getattr(c, bounds)
    if not lo <= getattr(c, init)[0] <= getattr(c, init)[1] <= hi:
        _fail(init, getattr(c, init), f"a range inside {bounds}={(lo, hi)}")


def _validate(c: Config) -> None:
    for name in ("population", "generations", "trials", "retrials", "chunk",
                 "solver_iterations", "ls_iterations", "unroll"):
        v = getattr(c, name)
        if not _is_int(v) or v < 1:
            _fail(name, v, "a positive integer")
    if not _is_int(c.seed) or not 0 <= c.seed < 2**31:
        _fail("seed", c.seed, "an integer in [0, 2**31)")
    if not _is_int(c.checkpoint_every) or c.checkpoint_every < 0:
        _fail("checkpoint_every", c.checkpoint_every, "a non-negative integer (0: last chunk only)")
    if not _is_int(c.keep_checkpoints) or c.keep_checkpoints < 1:
        _fail("keep_checkpoints", c.keep_checkpoints, "a positive integer")
    if not _is_num(c.elite_fraction) or not 0 <= c.elite_fraction < 1:
        _fail("elite_fraction", c.elite_fraction, "a number in [0, 1)")
    if c.population < 2:
        _fail("population", c.population, "at least 2")
    if c.num_elites >= c.population:
        _fail("population", c.population,
              f"more than the {c.num_elites} elites of elite_fraction={c.elite_fraction}")
    for name in ("mutation_rate",):
        v = getattr(c, name)
        if not _is_num(v) or not 0 <= v <= 1:
            _fail(name, v, "a probability in [0, 1]")
    for name in ("mutation_scale", "init_weight_scale", "init_output_scale", "perturb_angle",
                 "perturb_velocity", "perturb_friction", "retrial_angle", "friction",
                 "carpet_friction"):
        v = getattr(c, name)
        if not _is_num(v) or v < 0:
            _fail(name, v, "a non-negative number")
    for name in ("trial_seconds", "joint_strength", "max_joint_speed"):
        v = getattr(c, name)
        if not _is_num(v) or v <= 0:
            _fail(name, v, "a positive number")
    if round(c.trial_seconds / TIMESTEP) < 1:
        _fail("trial_seconds", c.trial_seconds, f"at least one time step ({TIMESTEP} s)")
    if round(c.trial_seconds / TIMESTEP) >= 2**31:
        _fail("trial_seconds", c.trial_seconds, f"under 2**31 time steps ({TIMESTEP} s each)")
    if not _is_num(c.pitch) or not PITCH_RANGE[0] <= c.pitch <= PITCH_RANGE[1]:
        _fail("pitch", c.pitch, f"a slope in [{PITCH_RANGE[0]}, {PITCH_RANGE[1]}]")
    if c.carpet_at is not None and not _is_num(c.carpet_at):
        _fail("carpet_at", c.carpet_at, "None (no carpet) or a finite x position in metres")
    if c.carpet_at is None and c.carpet_friction != CARPET_FRICTION:
        _fail("carpet_friction", c.carpet_friction,
              f"left at {CARPET_FRICTION} without carpet_at (there is no carpet to apply it to)")
    if c.terrain not in TERRAINS:
        _fail("terrain", c.terrain, f"one of {TERRAINS}")
    if not _is_num(c.rough_height) or not 0 <= c.rough_height <= ROUGH_MAX:
        _fail("rough_height", c.rough_height, f"a height in [0, {ROUGH_MAX}] m")
    if c.terrain == "flat" and c.rough_height != ROUGH_HEIGHT:
        _fail("rough_height", c.rough_height,
              f"left at {ROUGH_HEIGHT} with terrain='flat' (set terrain='rough' for bumps)")
    for field, choices, whose in (("box_contact", BOX_CONTACTS, "the torso's contact"),
                                  ("limb_contact", LIMB_CONTACTS, "the limbs' contacts")):
        v = getattr(c, field)
        if v not in choices:
            _fail(field, v, f"one of {choices}")
        if v != "mjx" and c.terrain != "rough":
            _fail(field, v, f"'mjx' with terrain='flat' (it changes only {whose} with rough ground)")
        if v != "mjx" and c.impl != "jax":
            _fail(field, v, "'mjx' with impl='warp' (it patches MJX-JAX's collision)")
    if c.head_mass is not None and (not _is_num(c.head_mass) or not 0 < c.head_mass <= HEAD_MAX):
        _fail("head_mass", c.head_mass, f"None (the asset's head) or a mass in (0, {HEAD_MAX}] kg")
    lo, hi = LEG_SCALE_RANGE
    if c.leg_scale is not None and (not _is_num(c.leg_scale) or not lo <= c.leg_scale <= hi):
        _fail("leg_scale", c.leg_scale, f"None (the asset's legs) or a factor in [{lo}, {hi}]")
    if c.leg_choices is not None:
        k = c.leg_choices
        if (not isinstance(k, tuple) or len(k) < 2 or not all(_is_num(v) for v in k)
                or not all(lo <= v <= hi for v in k) or list(k) != sorted(set(k))):
            _fail("leg_choices", k, f"None, or a tuple of at least 2 increasing leg scales in "
                                    f"[{lo}, {hi}], e.g. (0.75, 1.0, 1.25)")
        if c.leg_scale is not None:
            _fail("leg_choices", k, "None with leg_scale set (the genes choose the legs)")
        if c.impl != "jax":
            _fail("leg_choices", k, "None with impl='warp' (each robot's own body arrays are "
                                    "MJX-JAX's)")
        if c.terrain != "flat":
            _fail("leg_choices", k, "None with terrain='rough' (MJX sizes its height-field "
                                    "collision by each body's legs, a constant of the program)")
    _check_gene_range(c, "init_period", "period_bounds", lambda low: 0 < low, "0 < low")
    if c.rhythm not in RHYTHMS:
        _fail("rhythm", c.rhythm, f"one of {RHYTHMS}")
    _check_gene_range(c, "init_tau", "tau_bounds", lambda low: TAU_MIN <= low, f"{TAU_MIN} <= low")
    if c.task not in TASKS:
        _fail("task", c.task, f"one of {TASKS}")
    if c.task in STEERED and c.trials % 2:
        _fail("trials", c.trials, f"an even number with task={c.task!r} (each genome is tried "
              "on as many left as right commands)")
    if not (_is_num(c.bearing) and 0 < c.bearing < math.pi):
        _fail("bearing", c.bearing, "an angle in (0, pi) rad, left or right of the start heading")
    if not isinstance(c.facing, bool):
        _fail("facing", c.facing, "True or False")
    if c.task != "steer":   # refused, not silently unused
        if c.bearing != BEARING:
            _fail("bearing", c.bearing, f"the default with task={c.task!r} (the bearing is the "
                  "steer task's)")
        if c.facing:
            _fail("facing", c.facing, f"False with task={c.task!r} (the facing is the steer "
                  "task's)")
    if c.impl not in IMPLS:
        _fail("impl", c.impl, f"one of {IMPLS}")
    if c.line_search is not None and c.line_search not in LINE_SEARCHES:
        _fail("line_search", c.line_search, f"one of {LINE_SEARCHES}, or None (exact on a GPU)")
    if c.line_search == "exact" and c.impl != "jax":
        _fail("line_search", c.line_search, "'zoom' with impl='warp' (the exact one is MJX-JAX's)")
    if not (c.fused_newton is None or isinstance(c.fused_newton, bool)
            or c.fused_newton == "gradient"):
        _fail("fused_newton", c.fused_newton,
              "True, False, None (on a GPU where it applies) or 'gradient'")
    if c.fused_newton and c.impl != "jax":
        _fail("fused_newton", c.fused_newton, "False with impl='warp' (it patches MJX-JAX's solver)")
    if c.lanes is not None and not isinstance(c.lanes, bool):
        _fail("lanes", c.lanes, "True, False or None (on a GPU where the solver is not fused)")
    if c.lanes and c.impl != "jax":
        _fail("lanes", c.lanes, "False or None with impl='warp' (it patches MJX-JAX's solver)")
    if c.static_sums is not None and not isinstance(c.static_sums, bool):
        _fail("static_sums", c.static_sums, "True, False or None (on a GPU only)")
    if c.static_sums and c.impl != "jax":
        _fail("static_sums", c.static_sums, "False or None with impl='warp' (it patches MJX-JAX)")
    if c.unroll_solver is not None and not isinstance(c.unroll_solver, bool):
        _fail("unroll_solver", c.unroll_solver, "True, False or None (on a GPU only)")
    if c.symmetry not in SYMMETRIES:
        _fail("symmetry", c.symmetry, f"one of {SYMMETRIES}")
    if c.hidden is not None and (not _is_int(c.hidden) or c.hidden < 1):
        _fail("hidden", c.hidden, "None (the preset's size) or an integer >= 1")
    try:
        inputs_lib.resolve(c.inputs)
    except ValueError as e:
        _fail("inputs", c.inputs, str(e))
    if c.rhythm == "neural" and c.symmetry != "two_networks":
        _fail("rhythm", c.rhythm, f"'square' with symmetry={c.symmetry!r} (the neural rhythm "
              "couples the legs' networks, so it needs symmetry='two_networks')")
    if c.rhythm == "neural" and "oscillator" in c.input_names:
        _fail("inputs", c.inputs, "a set without 'oscillator' with rhythm='neural' (there is no "
              "imposed square wave; the recurrent hidden layer makes the rhythm)")
    if c.task in STEERED and "steer" not in c.input_names:
        _fail("inputs", c.inputs, f"a set that includes 'steer' with task={c.task!r} (without "
              "the command a network cannot tell left from right)")
