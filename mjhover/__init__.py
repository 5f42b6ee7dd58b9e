"""mjhover: flight dynamics of hovering insects in MuJoCo.

The package is layered, bottom up: core (units, errors, io), pure maths (spec, planform,
kinematics, reference, floquet, shooting), the MJCF model, physics (body state, aero, drive,
native, callbacks, handler, guard), the simulator, analysis (trim, periods, orbit, monodromy,
averaged, validation, stability), consumers (flight, task, environments, control) and
presentation (text, plots, render, cli); see the README's architecture section.

Importing mjhover has one side effect: it registers the Gymnasium ids
(``mjhover/HawkmothHover-v0``, ...), which builds no model. It sets no environment variable
and picks no matplotlib backend.
"""

__version__ = "0.1.0"

from mjhover.errors import ConvergenceError, DivergenceError, MjhoverError, SpecError
from mjhover.spec import InsectSpec, load_spec

from mjhover import registration  # noqa: F401  isort: skip

__all__ = ["ConvergenceError", "DivergenceError", "InsectSpec", "MjhoverError", "SpecError",
           "load_spec"]
