"""mjhover: flight dynamics of hovering insects in MuJoCo.

The package is layered in subpackages, bottom up: ``core`` (units, errors, files),
``numerics`` and ``spec`` (side by side), ``insect`` (kinematics, planform, MJCF, body
state), ``physics`` (air loads, drive, callbacks, simulator), ``analysis`` (trim, orbit,
Floquet and averaged stability), then ``studies``, ``rl`` and ``viz`` (side by side) and
the ``cli``; see the README's architecture section.

Importing mjhover registers the Gymnasium ids (``mjhover/HawkmothHover-v0``, ...), which
builds no model, and appends a finder to ``sys.meta_path`` that answers only for the flat
module paths of mjhover 0.1 (``mjhover.stability`` ...), with an error naming the new path
(``mjhover.core.moved``). It sets no environment variable and picks no matplotlib backend.
"""

__version__ = "0.2.0"

from mjhover.core.errors import (
    ClusterError,
    ConvergenceError,
    DivergenceError,
    MjhoverError,
    OutputPathError,
    ParameterError,
    SpecError,
)
from mjhover.spec import InsectSpec, load_spec

from mjhover.core import moved  # isort: skip

from mjhover.rl import registration  # noqa: F401  isort: skip

moved.install()

__all__ = ["ClusterError", "ConvergenceError", "DivergenceError", "InsectSpec", "MjhoverError",
           "OutputPathError", "ParameterError", "SpecError", "load_spec"]
