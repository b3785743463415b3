"""Checkpoints of a run with orbax-checkpoint: a state pytree, the history so far (a dict of
arrays) and the config that made them, saved as one atomic step and restored bit for bit.

Layout: `<run_dir>/checkpoints/<step>/{state,history,meta}`. Orbax writes a step into a temporary
directory and renames it into place, so a process killed during a save leaves the previous steps
intact; the unfinished temporary directory is removed when the directory is next opened. The last
`keep` steps are kept. `meta` (JSON) holds the config, the layout of the state and a SHA-256 of
every array, so that a truncated or corrupt step is recognised and skipped on restore instead of
continuing a run from wrong numbers. After the save, `<step>/files.json` records the size and
SHA-256 of each of the step's files, so that a damaged file is found before orbax reads it (a
truncated one made tensorstore's reader threads print tracebacks as the restore failed).

The module knows nothing about the GA: `evolution.evolve` stores a `GAState`, a sweep may store a
state with a leading run axis and a config list. Config comparison (`config_diff`) is by JSON
value, recursively, so it names the differing field (`population`, `runs[3].seed`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import signal
import sys
import threading
import json
import os
import shutil
import time
from pathlib import Path
from typing import Any, Iterable

import jax
import numpy as np

from mjx_quad.config import ADDED_FIELDS
from mjx_quad.errors import CheckpointError, Interrupted  # noqa: F401  (raised from here)

FORMAT = 1
SUBDIR = "checkpoints"
QUARANTINE = "checkpoints-unreadable"
ITEMS = ("state", "history", "meta")
MANIFEST = "files.json"


@dataclasses.dataclass
class Restored:
    step: int                         # the step (generation) the checkpoint was saved at
    state: Any                        # the state pytree, in the structure of the template
    history: dict[str, np.ndarray]    # the history saved with it
    config: Any                       # the config (JSON value) saved with it
    extra: dict[str, Any]             # caller's metadata saved with it
    skipped: list[str]                # why newer steps could not be used (empty: newest used)


def checkpoint_root(run_dir: str | os.PathLike) -> Path:
    return Path(run_dir) / SUBDIR


def resolve_run_dir(path: str | os.PathLike) -> Path:
    """The run directory of `path`: itself, or its parent when `path` is its `checkpoints/`."""
    path = Path(path)
    if path.name == SUBDIR and not (path / SUBDIR).is_dir() and path.parent != path:
        return path.parent
    return path


def list_steps(run_dir: str | os.PathLike) -> list[int]:
    """Finished steps in a run directory, oldest first (without opening orbax)."""
    return _steps_on_disk(checkpoint_root(run_dir))


def has_checkpoints(run_dir: str | os.PathLike) -> bool:
    return bool(list_steps(run_dir))


def read_config(run_dir: str | os.PathLike) -> Any:
    """The config saved with the newest step whose metadata can be read (no arrays are read)."""
    root = checkpoint_root(run_dir)
    for step in reversed(_steps_on_disk(root)):
        try:
            return _read_meta(root / str(step))["config"]
        except (OSError, ValueError, KeyError):
            continue
    raise CheckpointError(f"{run_dir} holds no readable checkpoint ({root} has no finished step)")


class Checkpoints:
    """The checkpoints of one run directory. Use as a context manager (or call `close`)."""

    def __init__(self, run_dir: str | os.PathLike, keep: int = 3):
        if keep < 1:
            raise ValueError(f"keep={keep}: keep at least one checkpoint")
        self.run_dir = Path(run_dir)
        self.root = checkpoint_root(run_dir).absolute()    # orbax needs an absolute path
        if self.run_dir.exists() and not self.run_dir.is_dir():
            raise CheckpointError(f"run directory {self.run_dir} exists and is not a directory")
        self.root.mkdir(parents=True, exist_ok=True)
        self._keep, self._opened = keep, None

    @property
    def _manager(self):
        """orbax's manager, opened at the first save or restore: orbax's import and set-up take
        about 0.8 s, which on a GPU then overlap the device's next chunk."""
        if self._opened is None:
            ocp = self._ocp
            options = ocp.CheckpointManagerOptions(
                max_to_keep=self._keep, create=True, cleanup_tmp_directories=True,
                enable_async_checkpointing=False)
            self._opened = ocp.CheckpointManager(self.root, options=options, item_names=ITEMS)
        return self._opened

    @property
    def _ocp(self):
        import orbax.checkpoint as ocp

        return ocp

    def __enter__(self) -> "Checkpoints":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._opened is not None:
            self._opened.close()

    def steps(self) -> list[int]:
        """Finished steps on disk, oldest first."""
        return _steps_on_disk(self.root)

    def save(self, step: int, state: Any, history: dict[str, Any], config: Any,
             extra: dict[str, Any] | None = None) -> Path:
        """Save one step atomically; returns its directory. `state` and `history` are moved to
        the host first; `config` must be JSON-serialisable (tuples become lists)."""
        ocp = self._ocp
        state = jax.device_get(state)
        history = {k: np.asarray(v) for k, v in history.items()}
        meta = {"format": FORMAT, "step": int(step), "config": jsonable(config),
                "extra": jsonable(extra or {}), "layout": _layout(state),
                "state_sha256": digest(state), "history_sha256": digest(history),
                "saved_at": time.strftime("%Y-%m-%d %H:%M:%S")}
        items = {"state": ocp.args.StandardSave(state), "meta": ocp.args.JsonSave(meta)}
        # orbax cannot save an empty tree; an empty history is restored as {}
        if history:
            items["history"] = ocp.args.StandardSave(history)
        self._manager.save(int(step), args=ocp.args.Composite(**items), force=True)
        self._manager.wait_until_finished()
        path = self.root / str(int(step))
        _write_manifest(path)
        return path

    def restore(self, template: Any, config: Any = None, ignore: Iterable[str] = ()) -> Restored:
        """The newest step that reads back intact, restored into `template`'s structure (a pytree
        of arrays or `jax.ShapeDtypeStruct`s).

        With `config`, a checkpoint saved with another config (fields in `ignore` aside) raises
        CheckpointError naming the differences. A newer step that cannot be read, or whose arrays
        do not match their recorded checksums, is moved to `<run_dir>/checkpoints-unreadable/`
        (so the run can write that step again) and reported in `Restored.skipped`.
        """
        steps = self.steps()
        if not steps:
            raise CheckpointError(f"{self.run_dir} holds no checkpoint to resume from "
                                  f"({self.root} has no finished step)")
        skipped = []
        for step in reversed(steps):
            path = self.root / str(step)
            try:
                meta = _read_meta(path)
            except (OSError, ValueError, KeyError) as e:
                skipped.append(self._quarantine(step, f"metadata unreadable ({_short(e)})"))
                continue
            if config is not None:
                diff = config_diff(meta["config"], jsonable(config), ignore=ignore)
                if diff:
                    raise CheckpointError(
                        f"checkpoint {path} was saved by a different config: {'; '.join(diff)}; "
                        f"resume with the run's own config or use another run directory")
            problem = _layout_diff(meta["layout"], _layout(template))
            if problem:
                raise CheckpointError(f"checkpoint {path} holds a state of another layout: "
                                      f"{problem}")
            if damaged := _manifest_problem(path):
                skipped.append(self._quarantine(step, damaged))
                continue
            try:
                state, history = self._read_arrays(step, template, meta)
            except Exception as e:  # orbax/tensorstore raise many kinds on a damaged file
                skipped.append(self._quarantine(step, _short(e)))
                continue
            return Restored(step=step, state=state, history=history, config=meta["config"],
                            extra=meta.get("extra", {}), skipped=skipped)
        raise CheckpointError(f"no checkpoint in {self.root} could be read: {'; '.join(skipped)}")

    def _read_arrays(self, step: int, template: Any, meta: dict) -> tuple[Any, dict]:
        ocp = self._ocp
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, template)
        items = {"state": ocp.args.StandardRestore(abstract)}
        if (self.root / str(step) / "history").exists():
            items["history"] = ocp.args.StandardRestore()
        r = self._manager.restore(step, args=ocp.args.Composite(**items))
        state = jax.device_get(r["state"])
        history = ({k: np.asarray(v) for k, v in r["history"].items()}
                   if "history" in items else {})
        if digest(state) != meta["state_sha256"]:
            raise CheckpointError("state arrays do not match their checksum")
        if digest(history) != meta["history_sha256"]:
            raise CheckpointError("history arrays do not match their checksum")
        return state, history

    def _quarantine(self, step: int, why: str) -> str:
        src = self.root / str(step)
        dst = self.run_dir / QUARANTINE / f"{step}-{time.strftime('%Y%m%d-%H%M%S')}"
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(src), str(dst))
        self._manager.reload()
        return f"checkpoint {src} is unreadable ({why}); moved to {dst}"


