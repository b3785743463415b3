"""The outcome of a run, saved as one directory: `config.json`, `result.json` (scalars, fragility,
timing) and `arrays.npz` (history, genomes, keys), next to `history.csv`. `Result.load` checks
every array against the layout of the config it was saved with; `check_genome` does the same for
a lone genome."""

from __future__ import annotations

import dataclasses
import json
import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from mjx_quad.config import Config
from mjx_quad.errors import ResultError

ARRAYS = ("best_genome", "best_population", "best_trial_key", "final_population",
          "final_fitness", "final_trial_key")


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
        """Write the result files into `path` (other files there, such as `checkpoints/`, stay).

        Each file is written to a temporary name and renamed into place, `result.json` last and
        removed first, so a save cut short leaves either the previous result, a directory that
        `load` reports as incomplete, or the new result: never a mix that loads."""
        path = Path(path)
        if path.exists() and not path.is_dir():
            raise ResultError(f"cannot write result {path}: it exists and is not a directory")
        path.mkdir(parents=True, exist_ok=True)
        scalars = {"best_fitness": self.best_fitness, "best_generation": self.best_generation,
                   "best_index": self.best_index, "fragility": self.fragility,
                   "timing": self.timing, "genome_size": self.config.genome_size}
        arrays = {k: getattr(self, k) for k in ARRAYS}
        arrays.update({f"history/{k}": v for k, v in self.history.items()})
        with open(path / "arrays.npz.tmp", "wb") as f:
            np.savez(f, **arrays)
            f.flush()
            os.fsync(f.fileno())
        _write_text(path / "config.json.tmp", json.dumps(self.config.to_dict(), indent=2))
        _write_text(path / "result.json.tmp", json.dumps(scalars, indent=2))
        (path / "result.json").unlink(missing_ok=True)
        os.replace(path / "config.json.tmp", path / "config.json")
        os.replace(path / "arrays.npz.tmp", path / "arrays.npz")
        write_history_csv(path / "history.csv", self.history)
        os.replace(path / "result.json.tmp", path / "result.json")
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Result":
        """Read a result directory, checking every array against the layout of its config."""
        path = Path(path)
        if (path / "sweep.json").is_file():
            raise ResultError(f"{path} is a sweep directory, not one run's result: its runs are "
                              f"{path / 'runs'}/NNNN (SweepResult.load reads the whole sweep)")
        for name in ("config.json", "result.json", "arrays.npz"):
            if not (path / name).is_file():
                raise ResultError(f"{path} is not a complete result directory: {name} is missing")
        try:
            cfg = Config.from_dict(json.loads((path / "config.json").read_text()))
            scalars = json.loads((path / "result.json").read_text())
            with np.load(path / "arrays.npz", allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
            fields = {k: scalars[k] for k in ("fragility", "timing", "best_fitness",
                                              "best_generation", "best_index")}
            fields.update({k: arrays[k] for k in ARRAYS})
        except KeyError as e:
            raise ResultError(f"cannot read result {path}: {e} is missing") from None
        except (ValueError, TypeError, AttributeError, OSError, EOFError,
                zipfile.BadZipFile) as e:
            raise ResultError(f"cannot read result {path}: {e}") from None
        if scalars.get("genome_size") != cfg.genome_size:
            raise ResultError(f"result {path}: genome_size {scalars.get('genome_size')} does not "
                              f"match its config's genome_size {cfg.genome_size}")
        history = {k.removeprefix("history/"): v for k, v in arrays.items() if k.startswith("history/")}
        check_layout(cfg, fields, history, where=f"result {path}")
        return cls(config=cfg, history=history, **fields)


def check_genome(cfg: Config, genome: Any, where: str = "genome") -> np.ndarray:
    """The genome as a float32 (genome_size,) array, or ResultError if it does not fit `cfg`."""
    g = np.asarray(genome)
    if g.shape != (cfg.genome_size,) or not np.issubdtype(g.dtype, np.floating):
        raise ResultError(f"{where}: a genome of shape {g.shape} ({g.dtype}) does not fit this "
                          f"config: it needs {cfg.genome_size} floats ({cfg.num_weights} weights "
                          f"for inputs={cfg.inputs!r}, hidden={cfg.hidden_size}, "
                          f"symmetry={cfg.symmetry!r}, + 3 rhythm genes)")
    if not np.all(np.isfinite(g)):
        raise ResultError(f"{where}: the genome holds NaN or infinite genes")
    return g.astype(np.float32)


def check_layout(cfg: Config, fields: dict[str, Any], history: dict[str, np.ndarray],
                 where: str = "result") -> None:
    """ResultError unless every array of a result has the shape `cfg` implies."""
    n, g = cfg.population, cfg.genome_size
    expected = {"best_genome": (g,), "best_population": (n, g), "final_population": (n, g),
                "final_fitness": (n,), "best_trial_key": (2,), "final_trial_key": (2,)}
    for k, shape in expected.items():
        if np.shape(fields[k]) != shape:
            raise ResultError(f"{where}: {k} has shape {np.shape(fields[k])}, but its config "
                              f"(population {n}, genome_size {g}) needs {shape}")
    check_genome(cfg, fields["best_genome"], f"{where}: best_genome")
    lengths = {k: np.shape(v)[0] if np.ndim(v) else None for k, v in history.items()}
    if len(set(lengths.values())) > 1:
        raise ResultError(f"{where}: history columns differ in length: {lengths}")
    if "best_genome" in history and np.shape(history["best_genome"])[1:] != (g,):
        raise ResultError(f"{where}: history best_genome has shape "
                          f"{np.shape(history['best_genome'])}, needs (generations, {g})")


def write_history_csv(path: Path, history: dict[str, np.ndarray]) -> None:
    """One row per generation of the history's 1-D columns, written atomically."""
    cols = [k for k, v in history.items() if np.ndim(v) == 1]
    n = len(history[cols[0]]) if cols else 0
    lines = ["generation," + ",".join(cols)]
    for i in range(n):
        lines.append(f"{i}," + ",".join(f"{float(history[c][i]):.6g}" for c in cols))
    write_atomic(path, "\n".join(lines) + "\n")


def write_atomic(path: Path, text: str) -> None:
    """Write `text` to a temporary name beside `path`, then rename it into place: a crash leaves
    the old file or the new one, never a torn one."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    _write_text(tmp, text)
    os.replace(tmp, path)


def _write_text(path: Path, text: str) -> None:
    with open(path, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
