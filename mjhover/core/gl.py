"""The OpenGL backend for offscreen rendering, chosen when a frame is first asked for.

No GL library is loaded and no GL context is made until a frame is requested: not on import,
not when a model or an environment is built. MuJoCo and Gymnasium read ``MUJOCO_GL`` when they
create a GL context. mjhover never sets it at import; when a renderer is made and the user
chose nothing, :func:`gl_backend` picks EGL on Linux without a display (``DISPLAY`` and
``WAYLAND_DISPLAY`` unset) and leaves MuJoCo's default (GLFW, CGL on macOS) elsewhere.

dm_control chooses its backend when it is first imported, and with ``MUJOCO_GL=egl`` opens an
EGL display right then. mjhover imports dm_control through :func:`import_dm_control`, which
defers that choice to dm_control's first frame (the same choice: the user's ``MUJOCO_GL`` if
set, else :func:`gl_backend`'s, else dm_control's own order). A program that imports dm_control
itself before mjhover keeps dm_control's behaviour.

Why it matters: a Mesa EGL or OSMesa context made before triton (which PyTorch's CUDA build
brings, and ``torch._dynamo`` loads) crashes the process when triton loads (a segfault, exit
139). So before making a Mesa context, :func:`prepare_gl_context` imports triton first where
it is installed (0.3 s, once); then the order of the user's imports no longer matters.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from mjhover.core import privates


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
    and EGL is the one that works; afterwards it is unset again. Calls
    :func:`prepare_gl_context` first."""
    prepare_gl_context()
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


MESA_BACKENDS = ("egl", "osmesa")
DM_CONTROL_ORDER = ("glfw", "egl", "osmesa")   # dm_control's own order when nothing is set


def prepare_gl_context(backend: str | None = None) -> None:
    """Call before a GL context is made with ``backend`` (default :func:`gl_backend`): for the
    Mesa backends (EGL, OSMesa), import triton first where it is installed and not yet loaded,
    so that a later ``import torch._dynamo`` does not crash the process. A triton that fails
    to import is warned about, not raised: rendering goes on."""
    if (backend or gl_backend()) not in MESA_BACKENDS or "triton" in sys.modules:
        return
    if importlib.util.find_spec("triton") is None:
        return
    try:
        importlib.import_module("triton")
    except Exception as exc:   # a broken triton must not stop a frame
        warnings.warn(f"mjhover: triton is installed but does not import ({exc}); a later "
                      "'import torch._dynamo' may crash after this GL context", stacklevel=2)


class _DeferredRenderer:
    """Stands in for ``dm_control._render.Renderer`` until the first context is made; then
    chooses the backend as dm_control would have on import (the user's ``MUJOCO_GL``; where
    none is set, EGL then OSMesa on Linux without a display, dm_control's own order
    elsewhere), and puts the real class in place."""

    def __new__(cls, *args: Any, **kwargs: Any) -> Any:
        user = os.environ.get("MUJOCO_GL")
        chosen = user.strip().lower() if user is not None else ""
        if user is not None and chosen in privates.dm_control_no_renderer_names():
            raise RuntimeError("No OpenGL rendering backend is available.")
        renderers = privates.dm_control_renderers()
        if chosen:
            order = [(names, importer) for names, importer in renderers if chosen in names]
            if not order:
                known = sorted({n for names, _ in renderers for n in names if n}
                               | set(privates.dm_control_no_renderer_names()))
                raise RuntimeError(f"MUJOCO_GL: {user!r} is not one of {', '.join(known)}")
        else:
            preferred = ("egl", "osmesa") if gl_backend() == "egl" else DM_CONTROL_ORDER
            order = sorted((item for item in renderers if item[0][0] in preferred),
                           key=lambda item: preferred.index(item[0][0]))
        for names, importer in order:
            prepare_gl_context(names[0])
            try:
                with quiet_backend_probe():
                    renderer = importer()
            except ImportError:
                if len(order) == 1:
                    raise
                continue
            privates.set_dm_control_backend(names[0], renderer)
            return renderer(*args, **kwargs)
        raise RuntimeError("No OpenGL rendering backend is available.")


def import_dm_control() -> None:
    """Import dm_control's rendering module with its backend choice deferred to its first frame
    (see the module docstring); a no-op where dm_control's renderer is already imported."""
    if privates.dm_control_renderer_imported():
        return
    saved = os.environ.get("MUJOCO_GL")
    os.environ["MUJOCO_GL"] = "disable"   # dm_control's own "no renderer": nothing is loaded
    try:
        privates.import_dm_control_renderer()
    finally:
        if saved is None:
            os.environ.pop("MUJOCO_GL", None)
        else:
            os.environ["MUJOCO_GL"] = saved
    chosen = (saved or "").strip().lower() or gl_backend()
    # the name dm_control would report (set again at the first frame)
    name = next((names[0] for names, _ in privates.dm_control_backend_names()
                 if chosen in names), "glfw")
    privates.set_dm_control_backend(name, _DeferredRenderer)
