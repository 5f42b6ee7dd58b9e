"""The compiled aerodynamics backend: mjhover/physics/_qsaero.c through ctypes.

The C library holds the same maths as the numpy reference (aero.py, kinematics.py, drive.py
and the numpy path of ``handler.WingHandler``) and is installed directly as MuJoCo's
``mjcb_passive``/``mjcb_control``, so a step runs without entering Python (and works under
threaded ``mujoco.rollout``). Models are registered in the library's own table with their
geometry and indices, as one ``mjhRegistration`` struct (_qsaero.h), which
:class:`Registration` mirrors field for field.

Each exported C function and its numpy twin:

* ``mjh_register`` / ``mjh_unregister`` (:func:`register`, which returns a
  :class:`NativeEntry` tied to the model's lifetime, and ``NativeEntry.release``; called by
  ``handler.attach`` and ``WingHandler.detach``): the numpy side keeps the same data on the
  WingHandler (its ``indices`` and ``aero`` AeroModels), and forgets a model with the
  callback registry (``REGISTRY.unregister``). ``mjh_table_capacity`` / ``mjh_table_used``
  (:func:`table_usage`) and ``mjh_registered`` (:func:`registered`): no numpy twin.
* ``mjh_passive``, the ``mjcb_passive``: ``WingHandler.passive`` on numpy, i.e. per wing
  ``aero.quasi_steady_wrench`` + ``aero.added_mass_wrench`` (``numpy_wing_wrenches``)
  applied at the body with ``mj_applyFT``; nothing with ``aerodynamics=False``.
* ``mjh_control``, the ``mjcb_control``: the numpy drive, ``drive.apply_drive`` with
  ``drive.drive_accelerations`` (``kinematics.joint_state``, DRIVE_BANDWIDTH_STEPS).
* ``mjh_wrenches`` (:func:`wrenches`): ``WingHandler.numpy_wing_wrenches``.
* ``mjh_cycle_mean`` (:func:`cycle_mean`): ``trim._numpy_cycle_mean``; with a Wagner lag
  each phase's lag terms, ``WingHandler.lag_terms`` (both leave the periodic deficit to
  ``trim.lag_deficit_means``).
* ``mjh_kernels`` / ``mjh_kernels_baseline`` (tests only): the branch-free kernels of
  _qsaero_kernels.h against ``np.tanh``, ``np.arctan2``, ``np.sin``/``np.cos`` and
  ``1 / np.sqrt``.
* ``mjh_instruction_set`` (:func:`instruction_set`): none; which version of the
  multi-versioned strip loop this CPU runs.
* ``mjh_interface_version``, ``mjh_nparam``, ``mjh_registration_size``: checked by
  :func:`_load` against :data:`INTERFACE_VERSION`, ``kinematics.N_PARAMS`` and
  ``ctypes.sizeof(Registration)``; a library that disagrees (a stale build) is refused.

Inside, ``joint_state``, ``joint_motion``, ``strip_forces``, ``quasi_steady_wrenches`` (both
wings' strips in one loop) and ``added_mass_wrench`` follow their namesakes in kinematics.py
and aero.py. Five differences are deliberate (each is the same maths, rounded differently,
and the tests hold the two backends to 1e-12 in the wrenches, 1e-10 over a period):

1. **Closed-form added mass.** ``V_n = w_x y - w_y x`` is linear in the strip's half-chord
   point (x, y), so the sums over the strips reduce to the strip moments ``sum m_a x``,
   ``sum m_a y``, ``sum m_a x^2``, ``sum m_a x y``, ``sum m_a y^2`` (``m_a = pi/4 rho c^2 dr``),
   computed once at registration; numpy sums the strips at every call.
2. **The cdof projection of the wrench.** ``mjh_passive`` sums both wings' wrenches and, on a
   body that is a child of the world whose own dofs are all its chain has, adds
   ``v_i . F + w_i . (T + (p - c) x F)`` to ``qfrc_passive`` for each body dof, with
   ``(w_i, v_i) = cdof_i``, p the body origin and c its subtree CoM: what ``mj_applyFT`` at p
   computes. numpy calls ``mj_applyFT`` once per wing (the C calls it once, with the summed
   wrench, for any other body).
3. **The sparse-M drive.** numpy forms the dense inertia with ``mj_fullM`` and solves
   ``M_bb a_b = f_b - M_bw a_w`` with ``np.linalg.solve``; the C reads the blocks M_bb, M_bw
   and M_ww straight from the rows of MuJoCo's sparse lower triangle ``d->M`` (addresses
   found, and the layout checked, at registration) and solves by a 3x3 cofactor inverse
   (3 body dofs), 3x3 blocks with the Schur complement (6), or Cholesky (other counts).
4. **C_L and C_D rewritten.** The C never forms C_L or C_D alone: it computes ``C_L |v|^2`` and
   ``C_D |v|^2`` from v_c and v_n and scales them by ``q / |v|^2 = 1/2 rho c dr / |v|``
   (1/|v| by the kernels' reciprocal square root). Berman & Wang: ``C_T sin 2a |v|^2 =
   2 C_T |v_c| |v_n|`` and ``(C_D0 cos^2 a + C_D90 sin^2 a) |v|^2 = C_D0 v_c^2 + C_D90 v_n^2``,
   with no angle and no trigonometry. Dickinson et al.: ``a = atan2(|v_n|, |v_c|)`` in radians
   by the branch-free kernel, ``0.225 + 1.58 sin(2.13 a - 7.20 pi/180)`` and
   ``1.92 - 1.55 cos(2.04 a - 9.82 pi/180)`` with the degree offsets converted once (numpy
   converts a to degrees and the argument back to radians), times ``v_c^2 + v_n^2``.

5. **Closed-form lag deficit.** The Wagner lag's unit-deficit force ``rho dr (c / c_bar)
   (v_n, -v_c)`` per strip is linear in the strip's span position, so its sums are those of
   the strip moments ``sum w``, ``sum w y``, ``sum w y^2``, ``sum w x_cp``, ``sum w x_cp y``
   (``w = c / c_bar``), computed once at registration; numpy
   (``aero.deficit_wrench``) sums the strips.

Elsewhere the C uses the branch-free kernels of _qsaero_kernels.h where numpy calls libm (the
two tanh sign switches share one division), and counts a speed with ``|v|^2 <= 1e-280``
(mm/ms)^2 as 0.

**The model table** (docs/design.md#17-the-model-table). An entry is keyed by the mjModel
pointer and lives exactly as long as its model: :func:`register` is the only way the package
enters one, and it ties the entry to the model with ``weakref.finalize`` (its own finalizer,
whoever calls it), releasing exactly that registration (by its id, so a stale finalizer never
removes a later registration at the same address). In C, every lookup also compares the
model's signature (its sizes and its attachment stamp, see ``Signature`` in _qsaero.c) with
the one stored at registration, so that a different model at a recycled address counts as
unregistered. :data:`TABLE_CAPACITY` models fit at once; one more is a
:class:`~mjhover.core.errors.TableFullError`.

If the extension was not built (no C compiler at install time), is stale, or
``MJHOVER_BACKEND=numpy`` is set, :func:`library` returns None and mjhover runs on numpy,
warning once.
"""

