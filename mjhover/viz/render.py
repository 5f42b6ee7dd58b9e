"""Videos and stills of hover flight from the tracking camera, rendered offscreen.

Video frames carry an overlay: the simulated time (ms), the wingbeat and its phase, the
slow-motion factor (video time over real time: a factor of 66 shows 1 s of flight in 66 s)
and the insect's size (body length, wing span); stills carry the name and the size. Both have
a scale bar bottom left, a round length in mm true at the depth of the insect's centre of
mass (the cameras frame every insect alike, so only the bar and the size tell a fruit fly from
a hawkmoth). The ground is drawn lowered with an insect that falls (never passed through;
:func:`mjhover.insect.model.ground_height_mm`). Rendering is deterministic: the same inputs
give the same bytes on one machine.
:class:`StepFilm` films inside the steps of a simulation that steps whole wingbeats, such as
the Gymnasium environment, by replaying each step on a scratch copy of its state.

The OpenGL backend is chosen when the first frame is requested, never at import
(:func:`mjhover.core.gl.gl_backend`): the user's ``MUJOCO_GL`` wins; with none set, EGL on Linux
without a display, and MuJoCo's own default (GLFW, CGL on macOS) elsewhere. A backend that
cannot make a context here raises :class:`~mjhover.core.errors.RenderingError` (one line:
the backend, why, what works instead); :func:`check_rendering` asks before any work.
"""

from __future__ import annotations

import hashlib
import math
import sys
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import imageio
import mujoco
import numpy as np

from mjhover.analysis.orbit import hover_cycle
from mjhover.core.errors import OutputPathError, ParameterError, RenderingError
from mjhover.core.gl import display_available, gl_backend, prepare_gl_context
from mjhover.core.io import atomic_path, atomic_write
from mjhover.insect.bodystate import perturbation
from mjhover.insect.model import GROUND, check_body, ground_height_mm, insect_size_mm, model_xml
from mjhover.insect.resolved import resolve
from mjhover.physics.callbacks import REGISTRY
from mjhover.physics.guard import DivergenceGuard
from mjhover.physics.simulator import Simulator
from mjhover.spec import InsectSpec

FORMATS = {".mp4": "FFMPEG", ".gif": "GIF"}
# the most frames a video may hold: an .mp4 streams them (100000 play an hour at 25 frames/s);
# a .gif keeps every frame in memory until it is written (5000 at 480 x 480 take 3.5 GB)
MAX_FRAMES = {".mp4": 100_000, ".gif": 5_000}
INSECT_BODY = "body"          # the model's trunk: the scale bar is true at its centre of mass
SCALE_BAR_MAX_FRACTION = 0.3  # the scale bar is at most this fraction of the frame's width
STILL_PHASE = 0.375   # late downstroke (phi_bar - Phi/2 cos 2 pi t/T): wings ahead, spread


def slow_motion(period: float, frames_per_wingbeat: float, fps: float) -> float:
    """Video time over real time: how many times slower than life the video plays, for a
    wingbeat period in ms."""
    return frames_per_wingbeat / (fps * period * 1e-3)


def describe_slow_motion(factor: float) -> str:
    """``slow motion 65.6x (1 s of video shows 15.2 ms of flight)``."""
    return f"slow motion {factor:.3g}x (1 s of video shows {1e3 / factor:.3g} ms of flight)"


def scale_bar_mm(at_most: float) -> float:
    """The longest round length (1, 2 or 5 times a power of ten, mm) not above ``at_most``."""
    exponent = math.floor(math.log10(at_most))   # 10**exponent <= at_most: 1 always fits
    mantissa = next((m for m in (5, 2) if m * 10.0**exponent <= at_most * (1 + 1e-9)), 1)
    return float(f"{mantissa * 10.0**exponent:.12g}")


def size_text(spec: InsectSpec) -> tuple[str, str]:
    """The insect's size for an overlay line: label and value (body length, wing span)."""
    length, span = insect_size_mm(spec)
    return "size", f"body {length:.3g} mm, wing span {span:.3g} mm"


