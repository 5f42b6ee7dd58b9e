"""Videos of hover flight from the tracking camera (headless with MUJOCO_GL=egl)."""

from __future__ import annotations

from pathlib import Path

import imageio
import mujoco
import numpy as np

from mjhover.callbacks import REGISTRY
from mjhover.errors import DivergenceError, SpecError
from mjhover.orbit import hover_cycle
from mjhover.report import _atomic
from mjhover.sim import Simulator
from mjhover.simulate import dimensional_state
from mjhover.spec import InsectSpec

FORMATS = {".mp4": "FFMPEG", ".gif": "GIF"}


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
    sim = Simulator(spec, "free")
    hover = hover_cycle(spec, "free")
    start = dict(hover.state)
    for key, value in dimensional_state(sim, perturb or {}).items():
        start[key] = start.get(key, 0.0) + value
    sim.set_kinematics(hover.kinematics)
    sim.reset(start)
    model = sim.model
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    steps = max(1, sim.steps_per_wingbeat // frames_per_wingbeat)
    n_frames = round(wingbeats * sim.steps_per_wingbeat / steps)
    frames = []
    with mujoco.Renderer(model, height, width) as renderer:
        for _ in range(n_frames):
            with REGISTRY.installed():
                mujoco.mj_step(model, sim.data, nstep=steps)
            state = sim.body_state()
            if not np.all(np.isfinite(sim.data.qpos)):
                raise DivergenceError("state is not finite", sim.data.time, state)
            renderer.update_scene(sim.data, camera="track")
            frames.append(renderer.render().copy())

    def write(tmp: Path) -> None:
        kwargs = {"fps": fps} if out.suffix == ".mp4" else {"duration": 1 / fps, "loop": 0}
        imageio.mimwrite(tmp, frames, format=FORMATS[out.suffix], **kwargs)

    return _atomic(out, write)
