"""The OpenGL backend for offscreen rendering, chosen when a frame is first asked for.

MuJoCo and Gymnasium read ``MUJOCO_GL`` when they create a GL context. mjhover never sets it
at import; when a renderer is made and the user chose nothing, :func:`gl_backend` picks EGL on
Linux without a display (``DISPLAY`` and ``WAYLAND_DISPLAY`` unset) and leaves MuJoCo's default
(GLFW, CGL on macOS) elsewhere. dm_control picks its backend once, when it is first imported,
from ``MUJOCO_GL`` alone: to render dm_control environments headless, set ``MUJOCO_GL=egl``
before importing them.
"""

from __future__ import annotations

import os
import sys
import warnings
from collections.abc import Iterator
from contextlib import contextmanager


def display_available() -> bool:
    """Whether an on-screen window can open; False on a headless Linux machine."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def gl_backend() -> str:
    """``MUJOCO_GL`` if set, else ``"egl"`` on Linux without a display, else ``"default"``."""
    chosen = os.environ.get("MUJOCO_GL", "").strip().lower()
    if chosen:
        return chosen
    return "egl" if sys.platform.startswith("linux") and not display_available() else "default"


@contextmanager
def default_backend_chosen() -> Iterator[None]:
    """For a library that reads ``MUJOCO_GL`` when it makes a context (Gymnasium's renderer):
    inside the block, ``MUJOCO_GL`` holds :func:`gl_backend`'s choice where the user set none
    and EGL is the one that works; afterwards it is unset again."""
    if "MUJOCO_GL" in os.environ or gl_backend() != "egl":
        yield
        return
    os.environ["MUJOCO_GL"] = "egl"
    try:
        yield
    finally:
        os.environ.pop("MUJOCO_GL", None)


@contextmanager
def quiet_backend_probe() -> Iterator[None]:
    """Silence GLFW's warning that there is no display while dm_control, on its first import,
    probes for an OpenGL backend (nothing renders then)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", module="glfw")
        yield
