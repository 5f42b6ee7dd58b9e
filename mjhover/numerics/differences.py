"""Central differences: the one home of the formula every Jacobian in mjhover uses.

Column j of the Jacobian of f at x is ``(f(x + h_j e_j) - f(x - h_j e_j)) / (2 h_j)``, with
an absolute step ``h_j > 0`` per variable (scaled to the variable's natural size by the
caller, never relative to a value that may be zero). :func:`central_jacobian` evaluates f on
all ``2 n`` probes in one batch call (so a caller can fly them in one threaded rollout);
:func:`central_quotient` forms the Jacobian from images a caller computed its own way (a
perturbation on a manifold, a control input, loads per velocity). Knows no insect.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mjhover.core.errors import ParameterError


def central_steps(x0: np.ndarray, eps: float, scale: np.ndarray | None = None,
                  name: str = "eps, scale") -> np.ndarray:
    """The steps ``eps * scale`` (``eps`` each where ``scale`` is None); ParameterError
    naming ``name`` (the caller's parameters) unless every step is positive and finite."""
    n = np.asarray(x0).size
    steps = eps * (np.ones(n) if scale is None else np.asarray(scale, dtype=float))
    if not np.all(np.isfinite(steps) & (steps > 0)):
        raise ParameterError(f"{name}: the steps must be positive and finite for every "
                             f"variable, got {eps!r}" + ("" if scale is None else " * scale"))
    return steps


def central_probes(x0: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """The ``2 n`` points ``x0 + h_j e_j`` (j = 0..n-1), then ``x0 - h_j e_j``, as rows."""
    x0 = np.asarray(x0, dtype=float)
    return np.concatenate([x0 + np.diag(steps), x0 - np.diag(steps)])


def central_quotient(plus: np.ndarray, minus: np.ndarray, steps: np.ndarray | float
                     ) -> np.ndarray:
    """The Jacobian (m, n) from images ``plus[j] = f(x + h_j e_j)``, ``minus[j] =
    f(x - h_j e_j)`` (each (n, m)) and the steps ``h`` (n,) or one step for all."""
    plus, minus = np.asarray(plus, dtype=float), np.asarray(minus, dtype=float)
    h = np.broadcast_to(np.asarray(steps, dtype=float), plus.shape[:1])
    return ((plus - minus) / (2 * h[:, None])).T


def central_jacobian(batch_map: Callable[[np.ndarray], np.ndarray], x0: np.ndarray,
                     steps: np.ndarray) -> np.ndarray:
    """Jacobian of f at ``x0``; ``batch_map`` maps the probes (2n, n) to their images
    (2n, m) in one call."""
    n = np.asarray(x0).size
    images = np.asarray(batch_map(central_probes(x0, steps)), dtype=float)
    return central_quotient(images[:n], images[n:], steps)