from __future__ import annotations

import ctypes
import glob
import importlib.util
import os
import warnings
import weakref

import mujoco
import numpy as np

from mjhover.core.errors import ParameterError, TableFullError, require_int
from mjhover.core.privates import address
from mjhover.insect.kinematics import N_PARAMS
from mjhover.physics.aero import BERMAN_WANG
from mjhover.physics.drive import DRIVE_BANDWIDTH_STEPS

BACKEND_ENV = "MJHOVER_BACKEND"
COEFFICIENT_KIND = {"dickinson1999": 0}   # Berman & Wang sets: 1

# _qsaero.h's MJH_INTERFACE_VERSION: raised in both with any change to Registration or to an
# exported function's signature, so that a library built from other sources is refused
INTERFACE_VERSION = 7
MAXSTRIP = 200     # MJH_MAXSTRIP: strips per wing
MAXBODYDOF = 6     # MJH_MAXBODYDOF
NWINGDOF = 6       # MJH_NWINGDOF
TABLE_CAPACITY = 256   # MJH_MAXENTRY: models registered at once
REFUSED = -1       # MJH_REFUSED
TABLE_FULL = -2    # MJH_TABLE_FULL
REINSTALL = "reinstall with pip install -e ."

_int, _double = ctypes.c_int, ctypes.c_double


