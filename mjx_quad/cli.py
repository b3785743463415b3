"""Command line: `mjx-quad evolve` (also `python -m mjx_quad`).

Bad input becomes a one-line message and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import signal
import sys
import threading
import time
from pathlib import Path

from mjx_quad.config import PRESETS, preset
from mjx_quad.errors import (AssetError, CheckpointError, ConfigError, Interrupted,
                             MissingPackageError, ResultError)

DEFAULT_PRESET = "demo"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mjx-quad", description=__doc__.splitlines()[0])
    p.error = lambda message: _usage_error("", message)
    sub = p.add_subparsers(dest="command")
    e = sub.add_parser("evolve", help="evolve walkers and write a result directory")
    e.add_argument("--preset", default=None, choices=sorted(PRESETS),
                   help=f"named configuration (default: {DEFAULT_PRESET}, a CPU-sized run)")
    e.add_argument("--inputs", help="input preset: minimal (64 weights) or full (180)")
    e.add_argument("--generations", type=int)
    e.add_argument("--population", type=int)
    e.add_argument("--seed", type=int)
    e.add_argument("--trial-seconds", type=float)
    e.add_argument("--trials", type=int, help="perturbed trials a genome")
    e.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="any other Config field, e.g. --set friction=0.5 (repeatable)")
    e.add_argument("--checkpoint-every", type=int, metavar="N",
                   help="generations between checkpoints in the result directory (default 10, "
                        "rounded up to whole chunks; 0: only after the last chunk and on a stop)")
    e.add_argument("--resume", metavar="DIR",
                   help="continue the run checkpointed in DIR (its config unless options differ)")
    e.add_argument("-o", "--out", default=None, help="result directory (default runs/<preset>-<seed>-<time>; "
                   "with --resume, DIR)")
    e.error = lambda message: _usage_error("evolve", message)
    s = sub.add_parser("show", help="print the summary of a result directory")
    s.add_argument("result")
    w = sub.add_parser("sweep", help="run an experiment from a sweep file (sweeps/*.toml)")
    w.add_argument("spec", help="sweep definition, e.g. sweeps/friction.toml")
    w.add_argument("--tiny", action="store_true", help="the file's [tiny] version, for a CPU check")
    w.add_argument("--max-runs", type=int, help="at most this many runs in one program")
    w.add_argument("-o", "--out", default=None, help="sweep directory, checkpoints included "
                   "(default runs/sweep-<name>-<time>)")
    w.add_argument("--resume", metavar="DIR", help="continue the sweep checkpointed in DIR "
                   "(the same FILE, --tiny and --max-runs)")
    a = sub.add_parser("analyze", help="write the pictures and summary.json of a result directory")
    a.add_argument("result")
    a.add_argument("--engine", default="native", help="engine of the replays: native (default) or mjx")
    a.add_argument("--compare", default="native,mjx",
                   help="engines compared over the same re-trials (comma list; '' for none)")
    a.add_argument("--retrials", type=int, default=32, help="re-trials of each comparison")
    a.add_argument("-o", "--out", default=None, help="picture directory (default RESULT/analysis)")
    g = sub.add_parser("gaits", help="the gaits of a sweep's champions, a census per point")
    g.add_argument("sweep_dir")
    g.add_argument("--engine", default="native", help="engine of the replays: native (default) or mjx")
    t = sub.add_parser("transfer", help="a sweep's champions re-tried at each value of one of "
                       "its fields (e.g. evolved on one slope, walking on another)")
    t.add_argument("sweep_dir")
    t.add_argument("--field", required=True, help="a field the sweep varies, e.g. pitch")
    t.add_argument("--retrials", type=int, default=4, help="perturbed re-trials of each champion "
                   "at each value")
    t.add_argument("--engine", default="native", help="native (default: the C engine, replays "
                   "side by side in lockstep) or mjx (every champion and value in batched calls; "
                   "for a GPU)")
    r = sub.add_parser("render", help="write a video (MP4 or GIF) of the best genome walking")
    r.add_argument("result")
    r.add_argument("-o", "--out", default="walker.mp4", help="video file, .mp4 or .gif")
    r.add_argument("--engine", default="native", help="native (default) or mjx")
    r.add_argument("--seconds", type=float, help="only the first S seconds of the trial")
    r.add_argument("--fps", type=float, default=25.0)
    r.add_argument("--size", default="320x240", help="WIDTHxHEIGHT, at most 640x480")
    r.add_argument("--steer", type=float, choices=(1.0, -1.0), default=None,
                   help="a turn or steer result's command: 1 asks left (the default), -1 right")
    for name, parser in (("show", s), ("sweep", w), ("analyze", a), ("gaits", g),
                         ("transfer", t), ("render", r)):
        parser.error = lambda message, name=name: _usage_error(name, message)
    return p


def parse_value(text: str):
    """A `--set` value: JSON (numbers, booleans, lists, null) when it parses, None for "none",
    else the text itself."""
    import json
    if text.lower() == "none":
        return None
    try:
        v = json.loads(text)
    except ValueError:
        return text
    return tuple(v) if isinstance(v, list) else v


def parse_assignments(items) -> dict:
    """`--set` items, FIELD=VALUE each, as {field: parsed value}."""
    out = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--set expects FIELD=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        out[k.strip()] = parse_value(v.strip())
    return out


def _usage_error(command: str, message: str):
    """argparse's error, as one line (argparse prints the usage too) and exit status 2."""
    name = f"mjx-quad {command}".strip()
    print(f"{name}: error: {message} (see {name} --help)", file=sys.stderr)
    sys.exit(2)


