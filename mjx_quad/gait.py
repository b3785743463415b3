"""Gait classes from the foot-contact phases of the four legs (paper: "Evolution of Walking",
"Varying Floor Pitch", "Varying Muscle Strength": amble, pace, bound and gallop gaits).

Method (after Hildebrand's gait diagrams): in the steady part of a trial (the first `skip` of it
is dropped) each foot's touchdowns give its stride period and, against the front-left foot's
strides, its phase (0..1, when in the front-left stride it touches down). Simulated contacts
chatter (in one stance a foot leaves the floor many times for a few steps), so they are cleaned
first at the scale of a stride, estimated from their autocorrelation (`stride_period`): gaps
shorter than `merge_gap` of a stride are filled, then touches shorter than `min_stance` of it
(stray taps in a swing) dropped, neither less than `min_contact_s`. (A tap in the middle of a
swing shorter than about 2 * merge_gap of a stride still bridges it.) Duty is the cleaned
stance's. Then, with a tolerance of `tol` (1/8 of a stride):

  both left/right pairs half a stride apart (symmetrical gaits), by the phase of RL to FL:
    ~0      pace    (left legs together, right legs together)
    ~1/2    trot    (diagonal legs together)
    between four-beat: walk if the feet are on the ground more than half the time (duty >= 0.5),
            amble (a running walk) otherwise
  both pairs in phase (within tol / 2, as a gallop's lead foot lags by 0.1 - 0.25 of a stride):
    pronk if front and rear pairs are together too, else bound
  neither pair half a stride apart, at least one split: gallop (transverse, rotary, half-bound)
  anything else, legs at different rhythms, a leg that does not step, or phases that wander
  (circular concentration < `min_regularity`): irregular
  no leg steps (3 touchdowns): few_steps if some foot touches down at all (a record of fewer
  than three strides: too short or too slow a stride to tell), else stand if the feet are down
  most of the time, lying if so but the torso (when its height is given) is nearer the floor
  than half way from folded to standing, none otherwise (airborne, or down on its shins)

Legs are in body.LEGS order: FL, FR, RL, RR.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mjx_quad.body import folded_height, stand_height


def lying_height(leg_scale: float | None = None) -> float:
    """Half way from folded to standing (m) for a body whose legs are `leg_scale` times the
    asset's: a torso centre below it is not standing."""
    return (folded_height(leg_scale) + stand_height(leg_scale)) / 2


LYING_HEIGHT = lying_height()   # the asset's

GAITS = ("walk", "amble", "trot", "pace", "bound", "pronk", "gallop", "irregular", "few_steps",
         "stand", "lying", "none")
FL, FR, RL, RR = range(4)

# canonical touchdown phases (FL, FR, RL, RR), fractions of a stride
PATTERNS = {
    "walk": (0.0, 0.5, 0.75, 0.25),      # lateral sequence: RL, FL, RR, FR a quarter apart
    "trot": (0.0, 0.5, 0.5, 0.0),
    "pace": (0.0, 0.5, 0.0, 0.5),
    "bound": (0.0, 0.0, 0.5, 0.5),
    "pronk": (0.0, 0.0, 0.0, 0.0),
    "gallop": (0.0, 0.15, 0.6, 0.75),    # transverse gallop
}


@dataclasses.dataclass(frozen=True)
class Gait:
    name: str                 # one of GAITS
    period: float             # stride period (s); nan when nothing steps
    duty: np.ndarray          # (4,) fraction of the time each foot is on the ground
    phase: np.ndarray         # (4,) touchdown phase relative to FL (FL = 0); nan if not stepping
    regularity: float         # min over legs of the phases' circular concentration (1 = exact)
    stepping: tuple[bool, ...]  # (4,) whether each leg takes at least two strides

    def describe(self) -> str:
        if not np.isfinite(self.period):
            why = "fewer than 3 strides" if self.name == "few_steps" else "no stepping"
            return f"{self.name} ({why}; duty {np.round(self.duty, 2).tolist()})"
        ph = ", ".join(f"{p:.2f}" for p in self.phase)
        return (f"{self.name}: stride {self.period:.2f} s, phases FL/FR/RL/RR {ph}, "
                f"duty {self.duty.mean():.2f}, regularity {self.regularity:.2f}")


