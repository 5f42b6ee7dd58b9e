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
be compiled while a Python callback is installed, so :func:`compile_xml` takes care of that;
handlers are pure, re-entrant functions of ``(m, d)`` (all their state lives in ``d``, e.g.
``d.userdata``), and a model with no handler falls through to whatever callback was installed
before.
"""

from __future__ import annotations

import copy
import functools
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Protocol

import mujoco

from mjhover.core.errors import MjhoverError, NotAttachedError
from mjhover.core.privates import is_c_function_pointer
from mjhover.insect.model import attachment_stamp
from mjhover.physics import native


class Handler(Protocol):
    model: mujoco.MjModel

    def passive(self, m: mujoco.MjModel, d: mujoco.MjData) -> None: ...

    def control(self, m: mujoco.MjModel, d: mujoco.MjData) -> None: ...


class CallbackRegistry:
    """Per-model handlers behind MuJoCo's global passive and control callbacks.

    Thread safety: any number of threads may step inside :meth:`installed` while others
    create and free models. Compiling (:func:`compile_xml`) never changes the callbacks a
    stepping thread sees: with the compiled dispatchers (or none) installed MuJoCo compiles as
    it is; with Python dispatchers installed (numpy backend, or a user's callback chained),
    which MuJoCo cannot compile under, the compile waits until no other thread is inside
    :meth:`installed`, and holds new ones back while it removes the callbacks.
    """

    def __init__(self) -> None:
        self._handlers: dict[int, Handler] = {}
        self._lock = threading.RLock()
        self._changed = threading.Condition(self._lock)
        self._depth = 0                      # installed() blocks open, all threads
        self._compiles_waiting = 0
        self._thread = threading.local()     # .depth: installed() blocks open in this thread
        self._previous: tuple[object, object] | None = None

    def register(self, model: mujoco.MjModel, handler: Handler) -> None:
        with self._lock:
            self._handlers[id(model)] = handler
            if self._depth > 0 and not getattr(handler, "native", False):
                # a numpy handler joins while the compiled dispatchers run: they would not
                # drive its model, so switch to the Python ones (which call C for the rest)
                mujoco.set_mjcb_passive(self._passive)
                mujoco.set_mjcb_control(self._control)

    def unregister(self, model_id: int, handler: Handler | None = None) -> None:
        """Forget the model's handler (only if it is ``handler``, when one is given)."""
        with self._lock:
            if handler is None or self._handlers.get(model_id) is handler:
                self._handlers.pop(model_id, None)

    def handler_for(self, m: mujoco.MjModel) -> Handler | None:
        handler = self._handlers.get(id(m))
        return handler if handler is not None and handler.model is m else None

    def _passive(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        handler = self.handler_for(m)
        if handler is not None:
            handler.passive(m, d)
            return
        refuse_attached_copy(m)
        if self._previous is not None and callable(self._previous[0]):
            self._previous[0](m, d)

    def _control(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        handler = self.handler_for(m)
        if handler is not None:
            handler.control(m, d)
            return
        refuse_attached_copy(m)
        if self._previous is not None and callable(self._previous[1]):
            self._previous[1](m, d)

    @property
    def is_installed(self) -> bool:
        return self._depth > 0

    def _thread_depth(self) -> int:
        return getattr(self._thread, "depth", 0)

    @contextmanager
    def installed(self) -> Iterator[None]:
        """Install the dispatchers for the duration of the block (nestable, any thread)."""
        with self._lock:
            if self._thread_depth() == 0:
                while self._compiles_waiting:   # a compile is removing the callbacks
                    self._changed.wait()
            if self._depth == 0:
                self._previous = (mujoco.get_mjcb_passive(), mujoco.get_mjcb_control())
                passive, control = self._dispatchers()
                mujoco.set_mjcb_passive(passive)
                mujoco.set_mjcb_control(control)
            self._depth += 1
            self._thread.depth = self._thread_depth() + 1
        try:
            yield
        finally:
            with self._lock:
                self._depth -= 1
                self._thread.depth -= 1
                if self._depth == 0:
                    self._restore()
                self._changed.notify_all()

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

    def compile(self, xml: str) -> mujoco.MjModel:
        """Compile MJCF text without changing the callbacks another thread steps with."""
        with self._lock:
            mine = self._thread_depth()
            if mine and self._depth > mine and self._python_installed():
                raise MjhoverError(
                    "cannot compile a model inside REGISTRY.installed() while another thread "
                    "steps with Python callbacks installed; compile before stepping")
            self._compiles_waiting += 1
            try:
                while self._python_installed() and self._depth > mine:
                    self._changed.wait()
                current = (mujoco.get_mjcb_passive(), mujoco.get_mjcb_control())
                if not any(_is_python(cb) for cb in current):
                    return mujoco.MjModel.from_xml_string(xml)   # C callbacks or none: as is
                mujoco.set_mjcb_passive(None)   # only this thread steps, and it is here
                mujoco.set_mjcb_control(None)
                try:
                    return mujoco.MjModel.from_xml_string(xml)
                finally:
                    mujoco.set_mjcb_passive(current[0])
                    mujoco.set_mjcb_control(current[1])
            finally:
                self._compiles_waiting -= 1
                self._changed.notify_all()

    def _python_installed(self) -> bool:
        return any(_is_python(cb) for cb in (mujoco.get_mjcb_passive(),
                                            mujoco.get_mjcb_control()))


def refuse_attached_copy(m: mujoco.MjModel) -> None:
    """What the compiled callbacks do for a model they do not drive, in Python: a model that
    carries a nonzero attachment stamp but has no handler (a copy of an attached model, or a
    detached one) would fly with no air loads and no drive, so it is refused."""
    if m.nnumeric and attachment_stamp(m) != 0:
        raise NotAttachedError(
            "mjhover: this insect model is not attached (a copy of an attached model, such as "
            "copy.deepcopy or pickle make, or the model of a closed environment): attach it "
            "with mjhover.physics.handler.attach, or step the original")


def _is_python(callback: object) -> bool:
    """Whether a MuJoCo callback is a Python callable (not None, not a C function pointer)."""
    return callback is not None and not is_c_function_pointer(callback)


REGISTRY = CallbackRegistry()


#: compiled models kept, by their MJCF text (never attached: each caller gets a copy)
COMPILED_CACHE_SIZE = 8


@functools.lru_cache(maxsize=COMPILED_CACHE_SIZE)
def _compiled(xml: str) -> mujoco.MjModel:
    return REGISTRY.compile(xml)


def compile_xml(xml: str) -> mujoco.MjModel:
    """Compile MJCF text; safe while other threads step (see :class:`CallbackRegistry`).

    The last few texts' models are kept unattached, and each call returns a fresh copy
    (``mj_copyModel``: the compiler's model, every array equal), so the simulators of one
    insect (the derivative budget's variants, a branch's corrector, repeated analyses) compile
    it once."""
    return copy.copy(_compiled(xml))
