"""mjhover: flight dynamics of hovering insects in MuJoCo.

Data flow (one module, one job): spec.py (validated spec) -> planform.py (wing geometry and
mass) -> model.py (MJCF) -> sim.py (MuJoCo simulator, wing drive) with aero.py (quasi-steady
maths) behind callbacks.py (mjcb registry) -> trim.py (body-fixed trim) -> orbit.py (limit
cycle) -> floquet.py / averaged.py / validation.py -> stability.py -> report.py / plots.py ->
cli.py; envs/ (Gymnasium), dmc.py (dm_control) and control.py (LQR) on top.
"""

import os as _os

# Headless rendering works out of the box; a user's own MUJOCO_GL wins.
_os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"

from mjhover.errors import ConvergenceError, DivergenceError, MjhoverError, SpecError
from mjhover.spec import InsectSpec, load_spec

# Registers the Gymnasium ids (mjhover/HawkmothHover-v0, ...): cheap, no model is built.
from mjhover import envs  # noqa: F401  isort: skip

__all__ = ["ConvergenceError", "DivergenceError", "InsectSpec", "MjhoverError", "SpecError",
           "load_spec"]
