"""Videos of a genome walking (paper: Figures 3 and 7, an amble and a bound), rendered off-screen
with `mujoco.Renderer` from the MJCF's `track` camera, which follows the torso's centre of mass.

Off-screen OpenGL without a display: set `MUJOCO_GL=egl` (GPU machines, or Mesa's EGL) or
`MUJOCO_GL=osmesa` (software; Debian/Ubuntu package `libosmesa6`) before MuJoCo is imported.
Importing `mjx_quad` on Linux with neither `MUJOCO_GL` nor `DISPLAY` set picks `egl`.

A pitched floor is simulated by tilting gravity (`body.gravity`), so the floor in the picture is
level and the robot leans into the slope: the video is in the floor's frame.
"""

from __future__ import annotations

import contextlib
import math
import numbers
import os
from pathlib import Path

import mujoco
import numpy as np

from mjx_quad import body, morphology, terrain
from mjx_quad.config import TIMESTEP

CAMERA = "track"


class RenderError(ValueError):
    """Off-screen rendering is not available, or the output cannot be written."""


def _renderer(m: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
    w, h = m.vis.global_.offwidth, m.vis.global_.offheight
    if not (0 < width <= w and 0 < height <= h):
        raise RenderError(f"image size {width}x{height} is invalid: at most {w}x{h} (the MJCF's "
                          f"offscreen buffer)")
    try:
        return mujoco.Renderer(m, height=height, width=width)
    except Exception as e:  # GL context creation fails with several exception types
        gl = os.environ.get("MUJOCO_GL", "(unset)")
        raise RenderError(f"cannot create an off-screen OpenGL context (MUJOCO_GL={gl}): "
                          f"{str(e).splitlines()[0] if str(e) else type(e).__name__}; set "
                          f"MUJOCO_GL=egl or MUJOCO_GL=osmesa (apt-get install libosmesa6) "
                          f"before starting Python") from None


CARPET_RGBA = (0.55, 0.22, 0.18, 1.0)
CARPET_LENGTH = 50.0   # m drawn beyond `carpet_at` (the physics' carpet goes on for ever)


def frames(qpos: np.ndarray, every: int = 8, width: int = 320, height: int = 240,
           physics: body.Physics | None = None, carpet_at: float | None = None,
           ground: np.ndarray | None = None, leg_scale: float | None = None) -> np.ndarray:
    """(F, height, width, 3) uint8 images of recorded (T, 15) poses, one per `every` steps; the
    floor from `carpet_at` on drawn as carpet (`Config.carpet_at`), if given, the rough ground
    of heights `ground` (`replay.Trajectory.ground`), if given, and the legs `leg_scale` times
    the asset's (`Config.leg_scale`)."""
    m = body.load_mj_model(terrain="flat" if ground is None else "rough", leg_scale=leg_scale)
    if physics is not None:
        m = body.apply_physics_native(m, physics)
    if ground is not None:   # before the renderer is made: it uploads the height field then
        terrain.lay(m, ground)
    d = mujoco.MjData(m)
    r = _renderer(m, width, height)
    out = []
    try:
        for q in qpos[::every]:
            d.qpos[:] = q
            mujoco.mj_forward(m, d)
            r.update_scene(d, camera=CAMERA)
            if carpet_at is not None:
                _draw_carpet(r.scene, carpet_at)
            out.append(r.render().copy())
    finally:
        r.close()
    return np.stack(out)


def _draw_carpet(scene: mujoco.MjvScene, carpet_at: float) -> None:
    """A thin visual slab on the floor from x = `carpet_at` on (no physics: the carpet is a
    friction, `body.on_carpet`)."""
    if scene.ngeom >= scene.maxgeom:
        return
    half = CARPET_LENGTH / 2
    mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_BOX,
                        np.array([half, half, 0.001]), np.array([carpet_at + half, 0.0, 0.001]),
                        np.eye(3).ravel(), np.array(CARPET_RGBA, np.float32))
    scene.ngeom += 1


def write(images: np.ndarray, path: str | os.PathLike, fps: float) -> Path:
    """Write frames as MP4 (imageio-ffmpeg) or GIF (pillow), chosen by the file's suffix."""
    import imageio.v3 as iio
    path = Path(path)
    suffix = _video_suffix(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp" + suffix)   # renamed into place when whole
    try:
        if suffix == ".gif":
            iio.imwrite(tmp, images, extension=".gif", duration=1000.0 / fps, loop=0)
        else:
            with _ffmpeg_without_preexec():
                iio.imwrite(tmp, images, extension=".mp4", fps=fps, codec="libx264",
                            macro_block_size=8)
        os.replace(tmp, path)
    except (OSError, ValueError, RuntimeError) as e:
        tmp.unlink(missing_ok=True)
        raise RenderError(f"cannot write {path}: {e}") from None
    except BaseException:       # a Ctrl-C: no half-written video left behind
        tmp.unlink(missing_ok=True)
        raise
    return path


_NO_PREEXEC = "IMAGEIO_FFMPEG_NO_PREVENT_SIGINT"


@contextlib.contextmanager
def _ffmpeg_without_preexec():
    """imageio-ffmpeg starts ffmpeg with `preexec_fn=os.setpgrp` (to keep Ctrl-C from it), which
    makes Python fork and run code in the child of a multithreaded JAX process: JAX warns of a
    deadlock, rightly. Without it ffmpeg starts by a plain spawn, and a Ctrl-C reaches it too."""
    old = os.environ.get(_NO_PREEXEC)
    os.environ[_NO_PREEXEC] = "1"
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(_NO_PREEXEC, None)
        else:
            os.environ[_NO_PREEXEC] = old


def _video_suffix(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise RenderError(f"video path {path} must end in .mp4 or .gif")
    return suffix


def render(cfg, genome, path: str | os.PathLike, engine: str = "native", fps: float = 25.0,
           width: int = 320, height: int = 240, seconds: float | None = None,
           perturb=None) -> Path:
    """Replay `genome` for one trial of `cfg` (see `replay.replay`) and write it as a video."""
    from mjx_quad import replay as replay_lib
    if not (isinstance(fps, numbers.Real) and math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    if seconds is not None and not (isinstance(seconds, numbers.Real) and math.isfinite(seconds)
                                    and seconds >= TIMESTEP):
        raise ValueError(f"seconds must be at least one time step ({TIMESTEP} s), or None for the "
                         f"whole trial; got {seconds!r}")
    if min(width, height) < 1:
        raise ValueError(f"width and height must be positive, got {width}x{height}")
    _video_suffix(Path(path))                     # before the replay, not after it
    replay_lib.check_engine(engine)
    every = max(1, int(round(1.0 / (fps * TIMESTEP))))
    traj = replay_lib.replay(cfg, genome, engine=engine, perturb=perturb)
    cfg, genome = morphology.fixed(cfg, genome)   # co-evolved legs: draw the genome's own
    qpos = traj.qpos if seconds is None else traj.qpos[: int(round(seconds / TIMESTEP))]
    images = frames(qpos, every, width, height, body.physics_from_config(cfg), cfg.carpet_at,
                    traj.ground, cfg.leg_scale)
    return write(images, path, 1.0 / (every * TIMESTEP))
