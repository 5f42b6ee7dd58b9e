"""MuJoCo's interactive viewer on the hover limit cycle, with the aerodynamics and wing drive live.

``mjhover view INSECT`` opens ``mujoco.viewer.launch_passive`` on a simulator started on the
hover cycle (:func:`mjhover.analysis.orbit.hover_cycle`), and mjhover steps it in its own loop:
under the
viewer's lock, inside ``REGISTRY.installed()`` (so the callbacks apply the air loads and drive
the wings), then ``viewer.sync()`` outside the callbacks. A real wingbeat lasts 6 to 40 ms,
so the flight runs in slow motion: by default one wingbeat per second of wall time (a slowdown
factor equal to the wingbeat frequency in Hz), or ``slowdown``.

Keys (:data:`KEY_HELP`; in the passive viewer MuJoCo's own Space, arrows and Enter do nothing,
and every letter is one of its rendering shortcuts, so the keys here are not letters):

* Space: pause / resume;
* Right arrow: fly one wingbeat (while paused);
* Up / Down arrow: pitch-rate kick, nose up / nose down (q = +-0.2 per wingbeat period);
* Enter: forward-velocity kick (u = +0.1 U);
* Backspace: back onto the hover cycle. MuJoCo's own Reset, bound to the same key, would put
  the insect at the model's rest pose with no wing kinematics; the viewer notices and puts it
  back on the cycle.

Kicks are in Sun's non-dimensional units (:func:`mjhover.insect.bodystate.perturbation`), added to
the current body state. The arrows in the scene are each wing's aerodynamic force
(:meth:`Simulator.aero_wrenches`), drawn from the wing's centre of mass, one body length per
body weight. A flight that leaves hover (pitch or roll beyond 90 deg, or a MuJoCo warning)
pauses, saying why, until Backspace.

The viewer needs a display: on Linux without ``DISPLAY`` or ``WAYLAND_DISPLAY``, or with a
``DISPLAY`` where no X server answers, it refuses at once (exit 2, one line) rather than let
GLFW fail. ``screenshot`` grabs the viewer's window from the X
server (libX11 through ctypes), so it needs an X11 display, such as Xvfb's.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import queue
import threading
import time
from pathlib import Path

import mujoco
import numpy as np

from mjhover.analysis.orbit import hover_cycle
from mjhover.core.errors import MjhoverError, ParameterError, RenderingError
from mjhover.core.gl import display_available
from mjhover.core.io import atomic_write
from mjhover.insect.bodystate import perturbation
from mjhover.insect.kinematics import SIDES
from mjhover.insect.model import GROUND, BodyJoints, ground_height_mm
from mjhover.physics.callbacks import REGISTRY
from mjhover.physics.guard import DivergenceGuard
from mjhover.physics.simulator import Simulator
from mjhover.spec import InsectSpec

# GLFW key codes, as the viewer's key_callback receives them
KEY_SPACE, KEY_ENTER, KEY_BACKSPACE = 32, 257, 259
KEY_RIGHT, KEY_DOWN, KEY_UP = 262, 264, 265

KEYS = {KEY_SPACE: "pause", KEY_RIGHT: "wingbeat", KEY_UP: "nose_up", KEY_DOWN: "nose_down",
        KEY_ENTER: "forward", KEY_BACKSPACE: "reset"}
KICKS = {"nose_up": {"q": 0.2}, "nose_down": {"q": -0.2}, "forward": {"u": 0.1}}
KEY_HELP = (("Space", "pause / resume"),
            ("Right", "one wingbeat (paused)"),
            ("Up / Down", "pitch-rate kick, q = +/-0.2 per T"),
            ("Enter", "forward kick, u = +0.1 U"),
            ("Backspace", "back to the hover cycle"))

MAX_ATTITUDE_DEG = 90.0   # beyond this pitch or roll the flight has left hover: pause
FRAME_S = 1 / 60          # the stepping loop's period (the viewer renders on its own)
ARROW_RGBA = np.array([0.9, 0.15, 0.1, 1.0], dtype=np.float32)

NO_DISPLAY = ("view: MuJoCo's viewer needs a display, and DISPLAY and WAYLAND_DISPLAY are "
              "unset: run it under a virtual one (xvfb-run -a mjhover view ...), or use "
              "`mjhover render` for a video")


class HoverSession:
    """The hover cycle flown in slow motion, as the viewer's keys drive it (no window).

    ``slowdown`` is wall time over simulated time; None gives one wingbeat per second of wall
    time (the wingbeat frequency in Hz). :meth:`advance` steps as far as the wall clock says.
    """

    def __init__(self, spec: InsectSpec, body: BodyJoints = "free",
                 slowdown: float | None = None):
        self.spec = spec
        self.body: BodyJoints = body
        self.sim = Simulator(spec, body)
        self.cycle = hover_cycle(spec, body, self.sim.backend)
        self.sim.set_kinematics(self.cycle.kinematics)
        self.userdata = self.sim.data.userdata.copy()
        self.slowdown = float(spec.kinematics.frequency_hz if slowdown is None else slowdown)
        self.paused = False
        self.diverged: str | None = None
        self._anchor: tuple[float, float] | None = None   # (wall s, sim ms) in step
        self._ground = mujoco.mj_name2id(self.sim.model, mujoco.mjtObj.mjOBJ_GEOM, GROUND)
        self.reset()

    @property
    def wingbeat_wall_s(self) -> float:
        """Seconds of wall time one wingbeat takes."""
        return self.sim.period * 1e-3 * self.slowdown

    @property
    def wingbeats(self) -> float:
        return self.sim.data.time / self.sim.period

    def follow_ground(self) -> None:
        """Lower the drawn ground with a falling insect (:func:`ground_height_mm`: it stays
        below the lowest point reached), so that the insect never falls through it. The
        ground is massless and collision-free: its height changes nothing in the flight."""
        if self._ground < 0:
            return
        self._lowest = min(self._lowest, float(self.sim.data.subtree_com[
            self.sim.handler.indices.body_id][2]))
        self.sim.model.geom_pos[self._ground, 2] = ground_height_mm(
            self.sim.model.stat.extent, self._lowest)

    def reset(self) -> None:
        """Back onto the hover cycle at phase 0 (the ground back at its height)."""
        self._lowest = float("inf")
        self.sim.data.userdata[:] = self.userdata
        self.sim.reset(dict(self.cycle.state))
        self.guard = DivergenceGuard(self.sim.data, self.body, MAX_ATTITUDE_DEG,
                                     from_reset=True)
        self.diverged = None
        self._anchor = None

    def restore_after_viewer_reset(self) -> bool:
        """If MuJoCo's own Reset cleared the data (rest pose, no wing kinematics), reset onto
        the cycle; whether it did."""
        if np.array_equal(self.sim.data.userdata, self.userdata):
            return False
        self.reset()
        return True

    def kick(self, nondim: dict[str, float]) -> None:
        """Add a perturbation in Sun's non-dimensional units to the current body state."""
        state = self.sim.body_state()
        for key, value in perturbation(self.spec, self.body, nondim).items():
            state[key] += value
        self.sim.set_body_state(state)
        with REGISTRY.installed():
            mujoco.mj_forward(self.sim.model, self.sim.data)

    def handle(self, action: str) -> None:
        """One key's action (see :data:`KEYS`)."""
        if action == "reset":
            self.reset()
        elif self.diverged is not None:
            return                      # only a reset leaves a diverged flight
        elif action == "pause":
            self.paused = not self.paused
            self._anchor = None
        elif action == "wingbeat":
            if self.paused:
                self.step(self.sim.steps_per_wingbeat)
        elif action in KICKS:
            self.kick(KICKS[action])

    def step(self, n: int) -> None:
        """``n`` timesteps with the callbacks installed; a flight that left hover pauses."""
        chunk = max(1, self.sim.steps_per_wingbeat // 20)   # the guard looks this often
        while n > 0 and self.diverged is None:
            self.sim.step(min(n, chunk))
            n -= chunk
            why = self.guard.reason()
            if why is not None:
                self.diverged = why
                self.paused = True

    def advance(self, now: float) -> int:
        """Step to where the wall clock ``now`` (s) puts the flight; the steps taken. At most
        one wingbeat per call: a loop that fell behind starts again from where it is."""
        if self.paused or self.diverged is not None:
            self._anchor = None
            return 0
        d, dt = self.sim.data, self.sim.timestep
        if self._anchor is None:
            self._anchor = (now, d.time)
        wall0, sim0 = self._anchor
        target = sim0 + (now - wall0) * 1e3 / self.slowdown
        n = int(np.floor((target - d.time) / dt + 1e-9))
        if n > self.sim.steps_per_wingbeat:
            n = self.sim.steps_per_wingbeat
            self._anchor = None
        self.step(n)
        return max(n, 0)

    def status(self) -> str:
        state = "diverged: " + self.diverged + " (Backspace resets)" if self.diverged else (
            "paused" if self.paused else "running")
        return (f"{self.spec.name}, {self.body} body, {self.wingbeats:.2f} wingbeats, "
                f"slow motion x{self.slowdown:.4g}: {state}")

    def force_arrows(self, scene: mujoco.MjvScene) -> None:
        """Each wing's aerodynamic force as an arrow from its centre of mass, one body length
        per body weight, into ``scene`` (the viewer's user scene)."""
        d = self.sim.data
        wrenches = self.sim.aero_wrenches()
        scale = self.spec.body.length_mm / self.sim.weight
        scene.ngeom = 0
        for side in SIDES:
            if scene.ngeom >= scene.maxgeom:
                break
            start = d.xipos[self.sim.handler.indices.wing_id[side]].copy()
            end = start + scale * np.asarray(wrenches[side].force)
            if not np.all(np.isfinite(end)):
                continue
            geom = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_ARROW, np.zeros(3), np.zeros(3),
                                np.zeros(9), ARROW_RGBA)
            mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_ARROW,
                                 0.02 * self.spec.body.length_mm, start, end)
            scene.ngeom += 1

    def close(self) -> None:
        self.sim.close()


