"""The compiled aerodynamics backend: mjhover/_qsaero.c through ctypes.

The C library holds the same maths as the numpy reference (aero.py, kinematics.py and the
drive in sim.py) and is installed directly as MuJoCo's ``mjcb_passive``/``mjcb_control``, so
a step runs without entering Python (and works under threaded ``mujoco.rollout``). Models are
registered in the library's own table with their geometry and indices.

If the extension was not built (no C compiler at install time) or ``MJHOVER_BACKEND=numpy``
is set, :func:`library` returns None and mjhover runs on numpy, warning once.
"""

from __future__ import annotations

import ctypes
import glob
import importlib.util
import os
import warnings

import mujoco
import numpy as np

from mjhover.aero import BERMAN_WANG
from mjhover.drive import DRIVE_BANDWIDTH_STEPS

BACKEND_ENV = "MJHOVER_BACKEND"
COEFFICIENT_KIND = {"dickinson1999": 0}   # Berman & Wang sets: 1

_state: dict[str, object] = {"lib": None, "error": None, "warned": False}


def _load() -> ctypes.CDLL:
    if os.environ.get(BACKEND_ENV, "").strip().lower() == "numpy":
        raise OSError(f"{BACKEND_ENV}=numpy")
    spec = importlib.util.find_spec("mjhover._qsaero")
    if spec is None or not spec.origin:
        raise OSError("the compiled extension mjhover._qsaero was not built")
    folder = os.path.dirname(mujoco.__file__)
    candidates = sorted(glob.glob(os.path.join(folder, "libmujoco*.so*")) +
                        glob.glob(os.path.join(folder, "libmujoco*.dylib")))
    if not candidates:
        raise OSError(f"libmujoco not found in {folder}")
    ctypes.CDLL(candidates[0], mode=ctypes.RTLD_GLOBAL)   # already loaded; make it global
    lib = ctypes.CDLL(spec.origin)
    ptr = ctypes.c_void_p
    lib.mjh_register.argtypes = [ptr, ctypes.POINTER(ctypes.c_int),
                                 ctypes.POINTER(ctypes.c_double)]
    lib.mjh_register.restype = ctypes.c_int
    lib.mjh_unregister.argtypes = [ptr]
    lib.mjh_unregister.restype = None
    lib.mjh_wrenches.argtypes = [ptr, ptr, ctypes.POINTER(ctypes.c_double)]
    lib.mjh_wrenches.restype = ctypes.c_int
    lib.mjh_cycle_mean.argtypes = [ptr, ptr, ctypes.c_int, ctypes.POINTER(ctypes.c_double)]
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


def register(handler) -> bool:
    """Enter a WingHandler's model in the C table. Returns False if there is no library."""
    lib = library()
    if lib is None:
        return False
    sides = ("left", "right")
    ix = handler.indices
    aero = handler.aero
    left = aero["left"]
    body_dofs = list(ix.body_dofs)
    wing_dofs = list(ix.wing_dofs)
    if left.coefficients not in COEFFICIENT_KIND and left.coefficients not in BERMAN_WANG:
        raise ValueError(f"compiled backend: no coefficient set {left.coefficients!r}")
    coeff = COEFFICIENT_KIND.get(left.coefficients, 1)
    ct, cd0, cd90 = BERMAN_WANG.get(left.coefficients, (0.0, 0.0, 0.0))
    ints = [ix.body_id, *(ix.wing_id[s] for s in sides)]
    for table in (ix.wing_qpos, ix.wing_dof, ix.wing_act):
        for s in sides:
            ints += [int(v) for v in table[s]]
    ints += [len(body_dofs), *body_dofs, len(wing_dofs), *wing_dofs, len(left.chord), coeff,
             int(left.rotational_force), int(left.added_mass), int(handler.aerodynamics)]
    reals = [left.width, left.rho, ct, cd0, cd90, left.c_rot, left.eps_lift,
             left.eps_rot_velocity, handler.period, handler.stroke_plane_angle,
             DRIVE_BANDWIDTH_STEPS]
    reals += [*aero["left"].span_y, *aero["right"].span_y, *left.chord, *left.x_cp,
              *left.x_half_chord]
    int_arr = (ctypes.c_int * len(ints))(*ints)
    real_arr = (ctypes.c_double * len(reals))(*[float(r) for r in reals])
    slot = lib.mjh_register(ctypes.c_void_p(handler.model._address), int_arr, real_arr)
    if slot < 0:
        raise RuntimeError("compiled backend: model rejected (table full, more than 12 dofs, "
                           "more than 200 strips, or dofs, actuators or userdata other than "
                           "one body's and two wings' of 3 dofs each)")
    return True


def unregister(model_address: int) -> None:
    lib = library()
    if lib is not None:
        lib.mjh_unregister(ctypes.c_void_p(model_address))


def wrenches(model, data) -> np.ndarray:
    """(2, 2, 3): per wing (left, right) force and moment about the body CoM, world axes."""
    out = np.zeros(12)
    lib = library()
    status = lib.mjh_wrenches(ctypes.c_void_p(model._address), ctypes.c_void_p(data._address),
                              out.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))
    if status != 0:
        raise RuntimeError("model is not registered with the compiled backend")
    return out.reshape(2, 2, 3)


def cycle_mean(model, data, n: int) -> np.ndarray:
    """Body-fixed cycle means over n phases (see trim.cycle_mean), 15 values."""
    out = np.zeros(15)
    status = library().mjh_cycle_mean(ctypes.c_void_p(model._address),
                                      ctypes.c_void_p(data._address), n,
                                      out.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))
    if status != 0:
        raise RuntimeError("model is not registered with the compiled backend")
    return out


def passive(model, data) -> None:
    library().passive_callback(model._address, data._address)


def control(model, data) -> None:
    library().control_callback(model._address, data._address)