class Registration(ctypes.Structure):
    """``mjhRegistration`` of _qsaero.h, field for field (each field is described there)."""

    _fields_ = [
        ("body_id", _int),
        ("wing_id", _int * 2),
        ("wing_qpos", (_int * 3) * 2),
        ("wing_dof", (_int * 3) * 2),
        ("wing_act", (_int * 3) * 2),
        ("nbody_dofs", _int),
        ("body_dofs", _int * MAXBODYDOF),
        ("nwing_dofs", _int),
        ("wing_dofs", _int * NWINGDOF),
        ("nstrip", _int),
        ("coefficients", _int),
        ("rotational_force", _int),
        ("added_mass", _int),
        ("aerodynamics", _int),
        ("inflow_act", _int),
        ("lag_act", (_int * 2) * 2),
        ("strip_width", _double),
        ("air_density", _double),
        ("c_t", _double),
        ("c_d0", _double),
        ("c_d90", _double),
        ("c_rot", _double),
        ("lift_scale", _double),
        ("drag_scale", _double),
        ("eps_lift", _double),
        ("eps_rot_velocity", _double),
        ("period", _double),
        ("stroke_plane_angle", _double),
        ("drive_bandwidth_steps", _double),
        ("disc_area", _double),
        ("disc_radius", _double),
        ("hover_inflow", _double),
        ("disc_normal", _double * 3),
        ("lag_reference_radius", _double),
        ("lag_mean_chord", _double),
        ("lag_reference_velocity", _double),
        ("span_y", (_double * MAXSTRIP) * 2),
        ("chord", _double * MAXSTRIP),
        ("x_cp", _double * MAXSTRIP),
        ("x_half_chord", _double * MAXSTRIP),
    ]


_state: dict[str, object] = {"lib": None, "error": None, "warned": False}


def _int_function(lib: ctypes.CDLL, name: str) -> int:
    function = getattr(lib, name)
    function.argtypes = []
    function.restype = ctypes.c_int
    return function()


def _check_interface(lib: ctypes.CDLL) -> None:
    """Refuse a library built from other sources than this native.py (a stale build)."""
    try:
        version = _int_function(lib, "mjh_interface_version")
    except AttributeError:
        version = 1   # the library predates the exported version
    if version != INTERFACE_VERSION:
        raise OSError(f"stale compiled extension: interface version {version}, expected "
                      f"{INTERFACE_VERSION}; {REINSTALL}")
    nparam = _int_function(lib, "mjh_nparam")
    if nparam != N_PARAMS:
        raise OSError(f"stale compiled extension: {nparam} kinematic parameters per wing, "
                      f"expected {N_PARAMS} (kinematics.N_PARAMS); {REINSTALL}")
    size = _int_function(lib, "mjh_registration_size")
    if size != ctypes.sizeof(Registration):
        raise OSError(f"stale compiled extension: its registration struct has {size} bytes, "
                      f"native.Registration {ctypes.sizeof(Registration)}; {REINSTALL}")


BACKEND_ENV_VALUES = ("numpy", "c", "auto")   # or unset/empty: auto


def requested_backend() -> str:
    """``MJHOVER_BACKEND``, lower case (``auto`` when unset or empty); ParameterError naming
    it unless one of :data:`BACKEND_ENV_VALUES` (a typo fell silently back to auto)."""
    value = os.environ.get(BACKEND_ENV, "").strip().lower() or "auto"
    if value not in BACKEND_ENV_VALUES:
        raise ParameterError(f"{BACKEND_ENV}: {os.environ[BACKEND_ENV]!r} is not one of "
                             f"{', '.join(BACKEND_ENV_VALUES)} (or unset)")
    return value


