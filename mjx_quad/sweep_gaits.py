"""The gaits of a sweep's champions, for the paper's observations that gaits change across an
experiment: down steep hills a "wheel barrow" (front legs held out in front, knees straight,
only the hind legs walking), up hill the opposite, more bounding at higher joint strengths.

Each run's champion is re-played once, unperturbed, on an engine (the C engine by default, the
champions of a point side by side in lockstep); the steady part of the trial (after the first
quarter) gives its gait class (`analysis.gaits_of`), each foot's duty (the share of the time it
is down, its contacts cleaned of chatter as the class is found) and each leg's swing (the
standard deviation of its hip and knee angles, rad). Per point: a census of the classes and the
front legs' swing and duty against the rear legs'.
"""

from __future__ import annotations

import collections
import csv
from pathlib import Path

import numpy as np

from mjx_quad import analysis, morphology, replay
from mjx_quad.body import LEGS
from mjx_quad.sweep_result import SweepResult

SKIP = 0.25   # the share of the trial dropped before its steady part, as gait.classify's skip
NATIVE_BATCH = 32   # champions replayed in lockstep on the C engine (each trial recorded)


def champion_gait(cfg, genome, engine: str = "native") -> dict:
    """Gait, per-leg swing and duty, and progress of one genome's unperturbed trial (a genome
    with co-evolved legs on the legs it chose)."""
    cfg, genome = morphology.fixed(cfg, genome)
    return _gait_of(cfg, replay.replay(cfg, genome, engine=engine))


def _gait_of(cfg, traj) -> dict:
    steady = slice(int(SKIP * len(traj.time)), None)
    angles = traj.joint_pos[steady].reshape(-1, len(LEGS), 2)    # (T, leg, hip/knee)
    swing = angles.std(0)
    feet, legs = analysis.gaits_of(traj, cfg.leg_scale)
    duty = feet.duty
    return {"gait": feet.name, "gait_with_shins": legs.name, "distance": traj.distance,
            **{f"{leg}_hip_swing": float(swing[i, 0]) for i, leg in enumerate(LEGS)},
            **{f"{leg}_knee_swing": float(swing[i, 1]) for i, leg in enumerate(LEGS)},
            **{f"{leg}_duty": float(duty[i]) for i, leg in enumerate(LEGS)}}


def _front_rear(row: dict, what: str) -> tuple[float, float]:
    front = np.mean([row[f"{leg}_{what}"] for leg in LEGS[:2]])
    rear = np.mean([row[f"{leg}_{what}"] for leg in LEGS[2:]])
    return float(front), float(rear)


def sweep_gaits(sr: SweepResult, engine: str = "native", progress=None) -> list[dict]:
    """One row a run: its point's fields, seed, and its champion's `champion_gait`. On the C
    engine the champions whose configs (legs resolved) differ only in the seed are replayed in
    lockstep, `NATIVE_BATCH` at a time (`replay.native_replays`: the same trajectories)."""
    replay.check_engine(engine)
    gaits: dict = {}
    if engine == "native":
        items = [(i, r.config, r.best_genome) for i, r in enumerate(sr.results)]
        for cfg, part in replay.lockstep_slices(items, NATIVE_BATCH):
            trajs = replay.native_replays(cfg, np.stack([g for _, g in part]))
            gaits.update({i: _gait_of(cfg, t) for (i, _), t in zip(part, trajs)})
    rows = []
    for i, r in enumerate(sr.results):
        gait = gaits[i] if i in gaits else champion_gait(r.config, r.best_genome, engine)
        row = {"run": i, **sr.points[sr.point_of_run[i]], "seed": r.config.seed, **gait}
        rows.append(row)
        if progress:
            progress(f"run {i + 1}/{len(sr.results)}: {row['gait']}, {row['distance']:+.2f}")
    return rows


def point_census(sr: SweepResult, rows: list[dict]) -> list[dict]:
    """Per point: the count of each gait class over its runs; the mean front and rear hip and
    knee swing (rad) and duty of their champions; and how many champions swing their rear hips
    more than their front ones (`rear_led`: the wheel barrow's sign)."""
    out = []
    for p, point in enumerate(sr.points):
        mine = [row for i, row in enumerate(rows) if sr.point_of_run[i] == p]
        pairs = {what: np.array([_front_rear(row, what) for row in mine])
                 for what in ("hip_swing", "knee_swing", "duty")}
        counts = collections.Counter(row["gait"] for row in mine)
        out.append({**point, "runs": len(mine),
                    "gaits": ", ".join(f"{k} {n}" for k, n in counts.most_common()),
                    **{f"{end}_{what}": float(v[:, j].mean()) for what, v in pairs.items()
                       for j, end in enumerate(("front", "rear"))},
                    "rear_led": int((pairs["hip_swing"][:, 1] > pairs["hip_swing"][:, 0]).sum())})
    return out


def write_csv(rows: list[dict], path) -> Path:
    path = Path(path)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return path