def check_view_options(screenshot: str | Path | None) -> None:
    """Refuse, before any work, what cannot run here: no display; a screenshot without X11."""
    if not display_available():
        raise RenderingError(NO_DISPLAY)
    _check_x_display()
    if screenshot is not None and _x11() is None:
        raise ParameterError("screenshot: grabbing the viewer's window needs an X11 display "
                             "(DISPLAY set, libX11 loadable)")


def _check_x_display() -> None:
    """Where the display is X11 (DISPLAY set, no Wayland), open it once: a DISPLAY where no X
    server answers makes GLFW print its own message and the process exit, past any handler."""
    import os

    if os.environ.get("WAYLAND_DISPLAY"):
        return
    x = _x11()
    if x is None:                # libX11 not loadable: let GLFW try
        return
    display = x.XOpenDisplay(None)
    if not display:
        raise RenderingError(f"view: cannot open the X display DISPLAY="
                             f"{os.environ.get('DISPLAY', '')!r} (no X server answers "
                             "there): start one, run under a virtual one (xvfb-run -a "
                             "mjhover view ...), or use `mjhover render` for a video")
    x.XCloseDisplay(display)


def run_viewer(spec: InsectSpec, body: BodyJoints = "free", slowdown: float | None = None,
               max_seconds: float | None = None, screenshot: str | Path | None = None,
               arrows: bool = True, announce=print) -> Path | None:
    """Open the viewer on the hover cycle and fly it until the window closes (or for
    ``max_seconds``); write a PNG of the viewer's window to ``screenshot`` at the end."""
    check_view_options(screenshot)
    import mujoco.viewer  # after the display check: GLFW on a headless machine can abort

    session = HoverSession(spec, body, slowdown)
    actions: queue.SimpleQueue[str] = queue.SimpleQueue()

    def on_key(key: int) -> None:          # the viewer's thread: queue it, act in ours
        action = KEYS.get(key)
        if action is not None:
            actions.put(action)

    announce(f"mjhover view: {spec.name}, {body} body, on its hover cycle in slow motion "
             f"x{session.slowdown:.4g} (one wingbeat = {session.wingbeat_wall_s:.3g} s of "
             "wall time)")
    announce("  keys: " + "; ".join(f"{k} {what}" for k, what in KEY_HELP)
             + "; Tab / Shift+Tab MuJoCo's panels")
    before = set(threading.enumerate())
    viewer = mujoco.viewer.launch_passive(session.sim.model, session.sim.data,
                                          key_callback=on_key, show_left_ui=False,
                                          show_right_ui=False)
    # the viewer's threads: those launch_passive started (none on macOS, whose viewer runs
    # on mjpython's main thread)
    threads = [t for t in threading.enumerate() if t not in before]
    written = None
    try:
        with viewer.lock():
            viewer.cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
            viewer.cam.trackbodyid = session.sim.handler.indices.body_id
            viewer.cam.distance = 3.0 * spec.body.length_mm
            viewer.cam.azimuth, viewer.cam.elevation = 120.0, -20.0   # side, a little behind
        start = time.monotonic()
        shown = None
        while viewer.is_running():
            now = time.monotonic()
            if max_seconds is not None and now - start >= max_seconds:
                break
            with viewer.lock():
                session.restore_after_viewer_reset()
                while not actions.empty():
                    session.handle(actions.get_nowait())
                session.advance(now)
                session.follow_ground()
                if arrows and viewer.user_scn is not None:
                    session.force_arrows(viewer.user_scn)
            viewer.sync()
            text = session.status()
            if text != shown:
                viewer.set_texts((None, mujoco.mjtGridPos.mjGRID_TOPLEFT, text, ""))
                shown = text
            time.sleep(max(0.0, FRAME_S - (time.monotonic() - now)))
        if screenshot is not None and viewer.is_running():
            time.sleep(0.3)                 # let the viewer draw the last sync
            pixels = grab_window()
            written = write_png(Path(screenshot), pixels)
    finally:
        viewer.close()
        for thread in threads:              # the viewer's thread ends before the interpreter
            thread.join(timeout=5.0)
        session.close()
    return written