def _config(args, base=None):
    """The config of the options: the preset's (or `base`'s, when no preset is named) with the
    options' fields replaced."""
    overrides = {}
    for name in ("inputs", "generations", "population", "seed", "trial_seconds", "trials",
                 "checkpoint_every"):
        v = getattr(args, name)
        if v is not None:
            overrides[name] = v
    overrides.update(parse_assignments(args.set))
    from mjx_quad.config import Config
    known = {f.name for f in dataclasses.fields(Config)}
    bad = sorted(set(overrides) - known)
    if bad:
        raise ConfigError(f"unknown Config field(s) {bad}")
    if base is not None and args.preset is None:
        return dataclasses.replace(base, **overrides)
    return preset(args.preset or DEFAULT_PRESET, **overrides)


def _evolve(args) -> int:
    from mjx_quad.config import RESUME_FREE, Config
    if args.resume:
        from mjx_quad import checkpoint
        args.resume = str(checkpoint.resolve_run_dir(args.resume))
        saved = Config.from_dict(checkpoint.read_config(args.resume))
        cfg = _config(args, base=saved)
        diff = checkpoint.config_diff(checkpoint.jsonable(saved.to_dict()),
                                      checkpoint.jsonable(cfg.to_dict()), ignore=RESUME_FREE)
        if diff:
            raise CheckpointError(f"cannot resume {args.resume} with other settings: "
                                  f"{'; '.join(diff)} (leave the options out to use the run's)")
        out = Path(args.out or args.resume)
        what = f"resuming {args.resume}"
    else:
        cfg = _config(args)   # a bad option's error before JAX loads (with the checkpoints)
        from mjx_quad import checkpoint
        out = Path(args.out or f"runs/{args.preset or DEFAULT_PRESET}-s{cfg.seed}-"
                               f"{time.strftime('%Y%m%d-%H%M%S')}")
        if out.exists() and not out.is_dir():
            raise ConfigError(f"-o {out} exists and is not a directory")
        if checkpoint.has_checkpoints(out):
            raise ConfigError(f"{out} already holds a run: continue it with --resume {out}, or "
                              f"choose another -o")
        what = f"preset {args.preset or DEFAULT_PRESET}"
    in_place = args.resume and out.resolve() == Path(args.resume).resolve()
    if not in_place and (out / "result.json").exists():
        raise ConfigError(f"{out} already holds a result: choose another -o")
    print(f"mjx-quad: {what}: population {cfg.population}, {cfg.generations} "
          f"generations, {cfg.trial_seconds:g} s trials x {cfg.trials}, inputs {cfg.inputs} "
          f"({cfg.num_weights} weights), seed {cfg.seed} -> {out}", flush=True)
    start_backend()
    from mjx_quad.evolution import evolve
    try:
        result = evolve(cfg, progress=lambda line: print(line, flush=True), checkpoint_dir=out,
                        resume=args.resume)
    except KeyboardInterrupt as e:
        if isinstance(e, Interrupted) or not checkpoint.has_checkpoints(out):
            raise
        # stopped at once (a second Ctrl-C): the newest finished checkpoint is intact
        raise Interrupted(checkpoint.list_steps(out)[-1], out, "SIGINT") from None
    result.save(out)
    t = result.timing
    first = ("no chunk left to run" if t["first_chunk_s"] is None
             else f"first chunk {t['first_chunk_s']:.1f} s with its compile")
    age = _process_age_s()
    print(f"wrote {out}  (best distance {result.history['best_distance'].max():.3f} "
          f"{result.config.unit}, "
          f"{t['wall_s']:.0f} s: {first}, checkpoints {t['checkpoint_s']:.1f} s, "
          f"re-trials {t['retrial_s']:.1f} s"
          + ("" if age is None else f"; {age:.0f} s since the process started, imports and all")
          + ")")
    return 0