def synthetic_contacts(phases, duty: float | tuple = 0.6, period: float = 0.6,
                       seconds: float = 10.0, dt: float = 0.005) -> np.ndarray:
    """(T, 4) bool contacts of an ideal gait: leg j touches down at (k + phases[j]) * period and
    stays down for duty * period."""
    t = np.arange(int(round(seconds / dt))) * dt
    duty = np.broadcast_to(np.asarray(duty, float), (4,))
    frac = np.mod(t[:, None] / period - np.asarray(phases, float)[None], 1.0)
    return frac < duty[None]


def _runs(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run-length encoding of a 1-D bool array: starts, lengths, values."""
    change = np.flatnonzero(np.diff(x.astype(np.int8))) + 1
    starts = np.r_[0, change]
    lengths = np.diff(np.r_[starts, len(x)])
    return starts, lengths, x[starts]


def debounce(contacts: np.ndarray, min_steps: int, max_gap: int | None = None) -> np.ndarray:
    """Fill gaps shorter than `max_gap` records (default `min_steps`: a foot bouncing), then
    drop touches shorter than `min_steps` records."""
    c = np.array(contacts, bool)
    for j in range(c.shape[1]):
        for value, n_min in ((False, min_steps if max_gap is None else max_gap),
                             (True, min_steps)):
            starts, lengths, vals = _runs(c[:, j])
            for s, n, v in zip(starts, lengths, vals):
                inner = 0 < s and s + n < len(c)
                if v == value and n < n_min and inner:
                    c[s:s + n, j] = not value
    return c


MIN_TOUCHDOWNS = 3   # a leg steps if it touches down at least this often in the record


def _touchdowns(c: np.ndarray) -> list[np.ndarray]:
    """Record indices of each leg's touchdowns (False -> True) in (T, 4) bool contacts."""
    return [np.flatnonzero(~c[:-1, j] & c[1:, j]) + 1 for j in range(c.shape[1])]


def stride_period(contacts: np.ndarray, dt: float) -> float:
    """Stride period (s) of (T, 4) contacts: the highest peak of the legs' summed contact
    autocorrelations after it first drops below zero, within half the record; nan if none."""
    x = np.asarray(contacts, float)
    x = x - x.mean(axis=0)
    n = len(x)
    ac = sum(np.correlate(x[:, j], x[:, j], "full")[n - 1:n - 1 + n // 2] for j in range(4))
    below = np.flatnonzero(ac < 0)
    if len(below) == 0 or below[0] + 1 >= len(ac):
        return np.nan
    k = below[0] + int(np.argmax(ac[below[0]:]))
    return k * dt if ac[k] > 0 else np.nan


def _circ_dist(a: float, b: float) -> float:
    d = abs(a - b) % 1.0
    return min(d, 1.0 - d)


def _relative_phase(td: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Phase of each touchdown in `td` within the stride of `ref` touchdowns containing it."""
    i = np.searchsorted(ref, td, side="right") - 1
    ok = (i >= 0) & (i + 1 < len(ref))
    i, t = i[ok], td[ok]
    return (t - ref[i]) / (ref[i + 1] - ref[i])


def classify(contacts: np.ndarray, dt: float, skip: float = 0.25, tol: float = 0.125,
             min_regularity: float = 0.8, min_contact_s: float = 0.02, merge_gap: float = 0.12,
             min_stance: float = 0.1, torso_height: np.ndarray | None = None,
             lying: float = LYING_HEIGHT) -> Gait:
    """The gait of (T, 4) bool foot contacts sampled every `dt` seconds (see module doc). A leg
    steps with `MIN_TOUCHDOWNS` touchdowns after the skip, so a record of fewer strides (a trial
    of a second or two) reads as "few_steps". `torso_height` (T,), when given, tells "stand"
    from "lying" by its median after the skip: below `lying` (m; `lying_height`) it lies."""
    c = np.asarray(contacts, bool)
    if c.ndim != 2 or c.shape[1] != 4:
        raise ValueError(f"contacts must have shape (T, 4); got {c.shape}")
    first = int(skip * len(c))
    c = c[first:]
    if len(c) < 2:
        raise ValueError(f"contacts hold {len(c)} record(s) after the first {skip:g} is skipped: "
                         "too short to classify")
    n_min = round(min_contact_s / dt)
    stride = stride_period(c, dt) / dt          # records; nan if nothing is periodic
    fine = debounce(c, n_min)
    if np.isfinite(stride):                     # chatter and stray taps, at a stride's scale
        c = debounce(c, max(n_min, int(min_stance * stride)),
                     max(n_min, int(merge_gap * stride)))
        # ... but a leg's real swings (duty near 1) or stances (duty near 0) may be that short:
        # where the stride-scale cleaning leaves a leg no steps the fine one saw, keep the fine.
        lost = [len(a) < MIN_TOUCHDOWNS <= len(b)
                for a, b in zip(_touchdowns(c), _touchdowns(fine))]
        c[:, lost] = fine[:, lost]
    else:
        c = fine
    duty = c.mean(axis=0) if len(c) else np.zeros(4)
    td = _touchdowns(c)
    stepping = tuple(len(t) >= MIN_TOUCHDOWNS for t in td)
    nan4 = np.full(4, np.nan)

    def gait(name, period=np.nan, phase=nan4, regularity=np.nan):
        return Gait(name=name, period=float(period), duty=duty, phase=phase,
                    regularity=float(regularity), stepping=stepping)

    if not any(stepping):
        if any(len(t) for t in td):
            return gait("few_steps")
        if duty.mean() < 0.5:
            return gait("none")
        low = (torso_height is not None
               and np.median(np.asarray(torso_height)[first:]) < lying)
        return gait("lying" if low else "stand")
    intervals = [np.diff(t) * dt for t in td if len(t) >= MIN_TOUCHDOWNS]
    leg_period = np.array([np.median(iv) for iv in intervals])
    period = float(np.median(leg_period))
    if not all(stepping):
        return gait("irregular", period)
    spread = np.concatenate(intervals)
    if leg_period.max() / leg_period.min() > 1.25 or spread.std() / spread.mean() > 0.25:
        return gait("irregular", period)
    phase, conc = np.zeros(4), np.ones(4)
    for j in (FR, RL, RR):
        p = _relative_phase(td[j], td[FL])
        if len(p) == 0:
            return gait("irregular", period)
        z = np.exp(2j * np.pi * p).mean()
        phase[j], conc[j] = np.mod(np.angle(z) / (2 * np.pi), 1.0), abs(z)
    regularity = conc.min()
    if regularity < min_regularity:
        return gait("irregular", period, phase, regularity)
    front = _circ_dist(phase[FR], phase[FL])
    rear = _circ_dist(phase[RR], phase[RL])
    if abs(front - 0.5) < tol and abs(rear - 0.5) < tol:
        lag = phase[RL]
        if _circ_dist(lag, 0.0) < tol:
            name = "pace"
        elif _circ_dist(lag, 0.5) < tol:
            name = "trot"
        else:
            name = "walk" if duty.mean() >= 0.5 else "amble"
    elif front < tol / 2 and rear < tol / 2:
        name = "pronk" if _circ_dist(phase[RL], 0.0) < tol else "bound"
    elif abs(front - 0.5) >= tol and abs(rear - 0.5) >= tol:
        name = "gallop"
    else:
        name = "irregular"
    return gait(name, period, phase, regularity)