def write_png(path: Path, pixels: np.ndarray) -> Path:
    import imageio

    return atomic_write(path, lambda tmp: imageio.imwrite(tmp, pixels, format="PNG"))


# -- the viewer's window, read back from the X server -----------------------------------------

class _XImage(ctypes.Structure):
    _fields_ = [("width", ctypes.c_int), ("height", ctypes.c_int), ("xoffset", ctypes.c_int),
                ("format", ctypes.c_int), ("data", ctypes.c_void_p),
                ("byte_order", ctypes.c_int), ("bitmap_unit", ctypes.c_int),
                ("bitmap_bit_order", ctypes.c_int), ("bitmap_pad", ctypes.c_int),
                ("depth", ctypes.c_int), ("bytes_per_line", ctypes.c_int),
                ("bits_per_pixel", ctypes.c_int), ("red_mask", ctypes.c_ulong),
                ("green_mask", ctypes.c_ulong), ("blue_mask", ctypes.c_ulong)]


class _XWindowAttributes(ctypes.Structure):
    _fields_ = [("x", ctypes.c_int), ("y", ctypes.c_int), ("width", ctypes.c_int),
                ("height", ctypes.c_int), ("border_width", ctypes.c_int),
                ("depth", ctypes.c_int), ("visual", ctypes.c_void_p),
                ("root", ctypes.c_ulong), ("c_class", ctypes.c_int),
                ("bit_gravity", ctypes.c_int), ("win_gravity", ctypes.c_int),
                ("backing_store", ctypes.c_int), ("backing_planes", ctypes.c_ulong),
                ("backing_pixel", ctypes.c_ulong), ("save_under", ctypes.c_int),
                ("colormap", ctypes.c_ulong), ("map_installed", ctypes.c_int),
                ("map_state", ctypes.c_int), ("all_event_masks", ctypes.c_long),
                ("your_event_mask", ctypes.c_long), ("do_not_propagate_mask", ctypes.c_long),
                ("override_redirect", ctypes.c_int), ("screen", ctypes.c_void_p)]