def overlay_text(time_ms: float, period: float, factor: float | None,
                 spec: InsectSpec | None = None,
                 title: tuple[str, str] | None = None) -> tuple[str, str]:
    """The overlay's two columns: labels and values (time in ms, period in ms), with the
    insect's size where ``spec`` is given and a first line ``title`` (label, value) where
    given."""
    beats = round(time_ms / period, 9)      # a frame at k periods is wingbeat k + 1, phase 0
    labels, values = ["time", "wingbeat"], [f"{time_ms:.2f} ms",
                                             f"{math.floor(beats) + 1} (phase "
                                             f"{beats - math.floor(beats):.2f})"]
    if factor is not None:
        labels.append("slow motion")
        values.append(f"{factor:.3g}x")
    if spec is not None:
        label, value = size_text(spec)
        labels.append(label)
        values.append(value)
    if title is not None:
        labels.insert(0, title[0])
        values.insert(0, title[1])
    return "\n".join(labels), "\n".join(values)


def _gl_failure(backend: str, why: str) -> RenderingError:
    others = [b for b in ("egl", "osmesa") if b != backend]
    instead = "use " + " or ".join(f"MUJOCO_GL={b}" for b in others)
    if not display_available() and sys.platform.startswith("linux"):
        instead = f"unset MUJOCO_GL (EGL is chosen then) or {instead}"
    return RenderingError(f"MUJOCO_GL: {backend!r} cannot make an OpenGL context here: {why}; "
                          f"{instead}")


def _gl_context(width: int, height: int):
    """A current-able GL context of :func:`gl_backend`'s backend, or
    :class:`~mjhover.core.errors.RenderingError` (one line: the backend, why, what works)."""
    backend = gl_backend()
    prepare_gl_context(backend)
    if backend in ("glfw", "default") and not display_available() and sys.platform.startswith(
            "linux"):
        # GLFW opens an invisible window: without a display it fails, in warnings and a
        # later FatalError, never in a clear exception
        raise _gl_failure(backend, "GLFW opens a window and needs a display, and DISPLAY and "
                          "WAYLAND_DISPLAY are unset")
    with warnings.catch_warnings(record=True) as caught:   # GLFW reports through warnings
        warnings.simplefilter("always")
        try:
            if backend == "egl":
                from mujoco.egl import GLContext
            elif backend == "osmesa":
                from OpenGL import osmesa

                if not osmesa.OSMesaCreateContextExt:   # checked first: a failed GLContext
                    raise _gl_failure(backend, "the OSMesa library (libOSMesa) is not "
                                      "installed (apt-get install libosmesa6)")
                from mujoco.osmesa import GLContext
            else:
                from mujoco.gl_context import GLContext
            context = GLContext(width, height)
            window = True
            if backend not in ("egl", "osmesa"):   # GLFW: is there a window to draw in?
                import glfw

                context.make_current()
                window = bool(glfw.get_current_context())
        except RenderingError:
            raise
        except Exception as exc:   # ImportError, RuntimeError, PyOpenGL's errors, ...
            raise _gl_failure(backend, _one_line(f"{type(exc).__name__}: {exc}")) from None
    if not window:
        said = next((_one_line(str(w.message)) for w in caught), "no window")
        raise _gl_failure(backend, f"GLFW could not open its window ({said})")
    return context


def _one_line(text: str) -> str:
    return " ".join(text.split())


def check_rendering() -> None:
    """Make (and free) a tiny offscreen context of the chosen backend, so that a command can
    refuse before any work where frames cannot be made here (:class:`RenderingError`)."""
    with OffscreenRenderer(mujoco.MjModel.from_xml_string("<mujoco/>"), 8, 8):
        pass


