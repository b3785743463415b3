"""The exceptions this package raises for bad input, in a module that imports nothing heavy, so
that the command line can report them (and its own usage errors) before JAX and MuJoCo load."""

from __future__ import annotations

from pathlib import Path


class ConfigError(ValueError):
    """An invalid configuration value; the message names the field, the value and what is allowed."""


class MissingPackageError(ImportError):
    """A config asks for an optional package that is not installed; the message says what to
    install."""


class AssetError(ValueError):
    """The MJCF file is missing, malformed, or lacks names the code needs."""


class ResultError(ValueError):
    """A saved result that is missing, corrupt or does not match its config."""


class CheckpointError(ValueError):
    """No usable checkpoint, or one that does not belong to the run being resumed."""


class Interrupted(KeyboardInterrupt):
    """A run stopped by SIGINT/SIGTERM at a chunk boundary, after saving a checkpoint."""

    def __init__(self, step: int, run_dir: Path, signal_name: str = "SIGINT"):
        super().__init__(f"{signal_name}: stopped after generation {step}; checkpoint saved in "
                         f"{run_dir}")
        self.step, self.run_dir, self.signal_name = step, Path(run_dir), signal_name
