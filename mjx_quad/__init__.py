"""mjx_quad: evolve neural-network walking controllers for a simulated quadruped on MuJoCo MJX,
after K. Wiley, "Observations on the Evolution of Neural Networks for the Control of a Simulated
Quadruped Robot".

Importing this package is light: JAX and MJX load with the first module that needs them
(`evolve`, `evaluate` and `retrial` here load at first use), so the command line answers
`--help` and bad options at once. It makes XLA's GPU kernels deterministic
(`--xla_gpu_deterministic_ops=true`) unless `MJX_QUAD_DETERMINISTIC=0` is set, because the flag
must be in place before JAX starts its backend. It has no effect on CPU.
"""

import os as _os

if _os.environ.get("MJX_QUAD_DETERMINISTIC", "1") != "0":
    _flags = _os.environ.get("XLA_FLAGS", "")
    if "xla_gpu_deterministic_ops" not in _flags:
        _os.environ["XLA_FLAGS"] = (_flags + " --xla_gpu_deterministic_ops=true").strip()

# Off-screen rendering (mjx_quad.render) needs an OpenGL backend chosen before MuJoCo is
# imported; without a display, default to EGL when libEGL is installed (MuJoCo's import fails
# if MUJOCO_GL names a library that is missing), else OSMesa when present.
if (_os.name == "posix" and _os.uname().sysname == "Linux" and "MUJOCO_GL" not in _os.environ
        and not _os.environ.get("DISPLAY")):
    import ctypes.util as _cu

    if _cu.find_library("EGL"):
        _os.environ["MUJOCO_GL"] = "egl"
    elif _cu.find_library("OSMesa"):
        _os.environ["MUJOCO_GL"] = "osmesa"

# MJX_QUAD_WARP_DETERMINISTIC=1: Warp's run-to-run deterministic atomics for MJX-Warp's kernels,
# which take the mode when their modules are created, at MJX's import (experimental; see README).
_warp_det = _os.environ.get("MJX_QUAD_WARP_DETERMINISTIC", "").strip()
if _warp_det not in ("", "0", "1"):
    raise ValueError(f"MJX_QUAD_WARP_DETERMINISTIC={_warp_det!r}: use 1 (on) or 0 (off)")
if _warp_det == "1":
    import sys as _sys

    if "mujoco.mjx" in _sys.modules:
        raise ImportError("MJX_QUAD_WARP_DETERMINISTIC=1 must act before mujoco.mjx is imported "
                          "(MJX-Warp's kernels take the mode then): import mjx_quad first")
    try:
        import warp as _wp
    except ImportError as _e:
        raise ImportError("MJX_QUAD_WARP_DETERMINISTIC=1 needs NVIDIA Warp: pip install "
                          "'mujoco-mjx[warp]', or unset the variable") from _e

    _wp.config.deterministic = _wp.DeterministicMode.RUN_TO_RUN

from mjx_quad.config import Config, ConfigError, preset  # noqa: E402
from mjx_quad.result import Result, ResultError  # noqa: E402

__all__ = ["Config", "ConfigError", "Result", "ResultError", "evaluate", "evolve", "preset",
           "retrial"]
__version__ = "0.1.0"

_LAZY = ("evaluate", "evolve", "retrial")   # they need JAX and MJX: imported at first use


def __getattr__(name: str):
    if name in _LAZY:
        from mjx_quad import evolution

        return getattr(evolution, name)
    raise AttributeError(f"module 'mjx_quad' has no attribute {name!r}")