def _load() -> ctypes.CDLL:
    if requested_backend() == "numpy":
        raise OSError(f"{BACKEND_ENV}=numpy")
    spec = importlib.util.find_spec("mjhover.physics._qsaero")
    if spec is None or not spec.origin:
        raise OSError("the compiled extension mjhover.physics._qsaero was not built")
    folder = os.path.dirname(mujoco.__file__)
    candidates = sorted(glob.glob(os.path.join(folder, "libmujoco*.so*")) +
                        glob.glob(os.path.join(folder, "libmujoco*.dylib")))
    if not candidates:
        raise OSError(f"libmujoco not found in {folder}")
    ctypes.CDLL(candidates[0], mode=ctypes.RTLD_GLOBAL)   # already loaded; make it global
    lib = ctypes.CDLL(spec.origin)
    _check_interface(lib)
    ptr = ctypes.c_void_p
    ulonglong = ctypes.c_ulonglong
    lib.mjh_register.argtypes = [ptr, ctypes.POINTER(Registration), ctypes.POINTER(ulonglong)]
    lib.mjh_register.restype = ctypes.c_int
    lib.mjh_unregister.argtypes = [ptr, ulonglong]
    lib.mjh_unregister.restype = None
    lib.mjh_registered.argtypes = [ptr]
    lib.mjh_registered.restype = ctypes.c_int
    for name in ("mjh_table_capacity", "mjh_table_used"):
        getattr(lib, name).argtypes = []
        getattr(lib, name).restype = ctypes.c_int
    lib.mjh_wrenches.argtypes = [ptr, ptr, ctypes.POINTER(ctypes.c_double)]
    lib.mjh_wrenches.restype = ctypes.c_int
    lib.mjh_cycle_mean.argtypes = [ptr, ctypes.POINTER(ptr), ctypes.c_int, ctypes.c_int,
                                   ctypes.POINTER(ctypes.c_double),
                                   ctypes.POINTER(ctypes.c_double)]
    lib.mjh_cycle_mean.restype = ctypes.c_int
    lib.mjh_instruction_set.argtypes = []
    lib.mjh_instruction_set.restype = ctypes.c_char_p
    callback = ctypes.CFUNCTYPE(None, ptr, ptr)
    lib.passive_callback = callback(("mjh_passive", lib))
    lib.control_callback = callback(("mjh_control", lib))
    return lib


def library() -> ctypes.CDLL | None:
    """The loaded C library, or None when only numpy is available."""
    if _state["lib"] is None and _state["error"] is None:
        try:
            _state["lib"] = _load()
        except OSError as exc:
            _state["error"] = str(exc)
    return _state["lib"]  # type: ignore[return-value]


def backend_name() -> str:
    return "c" if library() is not None else "numpy"


def instruction_set() -> str | None:
    """The instruction set the compiled callbacks run with on this CPU, or None (numpy)."""
    lib = library()
    return None if lib is None else lib.mjh_instruction_set().decode()


def unavailable_reason() -> str | None:
    library()
    return _state["error"]  # type: ignore[return-value]


def warn_numpy_fallback() -> None:
    """Warn once that the slower numpy backend is in use."""
    if _state["warned"] or library() is not None:
        return
    _state["warned"] = True
    if os.environ.get(BACKEND_ENV, "").strip().lower() == "numpy":
        return   # asked for explicitly
    warnings.warn(f"compiled aerodynamics unavailable ({_state['error']}); "
                  "using the numpy backend (about 100 times slower)", RuntimeWarning, stacklevel=3)


def _fill(array, values, kind) -> int:
    """Copy as many of ``values`` into the ctypes ``array`` as fit; returns how many there are
    (the count mjh_register checks, refusing one beyond the array)."""
    values = list(values)
    for i, value in enumerate(values[:len(array)]):
        array[i] = kind(value)
    return len(values)