def config_diff(saved: Any, given: Any, ignore: Iterable[str] = (), path: str = "") -> list[str]:
    """Human-readable differences of two JSON values: ['population: checkpoint 6, given 8'].
    A config field that a checkpoint lacks because it is older than the field is no difference
    when the given value is the one the older code ran with (`config.ADDED_FIELDS`)."""
    ignore = set(ignore)
    if isinstance(saved, dict) and isinstance(given, dict):
        out = []
        for k in sorted(set(saved) | set(given), key=str):
            if k in ignore:
                continue
            name = f"{path}.{k}" if path else str(k)
            if k not in saved and k in ADDED_FIELDS and given[k] == jsonable(ADDED_FIELDS[k]):
                continue
            if k not in saved or k not in given:
                which = "checkpoint" if k not in saved else "given config"
                out.append(f"{name}: absent from the {which}")
            else:
                out += config_diff(saved[k], given[k], ignore, name)
        return out
    if isinstance(saved, list) and isinstance(given, list) and len(saved) == len(given):
        out = []
        for i, (a, b) in enumerate(zip(saved, given)):
            out += config_diff(a, b, ignore, f"{path}[{i}]")
        return out
    return [] if saved == given else [f"{path or 'config'}: checkpoint {saved!r}, given {given!r}"]


