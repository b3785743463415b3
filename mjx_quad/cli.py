"""Command line: `mjx-quad evolve` (also `python -m mjx_quad`).

Bad input becomes a one-line message and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

from mjx_quad.body import AssetError
from mjx_quad.config import PRESETS, ConfigError, preset
from mjx_quad.result import ResultError

DEFAULT_PRESET = "demo"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mjx-quad", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command")
    e = sub.add_parser("evolve", help="evolve walkers and write a result directory")
    e.add_argument("--preset", default=DEFAULT_PRESET, choices=sorted(PRESETS),
                   help=f"named configuration (default: {DEFAULT_PRESET}, a CPU-sized run)")
    e.add_argument("--inputs", help="input preset: minimal (64 weights) or full (180)")
    e.add_argument("--generations", type=int)
    e.add_argument("--population", type=int)
    e.add_argument("--seed", type=int)
    e.add_argument("--trial-seconds", type=float)
    e.add_argument("--trials", type=int, help="perturbed trials a genome")
    e.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="any other Config field, e.g. --set friction=0.5 (repeatable)")
    e.add_argument("-o", "--out", default=None, help="result directory (default runs/<preset>-<seed>-<time>)")
    s = sub.add_parser("show", help="print the summary of a result directory")
    s.add_argument("result")
    return p


def _parse_value(text: str):
    import json
    try:
        v = json.loads(text)
    except ValueError:
        return text
    return tuple(v) if isinstance(v, list) else v


def _config(args):
    overrides = {}
    for name in ("inputs", "generations", "population", "seed", "trial_seconds", "trials"):
        v = getattr(args, name)
        if v is not None:
            overrides[name] = v
    for item in args.set:
        if "=" not in item:
            raise ConfigError(f"--set expects FIELD=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        overrides[k.strip()] = _parse_value(v.strip())
    from mjx_quad.config import Config
    known = {f.name for f in dataclasses.fields(Config)}
    bad = sorted(set(overrides) - known)
    if bad:
        raise ConfigError(f"unknown Config field(s) {bad}")
    return preset(args.preset, **overrides)


def _evolve(args) -> int:
    cfg = _config(args)
    from mjx_quad.evolution import evolve
    out = Path(args.out or f"runs/{args.preset}-s{cfg.seed}-{time.strftime('%Y%m%d-%H%M%S')}")
    print(f"mjx-quad: preset {args.preset}: population {cfg.population}, {cfg.generations} "
          f"generations, {cfg.trial_seconds:g} s trials x {cfg.trials}, inputs {cfg.inputs} "
          f"({cfg.num_weights} weights), seed {cfg.seed} -> {out}", flush=True)
    result = evolve(cfg, progress=lambda line: print(line, flush=True))
    result.save(out)
    print(f"wrote {out}  (best distance {result.history['best_distance'].max():.3f} m, "
          f"{result.timing['wall_s']:.0f} s)")
    return 0


def _show(args) -> int:
    from mjx_quad.result import Result
    r = Result.load(args.result)
    c = r.config
    print(f"{args.result}: {c.task}, {c.population} x {len(r.history['best'])} generations, "
          f"inputs {c.inputs} ({c.num_weights} weights)")
    print(f"best fitness {r.best_fitness:.4f} (generation {r.best_generation}); re-trials: "
          f"{r.fragility['mean']:.3f} +- {r.fragility['std']:.3f} m")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.command is None:
        args = _parser().parse_args(["evolve", *(argv or [])])
    try:
        return {"evolve": _evolve, "show": _show}[args.command](args)
    except (ConfigError, AssetError, ResultError) as e:
        print(f"mjx-quad: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("mjx-quad: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