_BACKEND: list[threading.Thread] = []   # the thread `start_backend` started, once


def start_backend() -> None:
    """Start JAX's default backend in a thread, once the options are known to be good.

    On a GPU machine the backend's start (CUDA's libraries, context and streams, the first
    array, the first compile: 2.4-4.7 s, benchmarks/RESULTS.md, sessions 26-27) otherwise waits
    for the imports of MuJoCo, MJX, orbax and the package (3-6 s), which need none of it; in a
    thread, it runs while they do. Both want Python's lock, so the imports slow down and the
    net gain is smaller: the first program started 0.65 s sooner on average on an H200. The
    backend is the same, so results do not change."""
    if _BACKEND:
        return
    import jax  # noqa: F401  (the main thread imports JAX: a second importer would only wait)

    # not a daemon: a process that ends at once (a bad asset, say) waits for the backend's start
    # rather than tearing JAX down under it
    _BACKEND.append(threading.Thread(target=_warm_backend, name="mjx-quad-backend"))
    _BACKEND[0].start()


def _warm_backend() -> None:
    """The backend's start, the first array and the first compile (`start_backend`'s thread).
    An error here is dropped: the main thread's first array meets it again and raises it."""
    import jax
    try:
        jax.jit(lambda x: x + 1)(jax.numpy.zeros(1)).block_until_ready()
    except Exception:   # noqa: BLE001  (raised again, where it belongs, by the main thread)
        pass


def _process_age_s() -> float | None:
    """Seconds since this process started (Linux's /proc; None elsewhere)."""
    try:
        with open("/proc/self/stat") as f:
            start_ticks = int(f.read().rsplit(")", 1)[1].split()[19])
        with open("/proc/uptime") as f:
            uptime = float(f.read().split()[0])
        return uptime - start_ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def _show(args) -> int:
    from mjx_quad.result import Result
    r = Result.load(args.result)
    c = r.config
    rhythm = ", a neural CPG (no oscillator)" if c.rhythm == "neural" else ""
    print(f"{args.result}: {c.task}, {c.population} x {len(r.history['best'])} generations, "
          f"inputs {c.inputs} ({c.num_weights} weights){rhythm}")
    print(f"best fitness {r.best_fitness:.4f} (generation {r.best_generation}); re-trials: "
          f"{r.fragility['mean']:.3f} +- {r.fragility['std']:.3f} {c.unit}")
    print(world(c))
    if c.leg_choices is not None:
        from mjx_quad import morphology
        print(f"the best genome's legs: {morphology.choice(c, r.best_genome):g}x the asset's")
    return 0


def world(c) -> str:
    """The physical setting of a run in one line: floor, slope, joints, any rough ground, any
    carpet and any other head or legs."""
    line = (f"floor friction {c.friction:g}, pitch {c.pitch:g}, joint strength "
            f"{c.joint_strength:g} N m")
    if c.terrain == "rough":
        by_points = [w for w, v in (("torso", c.box_contact), ("limbs", c.limb_contact))
                     if v == "points"]
        line += (f", rough ground (bumps up to {c.rough_height:g} m"
                 + (f"; {' and '.join(by_points)} colliding by points" if by_points else "") + ")")
    if c.carpet_at is not None:
        line += f", carpet of friction {c.carpet_friction:g} from x = {c.carpet_at:g} m"
    if c.head_mass is not None:
        line += f", head of {c.head_mass:g} kg (the asset's 0.5)"
    if c.leg_scale is not None:
        line += f", legs {c.leg_scale:g}x the asset's"
    if c.leg_choices is not None:
        line += f", legs co-evolved from {', '.join(f'{k:g}' for k in c.leg_choices)}x the asset's"
    return line


