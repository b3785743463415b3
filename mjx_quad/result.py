"""The outcome of a run, saved as one directory: `config.json`, `result.json` (scalars, fragility,
timing) and `arrays.npz` (history, genomes, keys). `Result.load` checks the genome layout
against the config it was saved with."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from mjx_quad.config import Config

ARRAYS = ("best_genome", "best_population", "best_trial_key", "final_population",
          "final_fitness", "final_trial_key")


class ResultError(ValueError):
    """A saved result that is missing, corrupt or does not match its config."""


@dataclasses.dataclass
class Result:
    config: Config
    history: dict[str, np.ndarray]   # per generation: best, mean, min, best_so_far, distances, ...
    best_genome: np.ndarray          # (G,) best genome scored in the run
    best_fitness: float
    best_generation: int
    best_index: int                  # its slot in that generation's batch
    best_population: np.ndarray      # (pop, G) that batch; evaluate() on it reproduces best_fitness
    best_trial_key: np.ndarray       # that generation's trial key
    final_population: np.ndarray     # (pop, G) the last scored generation
    final_fitness: np.ndarray        # (pop,)
    final_trial_key: np.ndarray
    fragility: dict[str, Any]        # the best genome over perturbed re-trials
    timing: dict[str, Any]

    def save(self, path: str | os.PathLike) -> Path:
        """Write the result directory atomically (a temporary directory renamed into place)."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.mkdir(parents=True, exist_ok=True)
        (tmp / "config.json").write_text(json.dumps(self.config.to_dict(), indent=2))
        scalars = {"best_fitness": self.best_fitness, "best_generation": self.best_generation,
                   "best_index": self.best_index, "fragility": self.fragility,
                   "timing": self.timing, "genome_size": self.config.genome_size}
        (tmp / "result.json").write_text(json.dumps(scalars, indent=2))
        arrays = {k: getattr(self, k) for k in ARRAYS}
        arrays.update({f"history/{k}": v for k, v in self.history.items()})
        np.savez(tmp / "arrays.npz", **arrays)
        _write_history_csv(tmp / "history.csv", self.history)
        old = path.with_name(path.name + ".old")
        _rmtree(old)
        if path.exists():
            os.replace(path, old)
        os.replace(tmp, path)
        _rmtree(old)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Result":
        path = Path(path)
        for name in ("config.json", "result.json", "arrays.npz"):
            if not (path / name).is_file():
                raise ResultError(f"{path} is not a result directory: {name} is missing")
        try:
            cfg = Config.from_dict(json.loads((path / "config.json").read_text()))
            scalars = json.loads((path / "result.json").read_text())
            with np.load(path / "arrays.npz") as z:
                arrays = {k: z[k] for k in z.files}
        except (ValueError, OSError, KeyError) as e:
            raise ResultError(f"cannot read result {path}: {e}") from None
        g = cfg.genome_size
        if scalars.get("genome_size") != g or arrays["best_genome"].shape != (g,):
            raise ResultError(f"result {path}: genome of size {arrays['best_genome'].shape} does "
                              f"not match its config's genome_size {g}")
        history = {k.removeprefix("history/"): v for k, v in arrays.items() if k.startswith("history/")}
        return cls(config=cfg, history=history, fragility=scalars["fragility"],
                   timing=scalars["timing"], best_fitness=scalars["best_fitness"],
                   best_generation=scalars["best_generation"], best_index=scalars["best_index"],
                   **{k: arrays[k] for k in ARRAYS})


def _write_history_csv(path: Path, history: dict[str, np.ndarray]) -> None:
    cols = [k for k, v in history.items() if np.ndim(v) == 1]
    n = len(history[cols[0]]) if cols else 0
    lines = ["generation," + ",".join(cols)]
    for i in range(n):
        lines.append(f"{i}," + ",".join(f"{float(history[c][i]):.6g}" for c in cols))
    path.write_text("\n".join(lines) + "\n")


def _rmtree(p: Path) -> None:
    import shutil
    shutil.rmtree(p, ignore_errors=True)