_IS_VIEWABLE, _Z_PIXMAP, _ALL_PLANES = 2, 2, 0xFFFFFFFFFFFFFFFF


def _x11():
    """libX11 with the prototypes used here, or None (no X11 display, or no library)."""
    import os

    if not os.environ.get("DISPLAY"):
        return None
    name = ctypes.util.find_library("X11") or "libX11.so.6"
    try:
        x = ctypes.CDLL(name)
    except OSError:
        return None
    x.XOpenDisplay.restype = ctypes.c_void_p
    x.XOpenDisplay.argtypes = [ctypes.c_char_p]
    x.XDefaultRootWindow.restype = ctypes.c_ulong
    x.XDefaultRootWindow.argtypes = [ctypes.c_void_p]
    x.XQueryTree.argtypes = [ctypes.c_void_p, ctypes.c_ulong, ctypes.POINTER(ctypes.c_ulong),
                             ctypes.POINTER(ctypes.c_ulong),
                             ctypes.POINTER(ctypes.POINTER(ctypes.c_ulong)),
                             ctypes.POINTER(ctypes.c_uint)]
    x.XGetWindowAttributes.argtypes = [ctypes.c_void_p, ctypes.c_ulong,
                                       ctypes.POINTER(_XWindowAttributes)]
    x.XGetImage.restype = ctypes.POINTER(_XImage)
    x.XGetImage.argtypes = [ctypes.c_void_p, ctypes.c_ulong, ctypes.c_int, ctypes.c_int,
                            ctypes.c_uint, ctypes.c_uint, ctypes.c_ulong, ctypes.c_int]
    x.XDestroyImage.argtypes = [ctypes.POINTER(_XImage)]
    x.XFree.argtypes = [ctypes.c_void_p]
    x.XCloseDisplay.argtypes = [ctypes.c_void_p]
    return x


