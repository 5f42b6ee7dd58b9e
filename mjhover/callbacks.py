"""Process-global MuJoCo callbacks, dispatched to the model that is being simulated.

MuJoCo's ``mjcb_*`` hooks are global to the process, while a process may hold several insect
models (a dronefly env beside a hawkmoth env, say). :data:`REGISTRY` keeps one handler per
model and installs two dispatchers:

* ``mjcb_passive`` -> ``handler.passive(m, d)``: the aerodynamic forces, added to
  ``qfrc_passive`` so that ``mj_step``, ``mjd_transitionFD`` and rollouts all see them and
  their dependence on the state;
* ``mjcb_control`` -> ``handler.control(m, d)``: the wing drive, writing the wing motors'
  ``ctrl``.

Rules (docs/design.md#1-callbacks): the dispatchers are installed only inside ``with
REGISTRY.installed():`` and the previous callbacks are restored afterwards; a model must never
be compiled while a Python callback is installed, so :func:`compile_xml` suspends them;
handlers are pure, re-entrant functions of ``(m, d)`` (all their state lives in ``d``, e.g.
``d.userdata``), and a model with no handler falls through to whatever callback was installed
before.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Protocol

import mujoco

from mjhover import native


class Handler(Protocol):
    model: mujoco.MjModel

    def passive(self, m: mujoco.MjModel, d: mujoco.MjData) -> None: ...

    def control(self, m: mujoco.MjModel, d: mujoco.MjData) -> None: ...


class CallbackRegistry:
    """Per-model handlers behind MuJoCo's global passive and control callbacks."""

    def __init__(self) -> None:
        self._handlers: dict[int, Handler] = {}
        self._lock = threading.RLock()
        self._depth = 0
        self._previous: tuple[object, object] | None = None

    def register(self, model: mujoco.MjModel, handler: Handler) -> None:
        with self._lock:
            self._handlers[id(model)] = handler

    def unregister(self, model_id: int) -> None:
        with self._lock:
            self._handlers.pop(model_id, None)

    def handler_for(self, m: mujoco.MjModel) -> Handler | None:
        handler = self._handlers.get(id(m))
        return handler if handler is not None and handler.model is m else None

    def _passive(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        handler = self.handler_for(m)
        if handler is not None:
            handler.passive(m, d)
        elif self._previous is not None and callable(self._previous[0]):
            self._previous[0](m, d)

    def _control(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        handler = self.handler_for(m)
        if handler is not None:
            handler.control(m, d)
        elif self._previous is not None and callable(self._previous[1]):
            self._previous[1](m, d)

    @property
    def is_installed(self) -> bool:
        return self._depth > 0

    @contextmanager
    def installed(self) -> Iterator[None]:
        """Install the dispatchers for the duration of the block (nestable)."""
        with self._lock:
            if self._depth == 0:
                self._previous = (mujoco.get_mjcb_passive(), mujoco.get_mjcb_control())
                passive, control = self._dispatchers()
                mujoco.set_mjcb_passive(passive)
                mujoco.set_mjcb_control(control)
            self._depth += 1
        try:
            yield
        finally:
            with self._lock:
                self._depth -= 1
                if self._depth == 0:
                    self._restore()

    def _dispatchers(self) -> tuple[object, object]:
        """The C functions themselves when every handler is compiled and nothing is chained
        (full speed, no GIL: threaded rollouts work); otherwise the Python dispatchers."""
        lib = native.library()
        if lib is not None and self._all_native() and self._previous == (None, None):
            return lib.passive_callback, lib.control_callback
        return self._passive, self._control

    def _all_native(self) -> bool:
        return all(getattr(h, "native", False) for h in self._handlers.values())

    def dispatches_natively(self) -> bool:
        """Whether stepping inside :meth:`installed` runs no Python (threads are safe: an
        exception in a Python callback under a threaded rollout would kill the process)."""
        lib = native.library()
        if lib is None:
            return False
        with self._lock:
            if self._depth > 0:
                return mujoco.get_mjcb_passive() is lib.passive_callback
            current = (mujoco.get_mjcb_passive(), mujoco.get_mjcb_control())
            return self._all_native() and current == (None, None)

    def _restore(self) -> None:
        passive, control = self._previous or (None, None)
        mujoco.set_mjcb_passive(passive)
        mujoco.set_mjcb_control(control)
        self._previous = None

    @contextmanager
    def suspended(self) -> Iterator[None]:
        """Remove every Python callback for the block (MuJoCo cannot compile with one)."""
        with self._lock:
            current = (mujoco.get_mjcb_passive(), mujoco.get_mjcb_control())
            mujoco.set_mjcb_passive(None)
            mujoco.set_mjcb_control(None)
            try:
                yield
            finally:
                mujoco.set_mjcb_passive(current[0])
                mujoco.set_mjcb_control(current[1])


REGISTRY = CallbackRegistry()


def compile_xml(xml: str) -> mujoco.MjModel:
    """Compile MJCF text with no Python callback installed (MuJoCo fails otherwise)."""
    with REGISTRY.suspended():
        return mujoco.MjModel.from_xml_string(xml)