class OffscreenRenderer:
    """RGB frames of a model's named camera, with the backend of :func:`gl_backend`.

    The offscreen path of ``mujoco.Renderer``, whose backend is fixed when ``mujoco`` is
    imported; use as a context manager.
    """

    def __init__(self, model: mujoco.MjModel, height: int, width: int):
        self.model = model
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        self._gl = _gl_context(width, height)
        try:
            self._gl.make_current()
            self._scene = mujoco.MjvScene(model, maxgeom=10000)
            self.option = mujoco.MjvOption()   # what is drawn (geom groups, flags)
            self._camera = mujoco.MjvCamera()
            try:
                self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150
                                              if width >= 600 else
                                              mujoco.mjtFontScale.mjFONTSCALE_100)
            except mujoco.FatalError as exc:   # the context made is not a usable GL one
                raise _gl_failure(gl_backend(), _one_line(str(exc))) from None
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)
        except BaseException:
            self._gl.free()
            raise
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self.px_per_mm: float | None = None   # at the insect, set by update_scene
        self._lowest = math.inf               # the insect's lowest height so far (mm)
        self._pixels = np.empty((height, width, 3), dtype=np.uint8)

    def update_scene(self, data: mujoco.MjData, camera: str) -> None:
        """Take the scene from ``data`` as seen by the model's camera ``camera``; with it the
        scale at the insect (its centre of mass' depth in the view) for the scale bar."""
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        camid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        self._camera.fixedcamid = camid
        mujoco.mjv_updateScene(self.model, data, self.option, None, self._camera,
                               mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        self.px_per_mm = None
        body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, INSECT_BODY)
        if body >= 0:
            self._follow_ground(float(data.subtree_com[body][2]))
        if body >= 0 and camid >= 0:
            forward = -data.cam_xmat[camid].reshape(3, 3)[:, 2]     # cameras look along -z
            depth = float(np.dot(data.subtree_com[body] - data.cam_xpos[camid], forward))
            fovy = np.radians(self.model.cam_fovy[camid])
            if depth > 0:
                self.px_per_mm = self._rect.height / (2 * depth * np.tan(fovy / 2))

    def _follow_ground(self, height_mm: float) -> None:
        """Lower the drawn ground with a falling insect (:func:`ground_height_mm`); the
        lowest height seen is this renderer's memory, :meth:`reset_ground` forgets it."""
        ground = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, GROUND)
        if ground < 0:
            return
        self._lowest = min(self._lowest, height_mm)
        z = ground_height_mm(self.model.stat.extent, self._lowest)
        for i in range(self._scene.ngeom):
            geom = self._scene.geoms[i]
            if geom.objtype == mujoco.mjtObj.mjOBJ_GEOM and geom.objid == ground:
                geom.pos[2] = z

    def reset_ground(self) -> None:
        """Put the drawn ground back at its height below the hover point."""
        self._lowest = math.inf

    def render(self, overlay: tuple[str, str] | None = None,
               scale_bar: bool = True) -> np.ndarray:
        """The frame, (height, width, 3) uint8, top row first; ``overlay`` is text in two
        columns (labels, values; lines split by newlines) drawn top left; ``scale_bar`` draws
        a bar of a round length in mm bottom left, true at the insect's depth (where the
        scene has an insect body)."""
        self._gl.make_current()
        mujoco.mjr_render(self._rect, self._scene, self._context)
        if overlay is not None:
            mujoco.mjr_overlay(mujoco.mjtFont.mjFONT_NORMAL, mujoco.mjtGridPos.mjGRID_TOPLEFT,
                               self._rect, overlay[0], overlay[1], self._context)
        if scale_bar and self.px_per_mm is not None:   # after the overlay's 2-D set-up
            self._draw_scale_bar(self.px_per_mm)
        mujoco.mjr_readPixels(self._pixels, None, self._rect, self._context)
        return np.flipud(self._pixels).copy()

    def _draw_scale_bar(self, px_per_mm: float) -> None:
        length = scale_bar_mm(SCALE_BAR_MAX_FRACTION * self._rect.width / px_per_mm)
        bar = max(1, round(length * px_per_mm))
        margin, label, thick, tick = 12, self._context.charHeight + 4, 5, 14
        backing = mujoco.MjrRect(margin - 8, margin - 6, bar + 16, label + tick + 10)
        mujoco.mjr_rectangle(backing, 0.93, 0.94, 0.92, 1.0)
        mujoco.mjr_label(mujoco.MjrRect(margin, margin, bar, label), mujoco.mjtFont.mjFONT_NORMAL,
                         f"{length:g} mm", 0.93, 0.94, 0.92, 1.0, 0.05, 0.05, 0.05,
                         self._context)
        y = margin + label + 2
        for rect in (mujoco.MjrRect(margin, y + (tick - thick) // 2, bar, thick),
                     mujoco.MjrRect(margin, y, 2, tick), mujoco.MjrRect(margin + bar - 2, y, 2,
                                                                         tick)):
            mujoco.mjr_rectangle(rect, 0.05, 0.05, 0.05, 1.0)

    def close(self) -> None:
        self._context.free()
        self._gl.free()

    def __enter__(self) -> OffscreenRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def frame_steps(spec: InsectSpec, frames_per_wingbeat: int) -> int:
    """Timesteps between the frames of :func:`render_flight`."""
    return max(1, spec.simulation.steps_per_wingbeat // frames_per_wingbeat)


def flight_slow_motion(spec: InsectSpec, frames_per_wingbeat: int, fps: int) -> float:
    """The slow-motion factor of :func:`render_flight`'s video (frames fall on timesteps, so
    the frames per wingbeat are ``steps_per_wingbeat / frame_steps``)."""
    per_wingbeat = spec.simulation.steps_per_wingbeat / frame_steps(spec, frames_per_wingbeat)
    return slow_motion(resolve(spec).period_ms, per_wingbeat, fps)


@contextmanager
def video_writer(out: str | Path, fps: int) -> Iterator[Callable[[np.ndarray], None]]:
    """A video (.mp4 or .gif, the suffix says which) filled frame by frame without keeping
    the frames: the block gets the append function; the file appears, atomically, when the
    block ends, and none if it raises."""
    out = Path(out)
    if out.suffix not in FORMATS:
        raise OutputPathError(f"out: {out.name!r} must end in .mp4 or .gif")
    kwargs = {"fps": fps} if out.suffix == ".mp4" else {"duration": 1 / fps, "loop": 0}
    with atomic_path(out) as tmp:
        writer = imageio.get_writer(tmp, format=FORMATS[out.suffix], **kwargs)
        try:
            yield writer.append_data
        except BaseException:   # a signal or an error: no file, so encode nothing
            _discard_pending_frames(writer)
            raise
        finally:
            writer.close()


def _discard_pending_frames(writer: Any) -> None:
    """Drop the frames a GIF writer holds until it closes (Pillow's plugin encodes them all
    then: a minute for a few thousand, which a SIGTERM would wait for)."""
    pending = getattr(getattr(writer, "instance", None), "images_to_write", None)
    if isinstance(pending, list):
        pending.clear()


def _hover_simulator(spec: InsectSpec, perturb: dict[str, float] | None,
                     body: str = "free") -> Simulator:
    sim = Simulator(spec, body)
    hover = hover_cycle(spec, body, sim.backend)
    start = dict(hover.state)
    for key, value in perturbation(spec, body, perturb or {}).items():
        start[key] = start.get(key, 0.0) + value
    sim.set_kinematics(hover.kinematics)
    sim.reset(start)
    return sim


def render_flight(spec: InsectSpec, wingbeats: float, out: str | Path,
                  perturb: dict[str, float] | None = None, frames_per_wingbeat: int = 10,
                  fps: int = 25, width: int = 480, height: int = 480,
                  body: str = "free") -> Path:
    """Fly the hover limit cycle (optionally perturbed, Sun's units) and write a video;
    ``body`` ``"free"`` (6-DoF, the default) or ``"planar"`` (sagittal joints).

    The video plays ``frames_per_wingbeat`` frames per wingbeat at ``fps``: slow motion for
    any real insect (:func:`flight_slow_motion`), shown in each frame's overlay with the time
    and the wingbeat. Written atomically; the format follows the suffix (.mp4 or .gif).
    """
    check_body(body)
    per_wingbeat = spec.simulation.steps_per_wingbeat
    steps = frame_steps(spec, frames_per_wingbeat)
    n_frames = round(wingbeats * per_wingbeat / steps)
    if n_frames < 1:
        raise ParameterError(f"wingbeats: {wingbeats:g} wingbeats give no frame at "
                             f"{frames_per_wingbeat} frames per wingbeat; at least "
                             f"{steps / per_wingbeat:g}")
    most = MAX_FRAMES.get(Path(out).suffix)
    if most is not None and n_frames > most:   # an unknown suffix: video_writer says so
        raise ParameterError(f"wingbeats: {wingbeats:g} wingbeats at {frames_per_wingbeat} "
                             f"frames per wingbeat make {n_frames} frames; allowed at most "
                             f"{most} in a {Path(out).suffix} (.mp4 {MAX_FRAMES['.mp4']}, "
                             f".gif {MAX_FRAMES['.gif']}): fly fewer wingbeats or film fewer "
                             "frames per wingbeat")
    factor = flight_slow_motion(spec, frames_per_wingbeat, fps)
    with video_writer(out, fps) as append:   # checks the suffix before any work
        sim = _hover_simulator(spec, perturb, body)
        guard = DivergenceGuard(sim.data, body, from_reset=True)
        model = sim.model
        with OffscreenRenderer(model, height, width) as renderer:
            for _ in range(n_frames):
                sim.step(steps)
                guard.check()
                renderer.update_scene(sim.data, camera="track")
                append(renderer.render(overlay_text(sim.data.time, sim.period, factor,
                                                    spec)))
        sim.close()
    return Path(out)


def _still(spec: InsectSpec, phase: float) -> tuple[Simulator, int]:
    """The free-flight simulator on the hover cycle, stepped to ``phase``; the steps taken."""
    sim = _hover_simulator(spec, None)
    steps = round(phase * sim.steps_per_wingbeat)
    sim.step(steps)
    return sim, steps


def _still_overlay(spec: InsectSpec, phase: float) -> tuple[str, str]:
    species = spec.insect.species
    name = f"{spec.name} ({species})" if species else spec.name
    length, span = insect_size_mm(spec)
    return (f"{name}\nbody length\nwing span",
            f"hover, phase {phase:.2f}\n{length:.3g} mm\n{span:.3g} mm")


def render_still(spec: InsectSpec, out: str | Path, phase: float = STILL_PHASE,
                 width: int = 640, height: int = 480, camera: str = "portrait") -> Path:
    """One PNG frame of the hover limit cycle at ``phase`` (fraction of a wingbeat), with the
    insect's name, body length and wing span in the corner and a scale bar (mm, true at the
    insect's depth). Written atomically."""
    sim, steps = _still(spec, phase)
    with OffscreenRenderer(sim.model, height, width) as renderer:
        renderer.update_scene(sim.data, camera=camera)
        frame = renderer.render(_still_overlay(spec, steps / sim.steps_per_wingbeat))
    sim.close()

    def write(tmp: Path) -> None:
        imageio.imwrite(tmp, frame, format="PNG")

    return atomic_write(Path(out), write)


def still_record(spec: InsectSpec, phase: float = STILL_PHASE) -> dict:
    """What :func:`render_still` draws, machine-independently: the model text's SHA-256, the
    state at the frame (qpos, mm and quaternions; 9 significant digits) and the overlay. A
    shipped picture whose record differs from today's is stale, whatever the GL."""
    sim, steps = _still(spec, phase)
    record = {"model_sha256": hashlib.sha256(
                  model_xml(spec, "free").encode()).hexdigest(),
              "qpos": [float(f"{q:.9g}") for q in sim.data.qpos],
              "overlay": list(_still_overlay(spec, steps / sim.steps_per_wingbeat))}
    sim.close()
    return record


class StepFilm:
    """Frames inside the steps of a simulation that advances in whole steps (such as
    :class:`mjhover.rl.hover_env.HoverEnv`, one wingbeat a step), without touching it.

    Call :meth:`before` with the live ``MjData`` before a step and :meth:`after` once it has
    run: the step is replayed on a scratch copy of the state from before it (with the
    kinematic parameters the step scheduled, which live in ``userdata``) in
    ``frames_per_step`` pieces, rendering after each. The replay must end bitwise on the
    live state, or :meth:`after` raises RuntimeError: the film shows the flight that was
    flown, and the simulation itself is never stepped or changed. Frames go to ``sink``
    (e.g. the append function of :func:`video_writer`) or, without one, to ``frames``;
    ``n_frames`` counts them. The overlay shows the time, the wingbeat, the slow motion, the
    insect's size where ``insect`` (its spec) is given, and ``title`` (label, value) as a first
    line; a scale bar sits bottom left. Use as a context manager. With ``simulator`` (whose
    ``model`` is ``model``) the replay steps as :meth:`Simulator.step` does, on its step grid;
    without, as uniform ``mj_step`` timesteps of ``model``.
    """

    def __init__(self, model: mujoco.MjModel, period: float, frames_per_step: int,
                 fps: int = 25, width: int = 480, height: int = 480, camera: str = "track",
                 wingbeats_per_step: int = 1,
                 sink: Callable[[np.ndarray], None] | None = None,
                 insect: InsectSpec | None = None, title: tuple[str, str] | None = None,
                 simulator: Simulator | None = None):
        if frames_per_step < 1:
            raise ParameterError(f"frames_per_step: must be >= 1, got {frames_per_step}")
        self.model = model
        self.simulator = simulator
        self.period = period
        self.frames_per_step = frames_per_step
        self.fps = fps
        self.camera = camera
        self.insect = insect
        self.title = title
        self.slow_motion = slow_motion(period, frames_per_step / wingbeats_per_step, fps)
        self.frames: list[np.ndarray] = []
        self.n_frames = 0
        self._sink = self.frames.append if sink is None else sink
        self._scratch = mujoco.MjData(model)
        self._renderer = OffscreenRenderer(model, height, width)

    def before(self, data: mujoco.MjData) -> None:
        """Remember the state before a step."""
        mujoco.mj_copyData(self._scratch, self.model, data)

    def after(self, data: mujoco.MjData, nstep: int) -> None:
        """Replay the step of ``nstep`` timesteps just taken, rendering ``frames_per_step``
        frames along it (the last one at the state the step ended on)."""
        scratch = self._scratch
        scratch.userdata[:] = data.userdata
        bounds = np.round(np.linspace(0, nstep, self.frames_per_step + 1)).astype(int)
        for n in np.diff(bounds):
            if n and self.simulator is not None:
                self.simulator.step(int(n), scratch)
            elif n:
                with REGISTRY.installed():
                    mujoco.mj_step(self.model, scratch, nstep=int(n))
            self._sink(self.frame(scratch))
            self.n_frames += 1
        if not (scratch.time == data.time and np.array_equal(scratch.qpos, data.qpos)
                and np.array_equal(scratch.qvel, data.qvel)):
            raise RuntimeError("the replayed step did not end on the simulation's state "
                               "(was it stepped other than by nstep timesteps of mj_step, or of "
                               "the simulator given?)")

    def frame(self, data: mujoco.MjData) -> np.ndarray:
        """One frame of ``data`` as it is now, with the film's overlay (not counted, not sent
        to the sink)."""
        self._renderer.update_scene(data, camera=self.camera)
        return self._renderer.render(overlay_text(data.time, self.period, self.slow_motion,
                                                  self.insect, self.title))

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self) -> StepFilm:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
