"""Central differences against analytic Jacobians."""

import numpy as np
import pytest

from mjhover.numerics.differences import (
    central_jacobian,
    central_probes,
    central_quotient,
    central_steps,
)


def f(x: np.ndarray) -> np.ndarray:
    return np.array([x[0] ** 2 * x[1], np.sin(x[1]), np.exp(x[0]) + x[2] ** 3])


def f_jacobian(x: np.ndarray) -> np.ndarray:
    return np.array([[2 * x[0] * x[1], x[0] ** 2, 0.0],
                     [0.0, np.cos(x[1]), 0.0],
                     [np.exp(x[0]), 0.0, 3 * x[2] ** 2]])


def test_the_jacobian_of_a_known_function_is_second_order_accurate():
    x0 = np.array([0.7, -0.4, 1.3])
    errors = []
    for h in (1e-2, 5e-3):
        J = central_jacobian(lambda probes: np.array([f(p) for p in probes]), x0,
                             central_steps(x0, h, scale=np.array([1.0, 2.0, 0.5])))
        errors.append(np.abs(J - f_jacobian(x0)).max())
    assert errors[0] < 1e-3
    assert errors[0] / errors[1] == pytest.approx(4.0, rel=0.05)   # halving h quarters it


def test_probes_and_quotient_of_a_linear_map_are_exact():
    A = np.array([[1.0, 2.0], [3.0, -4.0], [0.5, 0.25]])
    x0 = np.array([0.25, -0.125])
    steps = np.array([0.5, 0.25])   # dyadic numbers: every operation is exact in binary
    probes = central_probes(x0, steps)
    assert np.array_equal(probes, [[0.75, -0.125], [0.25, 0.125], [-0.25, -0.125], [0.25, -0.375]])
    images = probes @ A.T
    assert np.array_equal(central_quotient(images[:2], images[2:], steps), A)


@pytest.mark.parametrize("eps", [0.0, -1e-6, float("nan"), float("inf")])
def test_a_step_that_is_not_positive_and_finite_is_refused(eps):
    with pytest.raises(ValueError, match="positive and finite"):
        central_steps(np.zeros(2), eps)
