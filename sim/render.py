"""An animated GIF of the simulated motion, rendered by MuJoCo offscreen.

Rendering needs OpenGL: headless, that is EGL (``MUJOCO_GL=egl``, Debian's libegl1 and
libegl-mesa0). Verification never depends on it; a failure here is reported, not fatal.
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco  # type: ignore[import-untyped]
import numpy as np
from PIL import Image

from linkwright.sim.verify import Verification

_FRAMES = 60
_SIZE = (960, 720)  # width, height [px]


class RenderError(RuntimeError):
    """Rendering is not available here (no OpenGL context)."""


def render_animation(v: Verification, path: Path, frames: int = _FRAMES) -> Path:
    """Write the motion, seen from the front (along -z), as a looping GIF at ``path``."""
    m = v.built.model
    width, height = _SIZE
    m.vis.global_.offwidth = max(m.vis.global_.offwidth, width)
    m.vis.global_.offheight = max(m.vis.global_.offheight, height)
    try:
        renderer = mujoco.Renderer(m, height=height, width=width)
    except Exception as exc:  # MuJoCo raises bare errors for a missing GL context
        raise RenderError(
            f"cannot render ({exc}); set MUJOCO_GL=egl with libegl1 installed"
        ) from exc
    try:
        d = mujoco.MjData(m)
        qpos = v.trajectory.qpos
        picks = np.unique(np.linspace(0, len(qpos) - 1, frames).round().astype(int))
        camera = _camera(m, d, qpos[picks], width / height)
        options = mujoco.MjvOption()
        options.sitegroup[:] = 0  # the measuring sites are not parts
        images = []
        for i in picks:
            d.qpos[:] = qpos[i]
            mujoco.mj_forward(m, d)
            renderer.update_scene(d, camera=camera, scene_option=options)
            images.append(Image.fromarray(renderer.render()))
    finally:
        renderer.close()
    duration_s = float(v.trajectory.time_s[-1]) if len(v.trajectory.time_s) else 1.0
    frame_ms = max(20, int(1000 * duration_s / max(len(images), 1)))
    images[0].save(path, save_all=True, append_images=images[1:], duration=frame_ms, loop=0)
    return path


def _camera(
    m: mujoco.MjModel, d: mujoco.MjData, qpos: np.ndarray, aspect: float
) -> mujoco.MjvCamera:
    """A camera looking down -z (the design's plane face on, y up) that frames every pose."""
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    # The corners of every geom's bounding box (geom frame) at every frame, in the world.
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    corners = m.geom_aabb[:, None, :3] + signs[None] * m.geom_aabb[:, None, 3:]  # (G, 8, 3)
    for q in qpos:
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        rot = d.geom_xmat.reshape(-1, 3, 3)
        world = np.einsum("gij,gkj->gki", rot, corners) + d.geom_xpos[:, None]
        lo = np.minimum(lo, world.reshape(-1, 3).min(axis=0))
        hi = np.maximum(hi, world.reshape(-1, 3).max(axis=0))
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = 0.5 * (lo + hi)
    camera.azimuth = 90.0  # image up is +y
    camera.elevation = -90.0
    half_fov = math.radians(0.5 * float(m.vis.global_.fovy))
    extent_x, extent_y = hi[0] - lo[0], hi[1] - lo[1]
    camera.distance = 0.55 * max(extent_y, extent_x / aspect) / math.tan(half_fov) + hi[2]
    return camera