def _steps_on_disk(root: Path) -> list[int]:
    if not root.is_dir():
        return []
    return sorted(int(p.name) for p in root.iterdir()
                  if p.is_dir() and p.name.isdigit() and (p / "meta").is_dir())


def _files(path: Path) -> dict[str, tuple[int, str]]:
    """Size and SHA-256 of each file of a step directory (the manifest and its temporary aside)."""
    out = {}
    for f in sorted(path.rglob("*")):
        if f.is_file() and not f.name.startswith(MANIFEST):
            out[f.relative_to(path).as_posix()] = (f.stat().st_size,
                                                   hashlib.sha256(f.read_bytes()).hexdigest())
    return out


def _write_manifest(path: Path) -> None:
    tmp = path / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps(_files(path)))
    os.replace(tmp, path / MANIFEST)      # a kill before this leaves no manifest: not checked


def _manifest_problem(path: Path) -> str | None:
    """What differs from the step's manifest (None when it matches, or there is none: a step
    saved before manifests, or killed before its manifest was written)."""
    try:
        saved = json.loads((path / MANIFEST).read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as e:
        return f"its file manifest is unreadable ({_short(e)})"
    if not isinstance(saved, dict):
        return "its file manifest is not an object"
    now = _files(path)
    for name, (size, sha) in sorted(saved.items()):
        if name not in now:
            return f"file {name} is missing"
        if now[name][0] != size:
            return f"file {name} has {now[name][0]} bytes, {size} when saved"
        if now[name][1] != sha:
            return f"file {name} differs from when it was saved"
    return None


def _read_meta(path: Path) -> dict:
    meta = json.loads((path / "meta" / "metadata").read_text())
    if not isinstance(meta, dict):
        raise ValueError(f"checkpoint metadata is a {type(meta).__name__}, not an object")
    if meta.get("format") != FORMAT:
        raise ValueError(f"checkpoint format {meta.get('format')!r}, expected {FORMAT}")
    for k in ("step", "config", "layout", "state_sha256", "history_sha256"):
        meta[k]  # noqa: B018 - KeyError if absent
    return meta


def jsonable(x: Any) -> Any:
    """`x` as it reads back from JSON (tuples become lists)."""
    return json.loads(json.dumps(x))


def _leaves(tree: Any) -> list[tuple[str, Any]]:
    flat, _ = jax.tree_util.tree_flatten_with_path(tree)
    return [(jax.tree_util.keystr(p), x) for p, x in flat]


def _layout(tree: Any) -> dict[str, list]:
    """{key path: [shape, dtype]} of a pytree of arrays or ShapeDtypeStructs."""
    return {k: [list(getattr(x, "shape", np.shape(x))),
                str(np.dtype(getattr(x, "dtype", np.asarray(x).dtype)))] for k, x in _leaves(tree)}


def _layout_diff(saved: dict, expected: dict) -> str:
    if set(saved) != set(expected):
        return (f"fields {sorted(set(saved) ^ set(expected))} are in one of checkpoint and "
                f"run but not the other")
    bad = [f"{k} {tuple(saved[k][0])} {saved[k][1]} (expected {tuple(expected[k][0])} "
           f"{expected[k][1]})" for k in sorted(saved) if saved[k] != expected[k]]
    return ", ".join(bad)


def digest(tree: Any) -> str:
    """SHA-256 over the key paths, dtypes, shapes and bytes of a pytree's array leaves."""
    h = hashlib.sha256()
    for k, x in sorted(_leaves(tree)):
        a = np.ascontiguousarray(np.asarray(x))
        h.update(f"{k}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _short(e: BaseException) -> str:
    text = " ".join(str(e).split()) or type(e).__name__
    return text if len(text) <= 200 else text[:197] + "..."


class StopOnSignal:
    """Context manager: while active (and `enabled`, in the main thread), the first SIGINT or
    SIGTERM only sets `requested`, so the loop can finish its chunk and checkpoint; a second
    SIGINT raises KeyboardInterrupt at once (after a save in `protect`). The previous handlers
    come back on exit."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, enabled: bool = True):
        self.enabled = enabled and threading.current_thread() is threading.main_thread()
        self.requested = False
        self.signal_name = ""
        self._old: dict = {}
        self._saving = False
        self._abort = False

    @contextlib.contextmanager
    def protect(self):
        """A block (a checkpoint save) that a second SIGINT does not cut short: it stops the run
        when the block is done."""
        self._saving = True
        try:
            yield
        finally:
            self._saving = False
        if self._abort:
            raise KeyboardInterrupt

    def _handle(self, signum, frame) -> None:
        if self.requested and signum == signal.SIGINT:
            if self._saving:
                self._abort = True
                return
            raise KeyboardInterrupt
        self.requested = True
        self.signal_name = signal.Signals(signum).name
        print(f"mjx-quad: {self.signal_name} received: stopping at the end of this chunk of "
              "generations to save a checkpoint (Ctrl-C again to stop at once)",
              file=sys.stderr, flush=True)

    def __enter__(self) -> "StopOnSignal":
        if self.enabled:
            for s in self.SIGNALS:
                self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old.clear()