def grab_window() -> np.ndarray:
    """(height, width, 3) uint8 of the largest viewable top-level window on the X display
    (the viewer's, under Xvfb), as the X server shows it."""
    x = _x11()
    if x is None:
        raise MjhoverError("screenshot: no X11 display to read the viewer's window from")
    display = x.XOpenDisplay(None)
    if not display:
        raise MjhoverError("screenshot: cannot open the X display")
    try:
        root = x.XDefaultRootWindow(display)
        screen = _XWindowAttributes()
        x.XGetWindowAttributes(display, root, ctypes.byref(screen))
        root_ret, parent_ret = ctypes.c_ulong(), ctypes.c_ulong()
        children, count = ctypes.POINTER(ctypes.c_ulong)(), ctypes.c_uint()
        x.XQueryTree(display, root, ctypes.byref(root_ret), ctypes.byref(parent_ret),
                     ctypes.byref(children), ctypes.byref(count))
        best, area = None, 0
        for i in range(count.value):
            attrs = _XWindowAttributes()
            x.XGetWindowAttributes(display, children[i], ctypes.byref(attrs))
            # the part of the window on the screen (XGetImage refuses anything outside)
            x0, y0 = max(attrs.x, 0), max(attrs.y, 0)
            x1 = min(attrs.x + attrs.width, screen.width)
            y1 = min(attrs.y + attrs.height, screen.height)
            if attrs.map_state == _IS_VIEWABLE and (x1 - x0) * (y1 - y0) > area:
                best, area = (x0, y0, x1 - x0, y1 - y0), (x1 - x0) * (y1 - y0)
        if children:
            x.XFree(children)
        if best is None:
            raise MjhoverError("screenshot: the viewer's window is not on the X display")
        left, top, width, height = best
        image = x.XGetImage(display, root, left, top, width, height, _ALL_PLANES, _Z_PIXMAP)
        if not image:
            raise MjhoverError("screenshot: the X server returned no image")
        try:
            return _pixels(image.contents)
        finally:
            x.XDestroyImage(image)
    finally:
        x.XCloseDisplay(display)


def _pixels(img: _XImage) -> np.ndarray:
    """RGB out of a 24- or 32-bit ZPixmap XImage, by its channel masks."""
    if img.bits_per_pixel not in (24, 32):
        raise MjhoverError(f"screenshot: the X display has {img.bits_per_pixel} bits per "
                           "pixel; run Xvfb with a 24-bit screen (-screen 0 1280x1024x24)")
    size = img.bytes_per_line * img.height
    raw = np.frombuffer(ctypes.string_at(img.data, size), dtype=np.uint8)
    step = img.bits_per_pixel // 8
    rows = raw.reshape(img.height, img.bytes_per_line)[:, : img.width * step]
    pix = rows.reshape(img.height, img.width, step).astype(np.uint32)
    little = img.byte_order == 0
    order = range(step) if little else range(step - 1, -1, -1)
    value = sum(pix[..., i] << (8 * k) for k, i in enumerate(order))
    channels = []
    for mask in (img.red_mask, img.green_mask, img.blue_mask):
        shift = (mask & -mask).bit_length() - 1
        channels.append(((value & mask) >> shift).astype(np.uint8))
    return np.stack(channels, axis=-1)
