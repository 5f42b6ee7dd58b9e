"""mjhover: flight dynamics of hovering insects in MuJoCo.

Data flow (one module, one job): spec.py (validated spec) -> planform.py (wing geometry and
mass) -> model.py (MJCF) -> sim.py (MuJoCo simulator, wing drive) with aero.py (quasi-steady
maths) behind callbacks.py (mjcb registry) -> trim.py (body-fixed trim) -> simulate.py
(headless flight) -> report.py (output) -> cli.py.
"""

import os as _os

# Headless rendering works out of the box; a user's own MUJOCO_GL wins.
_os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"

from mjhover.errors import ConvergenceError, DivergenceError, MjhoverError, SpecError
from mjhover.spec import InsectSpec, load_spec

__all__ = ["ConvergenceError", "DivergenceError", "InsectSpec", "MjhoverError", "SpecError",
           "load_spec"]