def _sweep(args) -> int:
    from mjx_quad.sweep import has_sweep_checkpoint, sweep
    from mjx_quad.sweep_figures import write_figures
    from mjx_quad.sweep_spec import load_spec
    spec = load_spec(args.spec, tiny=args.tiny)
    if args.max_runs is not None and args.max_runs < 1:
        raise ConfigError(f"--max-runs must be a positive integer, got {args.max_runs}")
    if args.resume:
        if args.out and Path(args.out).resolve() != Path(args.resume).resolve():
            raise ConfigError("--resume DIR continues the sweep in DIR: leave -o out")
        out = Path(args.resume)
    else:
        out = Path(args.out or f"runs/sweep-{spec.name}{'-tiny' if args.tiny else ''}-"
                               f"{time.strftime('%Y%m%d-%H%M%S')}")
        if out.exists() and not out.is_dir():
            raise ConfigError(f"-o {out} exists and is not a directory")
        if has_sweep_checkpoint(out):
            raise ConfigError(f"{out} already holds a sweep: continue it with --resume {out}, "
                              "or choose another -o")
    print(f"mjx-quad sweep {spec.name}: grid {spec.grid}, {len(spec.seeds)} seeds, "
          f"{spec.config.generations} generations -> {out}", flush=True)
    start_backend()
    try:
        sr = sweep(spec.config, spec.grid, spec.seeds, name=spec.name, max_runs=args.max_runs,
                   progress=lambda line: print(line, flush=True), checkpoint_dir=out,
                   resume=out if args.resume else None)
    except KeyboardInterrupt as e:
        if not isinstance(e, Interrupted) and not has_sweep_checkpoint(out):
            raise
        name = e.signal_name if isinstance(e, Interrupted) else "SIGINT"
        what = str(e) if isinstance(e, Interrupted) else "SIGINT: stopped at once"
        again = " ".join(["mjx-quad sweep", args.spec, *(["--tiny"] if args.tiny else []),
                          *([f"--max-runs {args.max_runs}"] if args.max_runs else []),
                          "--resume", str(out)])
        print(f"mjx-quad: {what}. Resume with: {again}", file=sys.stderr)
        return 128 + getattr(signal, name, signal.SIGINT)
    sr.save(out)
    write_figures(sr, out)
    for row in sr.point_stats():
        print("  " + "  ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                               for k, v in row.items()))
    print(f"wrote {out} ({sr.wall_s:.0f} s)")
    return 0


def _analysis_errors(fn):
    """Replay, render and analysis refuse bad values with ValueError: one line, exit 2."""
    def run(args) -> int:
        try:
            return fn(args)
        except ValueError as e:
            if isinstance(e, (ConfigError, AssetError, ResultError)):
                raise
            print(f"mjx-quad: error: {e}", file=sys.stderr)
            return 2
    return run


@_analysis_errors
def _analyze(args) -> int:
    from mjx_quad.analysis import analyze
    from mjx_quad.result import Result
    if args.retrials < 1:
        raise ValueError(f"--retrials must be a positive integer, got {args.retrials}")
    r = Result.load(args.result)
    out = Path(args.out) if args.out else Path(args.result) / "analysis"
    compare = tuple(e for e in args.compare.split(",") if e)
    s = analyze(r, out, engine=args.engine, compare=compare, n=args.retrials,
                log=lambda line: print(line, flush=True))
    u = s["unit"]
    print(f"{args.result}: distance {s['distance']:+.3f} {u} on {s['engine']} "
          f"({s['speed']:+.3f} {u}/s), gait {s['gait']['feet']} (feet; {s['gait']['legs']} counting "
          f"shins), fitness {s['best_fitness']:.4f} (generation {s['best_generation']})")
    print(f"wrote pictures and summary.json to {out}")
    return 0


@_analysis_errors
def _gaits(args) -> int:
    from mjx_quad.sweep_gaits import point_census, sweep_gaits, write_csv
    from mjx_quad.replay import check_engine
    from mjx_quad.sweep_result import SweepResult
    check_engine(args.engine)
    sr = SweepResult.load(args.sweep_dir)
    rows = sweep_gaits(sr, args.engine, progress=lambda line: print(line, flush=True))
    census = point_census(sr, rows)
    for p, c in enumerate(census):
        print(f"  {sr.point_label(p)}: {c['gaits']}; swing front/rear: hips {c['front_hip_swing']:.2f}/"
              f"{c['rear_hip_swing']:.2f}, knees {c['front_knee_swing']:.2f}/"
              f"{c['rear_knee_swing']:.2f} rad; duty {c['front_duty']:.2f}/{c['rear_duty']:.2f}; "
              f"rear-led {c['rear_led']} of {c['runs']}")
    d = Path(args.sweep_dir)
    write_csv(rows, d / "gaits.csv")
    write_csv(census, d / "gait_points.csv")
    print(f"wrote {d / 'gaits.csv'} and {d / 'gait_points.csv'}")
    return 0


@_analysis_errors
def _transfer(args) -> int:
    from mjx_quad import sweep_transfer
    from mjx_quad.sweep_result import SweepResult
    sr = SweepResult.load(args.sweep_dir)
    values, m = sweep_transfer.transfer(sr, args.field, args.retrials, args.engine,
                                        progress=lambda line: print(line, flush=True))
    d = Path(args.sweep_dir)
    csv_path = sweep_transfer.write_csv(sr, args.field, values, m, d / f"transfer_{args.field}.csv")
    png = sweep_transfer.figure(sr, args.field, values, m, d / f"transfer_{args.field}.png")
    print(f"wrote {csv_path} and {png}")
    return 0


@_analysis_errors
def _render(args) -> int:
    from mjx_quad.render import render
    from mjx_quad.result import Result
    try:
        width, height = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        raise ValueError(f"--size expects WIDTHxHEIGHT, got {args.size!r}") from None
    r = Result.load(args.result)
    perturb = None
    if args.steer is not None:
        if not r.config.steered:
            raise ValueError(f"--steer is for a turn or steer result; {args.result} is a "
                             f"{r.config.task} result")
        from mjx_quad.replay import single_perturbation
        perturb = single_perturbation(steer=args.steer)
    path = render(r.config, r.best_genome, args.out, engine=args.engine, fps=args.fps,
                  width=width, height=height, seconds=args.seconds, perturb=perturb)
    print(f"wrote {path}")
    return 0


CACHE_ENV = "MJX_QUAD_COMPILE_CACHE"


def compile_cache() -> str | None:
    """Turn on JAX's persistent compilation cache, so that a second run of the same programs on
    this machine skips their compiles (36-40 s a program on a GPU): in `$MJX_QUAD_COMPILE_CACHE`,
    else `~/.cache/mjx_quad/xla`; `MJX_QUAD_COMPILE_CACHE=0` leaves it off. A cached program is
    the same executable, so results do not change. Returns the directory used."""
    where = os.environ.get(CACHE_ENV, "").strip()
    if where == "0":
        return None
    path = Path(where or Path.home() / ".cache" / "mjx_quad" / "xla").expanduser()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        print(f"mjx-quad: warning: no compilation cache ({e}); set {CACHE_ENV}=0 to silence",
              file=sys.stderr)
        return None
    settings = {"jax_compilation_cache_dir": str(path),
                "jax_persistent_cache_min_compile_time_secs": 2.0}
    if "jax" in sys.modules:
        import jax
        for k, v in settings.items():
            jax.config.update(k, v)
    else:   # JAX reads them when it is imported (not yet, so that a usage error comes at once)
        os.environ.update({k.upper(): str(v) for k, v in settings.items()})
    return str(path)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.command is None:
        args = _parser().parse_args(["evolve", *(argv or [])])
    compile_cache()
    try:
        return {"evolve": _evolve, "show": _show, "sweep": _sweep, "analyze": _analyze,
                "gaits": _gaits, "transfer": _transfer, "render": _render}[args.command](args)
    except (ConfigError, AssetError, ResultError, CheckpointError, OSError,
            MissingPackageError) as e:
        print(f"mjx-quad: error: {e}", file=sys.stderr)
        return 2
    except Interrupted as e:
        print(f"mjx-quad: {e.signal_name}: stopped; the newest checkpoint is of generation "
              f"{e.step}. Resume with: mjx-quad evolve --resume {e.run_dir}", file=sys.stderr)
        return 128 + getattr(signal, e.signal_name, signal.SIGINT)
    except KeyboardInterrupt:
        print("mjx-quad: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
