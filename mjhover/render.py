"""Videos of hover flight from the tracking camera, rendered offscreen.

The OpenGL backend is chosen when the first frame is requested, never at import
(:func:`mjhover.gl.gl_backend`): the user's ``MUJOCO_GL`` wins; with none set, EGL on Linux
without a display, and MuJoCo's own default (GLFW, CGL on macOS) elsewhere.
"""

from __future__ import annotations

from pathlib import Path

import imageio
import mujoco
import numpy as np

from mjhover.bodystate import perturbation
from mjhover.callbacks import REGISTRY
from mjhover.errors import SpecError
from mjhover.gl import gl_backend
from mjhover.guard import DivergenceGuard
from mjhover.io import atomic_write
from mjhover.orbit import hover_cycle
from mjhover.simulator import Simulator
from mjhover.spec import InsectSpec

FORMATS = {".mp4": "FFMPEG", ".gif": "GIF"}


def _gl_context(width: int, height: int):
    backend = gl_backend()
    if backend == "egl":
        from mujoco.egl import GLContext
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext
    else:
        from mujoco.gl_context import GLContext
    return GLContext(width, height)


class OffscreenRenderer:
    """RGB frames of a model's named camera, with the backend of :func:`gl_backend`.

    The offscreen path of ``mujoco.Renderer``, whose backend is fixed when ``mujoco`` is
    imported; use as a context manager.
    """

    def __init__(self, model: mujoco.MjModel, height: int, width: int):
        self.model = model
        self._gl = _gl_context(width, height)
        try:
            self._gl.make_current()
            self._scene = mujoco.MjvScene(model, maxgeom=10000)
            self._option = mujoco.MjvOption()
            self._camera = mujoco.MjvCamera()
            self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)
        except BaseException:
            self._gl.free()
            raise
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._pixels = np.empty((height, width, 3), dtype=np.uint8)

    def update_scene(self, data: mujoco.MjData, camera: str) -> None:
        """Take the scene from ``data`` as seen by the model's camera ``camera``."""
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA,
                                                    camera)
        mujoco.mjv_updateScene(self.model, data, self._option, None, self._camera,
                               mujoco.mjtCatBit.mjCAT_ALL, self._scene)

    def render(self) -> np.ndarray:
        """The frame, (height, width, 3) uint8, top row first."""
        self._gl.make_current()
        mujoco.mjr_render(self._rect, self._scene, self._context)
        mujoco.mjr_readPixels(self._pixels, None, self._rect, self._context)
        return np.flipud(self._pixels).copy()

    def close(self) -> None:
        self._context.free()
        self._gl.free()

    def __enter__(self) -> OffscreenRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def render_flight(spec: InsectSpec, wingbeats: float, out: str | Path,
                  perturb: dict[str, float] | None = None, frames_per_wingbeat: int = 10,
                  fps: int = 25, width: int = 480, height: int = 480) -> Path:
    """Fly the hover limit cycle (optionally perturbed, Sun's units) and write a video.

    The video plays ``frames_per_wingbeat`` frames per wingbeat at ``fps``: slow motion for
    any real insect. Written atomically; the format follows the suffix (.mp4 or .gif).
    """
    out = Path(out)
    if out.suffix not in FORMATS:
        raise SpecError(f"--out: {out.name!r} must end in .mp4 or .gif")
    per_wingbeat = spec.simulation.steps_per_wingbeat
    steps = max(1, per_wingbeat // frames_per_wingbeat)
    if round(wingbeats * per_wingbeat / steps) < 1:
        raise SpecError(f"cycles: {wingbeats:g} wingbeats give no frame at "
                        f"{frames_per_wingbeat} frames per wingbeat; at least "
                        f"{steps / per_wingbeat:g}")
    sim = Simulator(spec, "free")
    hover = hover_cycle(spec, "free", sim.backend)
    start = dict(hover.state)
    for key, value in perturbation(spec, "free", perturb or {}).items():
        start[key] = start.get(key, 0.0) + value
    sim.set_kinematics(hover.kinematics)
    sim.reset(start)
    guard = DivergenceGuard(sim.data, "free", from_reset=True)
    model = sim.model
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    n_frames = round(wingbeats * sim.steps_per_wingbeat / steps)
    frames = []
    with OffscreenRenderer(model, height, width) as renderer:
        for _ in range(n_frames):
            with REGISTRY.installed():
                mujoco.mj_step(model, sim.data, nstep=steps)
            guard.check()
            renderer.update_scene(sim.data, camera="track")
            frames.append(renderer.render())

    def write(tmp: Path) -> None:
        kwargs = {"fps": fps} if out.suffix == ".mp4" else {"duration": 1 / fps, "loop": 0}
        imageio.mimwrite(tmp, frames, format=FORMATS[out.suffix], **kwargs)

    return atomic_write(out, write)