def build_registration(handler) -> Registration:
    """A WingHandler's model, indices and wing geometry as mjh_register takes them.

    Reads the handler's model, indices (a :class:`mjhover.physics.drive.ModelIndices`: body_id,
    wing_id, wing_qpos, wing_dof, wing_act, body_dofs, wing_dofs), aero (side -> AeroModel),
    aerodynamics, period, stroke_plane_angle, inflow_act and inflow (an
    :class:`~mjhover.insect.inflow.InflowDisc` or None), lag_act and circulation (a
    :class:`~mjhover.insect.circulation.CirculationLag` or None) only.
    """
    sides = ("left", "right")
    ix = handler.indices
    aero = handler.aero
    left = aero["left"]
    if left.coefficients not in COEFFICIENT_KIND and left.coefficients not in BERMAN_WANG:
        raise ValueError(f"compiled backend: no coefficient set {left.coefficients!r}")
    reg = Registration()
    reg.body_id = int(ix.body_id)
    for i, s in enumerate(sides):
        reg.wing_id[i] = int(ix.wing_id[s])
        for name in ("wing_qpos", "wing_dof", "wing_act"):
            if _fill(getattr(reg, name)[i], getattr(ix, name)[s], int) != 3:
                raise ValueError(f"compiled backend: {name}[{s!r}] is not one per wing joint")
    reg.nbody_dofs = _fill(reg.body_dofs, ix.body_dofs, int)
    reg.nwing_dofs = _fill(reg.wing_dofs, ix.wing_dofs, int)
    reg.nstrip = len(left.chord)
    reg.coefficients = COEFFICIENT_KIND.get(left.coefficients, 1)
    reg.rotational_force = int(left.rotational_force)
    reg.added_mass = int(left.added_mass)
    reg.aerodynamics = int(handler.aerodynamics)
    reg.strip_width = float(left.width)
    reg.air_density = float(left.rho)
    reg.c_t, reg.c_d0, reg.c_d90 = BERMAN_WANG.get(left.coefficients, (0.0, 0.0, 0.0))
    reg.c_rot = float(left.c_rot)
    reg.lift_scale = float(left.lift_scale)
    reg.drag_scale = float(left.drag_scale)
    reg.eps_lift = float(left.eps_lift)
    reg.eps_rot_velocity = float(left.eps_rot_velocity)
    reg.period = float(handler.period)
    reg.stroke_plane_angle = float(handler.stroke_plane_angle)
    reg.drive_bandwidth_steps = float(DRIVE_BANDWIDTH_STEPS)
    reg.inflow_act = int(handler.inflow_act)
    if handler.inflow is not None:
        reg.disc_area = float(handler.inflow.area_mm2)
        reg.disc_radius = float(handler.inflow.radius_mm)
        reg.hover_inflow = float(handler.inflow.hover_inflow)
        _fill(reg.disc_normal, handler.inflow.normal_body, float)
    for i, s in enumerate(sides):
        _fill(reg.lag_act[i], handler.lag_act[s], int)
    if handler.circulation is not None:
        reg.lag_reference_radius = float(handler.circulation.reference_radius_mm)
        reg.lag_mean_chord = float(handler.circulation.mean_chord_mm)
        reg.lag_reference_velocity = float(handler.circulation.reference_velocity)
    for i, s in enumerate(sides):
        _fill(reg.span_y[i], aero[s].span_y, float)
    _fill(reg.chord, left.chord, float)
    _fill(reg.x_cp, left.x_cp, float)
    _fill(reg.x_half_chord, left.x_half_chord, float)
    return reg


class NativeEntry:
    """One registration of a model in the C table, alive as long as the model at most.

    A finalizer on the model releases it when the model is freed; :meth:`release` does so
    now (idempotent; the finalizer then does nothing). It releases only this registration (by
    its id): a later registration of the same model stays.
    """

    def __init__(self, model, registration_id: int):
        self.id = registration_id
        self._release = weakref.finalize(model, _unregister, address(model), registration_id)

    def release(self) -> None:
        self._release()

    @property
    def alive(self) -> bool:
        return self._release.alive


def _unregister(model_address: int, registration_id: int) -> None:
    lib = library()
    if lib is not None:
        lib.mjh_unregister(ctypes.c_void_p(model_address), ctypes.c_ulonglong(registration_id))


def register(handler) -> NativeEntry | None:
    """Enter a WingHandler's model in the C table, tied to the model's lifetime; None if there
    is no library. The model's signature (sizes and attachment stamp) is read now, so stamp
    the model first (``handler.attach`` does). Re-registering a model replaces its entry.

    Raises :class:`~mjhover.core.errors.TableFullError` when :data:`TABLE_CAPACITY` models are
    registered, RuntimeError when the model is not one the compiled backend can drive.
    """
    lib = library()
    if lib is None:
        return None
    reg = build_registration(handler)
    model = handler.model
    registration_id = ctypes.c_ulonglong(0)
    slot = lib.mjh_register(ctypes.c_void_p(address(model)), ctypes.byref(reg),
                            ctypes.byref(registration_id))
    if slot == TABLE_FULL:
        raise TableFullError(
            f"the compiled backend's model table is full: at most {TABLE_CAPACITY} insect "
            "models can be attached at once; close environments you no longer use "
            "(env.close()) or drop simulators and models, then try again")
    if slot < 0:
        raise RuntimeError("compiled backend: model rejected (more than 12 dofs, more than "
                           f"{MAXSTRIP} strips, or dofs, actuators or userdata other than one "
                           "body's and two wings' of 3 dofs each)")
    return NativeEntry(model, registration_id.value)


