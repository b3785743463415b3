"""MuJoCo MJX, imported without the line MJX prints when its optional Warp backend is absent
("Failed to import warp"). The package's modules import `mjx` from here."""

import contextlib
import io

with contextlib.redirect_stdout(io.StringIO()):
    from mujoco import mjx

__all__ = ["mjx"]
