"""The one module that touches other libraries' underscored (private) names.

Everywhere else mjhover uses public routes only (tests/test_architecture.py checks it). Each
private here is one that has no public route; why, and the version it was checked against
(mujoco 4.0.1, dm-control 1.0.52, gymnasium 1.4.0, Python 3.11):

``mujoco.MjModel._address``, ``mujoco.MjData._address`` (mujoco 4.0.1)
    The C address of the ``mjModel``/``mjData`` struct, which mjhover's compiled backend
    (:mod:`mjhover.physics.native`) is handed to register a model and to run its callbacks.
    MuJoCo's bindings expose no public property or function that gives it (``dir`` shows only
    ``_address`` and ``_from_model_ptr``); ``ctypes`` cannot take the pointer of a pybind11
    object. :func:`address`.

``ctypes._CFuncPtr`` (Python 3.11)
    The base class of every ``ctypes.CFUNCTYPE`` function pointer type, which tells a C
    callback installed in MuJoCo from a Python one (:mod:`mjhover.physics.callbacks`). ctypes
    exports no public name for it. :func:`is_c_function_pointer`.

``dm_control._render``: ``_ALL_RENDERERS``, ``_NO_RENDERER`` and the module's ``BACKEND``,
``Renderer``, ``USING_GPU`` (dm-control 1.0.52)
    dm_control chooses its OpenGL backend when this private module is first imported (EGL
    opens a display right then) and offers no public way to defer or redo the choice;
    :mod:`mjhover.core.gl` defers it to the first frame. For that it imports the module with
    ``MUJOCO_GL=disable``, reads its table of backends (names, importer) and writes the three
    names dm_control's own import would have set. :func:`dm_control_renderer_imported`,
    :func:`import_dm_control_renderer`, :func:`dm_control_renderers`,
    :func:`dm_control_backend_names`, :func:`dm_control_no_renderer_names`,
    :func:`set_dm_control_backend`.

``gymnasium.envs.mujoco.MujocoEnv``'s ``_initialize_simulation``, ``_set_action_space`` and
``_get_reset_info`` (gymnasium 1.4.0)
    MujocoEnv builds its model and data, its action space and its reset info through these
    three methods, which a subclass overrides; it takes no model already in memory (only a
    file path) and no action space as arguments. :class:`MujocoEnvHooks` overrides them, each
    by a public method of the subclass (``initial_simulation``, ``build_action_space``,
    ``reset_info``).

Not here, because a public route was found: Gymnasium's SyncVectorEnv arrays (the vector env
is its own ``VectorEnv``), dm_control's ``Physics._reload_from_data`` and
``MjData._make_copy`` (the public ``after_reset`` hook, ``MjData.ptr`` and the constructor),
and the name of MuJoCo's viewer thread function (the threads ``launch_passive`` starts).
"""

from __future__ import annotations

import ctypes
import sys
from collections.abc import Callable
from typing import Any

DM_CONTROL_RENDER = "dm_control._render"

#: dm_control's table of backends: (names, importer of the context class)
Renderers = tuple[tuple[tuple[str, ...], Callable[[], Any]], ...]


def address(struct: Any) -> int:
    """The C address of a ``mujoco.MjModel`` or ``mujoco.MjData``."""
    return struct._address


def is_c_function_pointer(callback: object) -> bool:
    """Whether ``callback`` is a ctypes function pointer (a C callback), not a Python one."""
    return isinstance(callback, ctypes._CFuncPtr)


def dm_control_renderer_imported() -> bool:
    """Whether dm_control's rendering module (and so its backend choice) is imported."""
    return DM_CONTROL_RENDER in sys.modules


def _render_module() -> Any:
    from dm_control import _render

    return _render


def import_dm_control_renderer() -> None:
    """Import dm_control's rendering module (it chooses a backend from ``MUJOCO_GL`` now)."""
    _render_module()


def dm_control_renderers() -> Renderers:
    """dm_control's OpenGL backends in its own order of preference."""
    return _render_module()._ALL_RENDERERS


def dm_control_backend_names() -> Renderers:
    """dm_control's backends and its "no renderer" entry, as its import matches MUJOCO_GL."""
    render = _render_module()
    return render._ALL_RENDERERS + render._NO_RENDERER


def dm_control_no_renderer_names() -> tuple[str, ...]:
    """The ``MUJOCO_GL`` values that mean no renderer to dm_control."""
    return _render_module().constants.NO_RENDERER


def set_dm_control_backend(name: str, renderer: Any) -> None:
    """What dm_control's rendering module sets on import: its backend, renderer and GPU
    flag."""
    render = _render_module()
    render.BACKEND, render.Renderer = name, renderer
    render.USING_GPU = name in render.constants.EGL + render.constants.GLFW


class MujocoEnvHooks:
    """Put before ``MujocoEnv`` among a subclass's bases: Gymnasium's three underscored
    construction hooks call the subclass's public ``initial_simulation()`` (the model and
    data), ``build_action_space()`` and ``reset_info()``."""

    def _initialize_simulation(self) -> Any:
        return self.initial_simulation()

    def _set_action_space(self) -> Any:
        return self.build_action_space()

    def _get_reset_info(self) -> Any:
        return self.reset_info()