def registered(model) -> bool:
    """Whether the C table drives ``model`` (its pointer and its signature are registered)."""
    lib = library()
    return lib is not None and bool(lib.mjh_registered(ctypes.c_void_p(address(model))))


def table_usage() -> tuple[int, int]:
    """(slots in use, capacity) of the C table; (0, TABLE_CAPACITY) without the library."""
    lib = library()
    if lib is None:
        return 0, TABLE_CAPACITY
    return lib.mjh_table_used(), lib.mjh_table_capacity()


def free_slots() -> int | None:
    """Models the compiled backend's table can still take, or None where no table applies
    (the numpy backend: ``MJHOVER_BACKEND=numpy`` or no compiled library), which has no
    limit."""
    if library() is None:
        return None
    used, capacity = table_usage()
    return capacity - used


def require_table_room(name: str, count: int, reserved: int = 0, per_item: int = 1) -> int:
    """``count`` (a whole number >= 1) as an int; :class:`ParameterError` naming ``name``
    unless the compiled backend's table has room for ``count`` items of ``per_item`` models
    each beside ``reserved`` more models. With the numpy backend (:func:`free_slots` None)
    any count fits."""
    count = require_int(name, count, 1)
    free = free_slots()
    if free is not None and count * per_item > max(per_item, free - reserved):
        most = max(1, (free - reserved) // per_item)
        held = f", {reserved} of them held back for other models" if reserved else ""
        each = f" (of {per_item} models each)" if per_item > 1 else ""
        raise ParameterError(f"{name}: {count}{each} is more than the compiled backend's model "
                             f"table has free ({free} of {TABLE_CAPACITY}{held}; close "
                             f"environments no longer used); allowed [1, {most}], integer")
    return count


def wrenches(model, data) -> np.ndarray:
    """(2, 2, 3): per wing (left, right) force and moment about the body CoM, world axes."""
    out = np.zeros(12)
    lib = library()
    status = lib.mjh_wrenches(ctypes.c_void_p(address(model)), ctypes.c_void_p(address(data)),
                              out.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))
    if status != 0:
        raise RuntimeError("model is not registered with the compiled backend")
    return out.reshape(2, 2, 3)


def cycle_mean(model, datas: list, n: int, lag: bool = False
               ) -> tuple[np.ndarray, np.ndarray | None]:
    """Body-fixed cycle means over n phases (see trim.cycle_mean), 15 values, with no
    Wagner-lag deficit, and with ``lag`` (a model with a lag) each phase's lag terms, (n, 2, 8):
    per wing the change of its reference circulation, the section's speed, and the force and
    moment about the CoM of a unit deficit (else None). ``datas``: the MjData to place the
    wings on, all holding the same body state and userdata; each takes a share of the phases
    in a thread of its own (the first in the calling one, with the GIL released), and the
    phases' terms are summed in order, so any number of datas gives the same bits."""
    out = np.zeros(15)
    terms = np.zeros((n, 2, 8)) if lag else None
    pointers = (ctypes.c_void_p * len(datas))(*(address(d) for d in datas))
    double_p = ctypes.POINTER(ctypes.c_double)
    status = library().mjh_cycle_mean(ctypes.c_void_p(address(model)), pointers, len(datas),
                                      n, out.ctypes.data_as(double_p),
                                      None if terms is None else terms.ctypes.data_as(double_p))
    if status != 0:
        raise RuntimeError("model is not registered with the compiled backend")
    return out, terms


def passive(model, data) -> None:
    library().passive_callback(address(model), address(data))


def control(model, data) -> None:
    library().control_callback(address(model), address(data))
