"""Sweep definition files (`sweeps/*.toml`): a base preset with Config overrides, a grid, a seed
count, and a `[tiny]` table that shrinks the experiment for a CPU check.

    name = "friction"
    description = "..."
    preset = "paper"
    seeds = 8
    [config]            # Config overrides of the preset
    generations = 100
    [grid]              # field -> list of values (cartesian product)
    friction = [0.05, 0.2, 1.5]
    [tiny]              # with --tiny: replaces seeds, merges config and grid
    seeds = 2
    [tiny.config]
    population = 6
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path
from typing import Any

from mjx_quad.config import Config, ConfigError, preset


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    name: str
    description: str
    config: Config
    grid: dict[str, list[Any]]
    seeds: tuple[int, ...]


def _tuples(d: dict[str, Any]) -> dict[str, Any]:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}


def _table(raw: dict, key: str, path: Path, where: str = "") -> dict:
    value = raw.get(key, {})
    if not isinstance(value, dict):
        raise ConfigError(f"{path}: {where}{key} must be a table ([{where}{key}]), got {value!r}")
    return dict(value)


def load_spec(path, tiny: bool = False) -> SweepSpec:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"sweep file not found: {path}")
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from None
    known = {"name", "description", "preset", "seeds", "config", "grid", "tiny"}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise ConfigError(f"{path}: unknown key(s) {unknown}; known: {sorted(known)}")
    overrides = _table(raw, "config", path)
    grid = _table(raw, "grid", path)
    seeds = raw.get("seeds", 8)
    if tiny:
        t = raw.get("tiny")
        if not isinstance(t, dict):
            raise ConfigError(f"{path}: --tiny needs a [tiny] table (its config, grid and seeds "
                              "for a quick run); this file has none")
        odd = sorted(set(t) - {"config", "grid", "seeds"})
        if odd:
            raise ConfigError(f"{path}: unknown key(s) {odd} in [tiny]; known: "
                              "['config', 'grid', 'seeds']")
        overrides.update(_table(t, "config", path, "tiny."))
        grid.update(_table(t, "grid", path, "tiny."))
        seeds = t.get("seeds", seeds)
    if "seed" in overrides:
        raise ConfigError(f"{path}: a config seed is not used: a sweep runs seeds 0..seeds-1 "
                          "(set the `seeds` count)")
    if not isinstance(seeds, int) or isinstance(seeds, bool) or seeds < 1:
        raise ConfigError(f"{path}: seeds must be a positive integer, got {seeds!r}")
    try:
        cfg = preset(raw.get("preset", "paper"), **_tuples(overrides))
    except TypeError as e:
        raise ConfigError(f"{path}: [config] {e}") from None
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None
    fields = {f.name for f in dataclasses.fields(Config)}
    for k, v in grid.items():
        if k not in fields:
            raise ConfigError(f"{path}: grid.{k} is not a Config field")
        if not isinstance(v, list) or not v:
            raise ConfigError(f"{path}: grid.{k} must be a non-empty list")
    grid = {k: [tuple(x) if isinstance(x, list) else x for x in v] for k, v in grid.items()}
    for k, values in grid.items():   # validate every value up front, before any compilation
        for v in values:
            try:
                dataclasses.replace(cfg, **{k: v})
            except ConfigError as e:
                raise ConfigError(f"{path}: grid.{k}: {e}") from None
    return SweepSpec(name=raw.get("name", path.stem), description=raw.get("description", ""),
                     config=cfg, grid=grid, seeds=tuple(range(seeds)))
