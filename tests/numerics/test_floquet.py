"""The generic Floquet engine on systems with known answers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate, linalg

from mjhover.numerics.floquet import exponents, mode_labels, monodromy_matrix, sort_order


def test_constant_coefficient_system_exponents_equal_eigenvalues():
    A = np.array([[0.1, 1.0, 0.0], [-1.0, 0.1, 0.3], [0.0, 0.2, -0.5]])
    period = 0.7
    step = linalg.expm(A * period)
    M = monodromy_matrix(lambda x: step @ x, np.zeros(3), eps=1e-3)
    result = exponents(M, period=period)
    expected = np.linalg.eigvals(A)
    assert np.allclose(result.exponents, expected[sort_order(expected)], atol=1e-10)
    assert np.allclose(np.exp(result.exponents * period), result.multipliers)


def _mathieu_rhs(a, q, c):
    def rhs(t, y):
        return [y[1], -c * y[1] - (a - 2 * q * np.cos(2 * t)) * y[0]]
    return rhs


@pytest.mark.parametrize(("a", "q", "c"), [(1.0, 0.2, 0.05), (2.5, 0.8, 0.1), (0.3, 0.6, 0.02)])
def test_damped_mathieu_against_an_independent_integration(a, q, c):
    """x'' + c x' + (a - 2 q cos 2t) x = 0 with period pi."""
    rhs = _mathieu_rhs(a, q, c)

    def period_map(x):
        sol = integrate.solve_ivp(rhs, (0, np.pi), x, rtol=1e-12, atol=1e-14, method="DOP853")
        return sol.y[:, -1]

    M = monodromy_matrix(period_map, np.zeros(2), eps=1e-3)
    # independent: integrate the variational equation Phi' = A(t) Phi from the identity
    def variational(t, y):
        P = y.reshape(2, 2)
        A = np.array([[0.0, 1.0], [-(a - 2 * q * np.cos(2 * t)), -c]])
        return (A @ P).ravel()

    Phi = integrate.solve_ivp(variational, (0, np.pi), np.eye(2).ravel(), rtol=1e-12,
                              atol=1e-14, method="DOP853").y[:, -1].reshape(2, 2)
    assert np.allclose(M, Phi, atol=1e-8)
    result = exponents(M, period=np.pi)
    # Liouville: the product of the multipliers is exp(-c T)
    assert np.prod(result.multipliers).real == pytest.approx(np.exp(-c * np.pi), rel=1e-8)
    assert np.sum(result.exponents).real == pytest.approx(-c, rel=1e-7)


def test_mathieu_instability_tongue_is_found():
    """Inside the first tongue (a near 1, q large enough) the undamped Mathieu is unstable."""
    rhs = _mathieu_rhs(1.0, 0.3, 0.0)
    pm = lambda x: integrate.solve_ivp(rhs, (0, np.pi), x, rtol=1e-12, atol=1e-14).y[:, -1]  # noqa: E731
    result = exponents(monodromy_matrix(pm, np.zeros(2), eps=1e-3), period=np.pi)
    assert result.exponents[0].real > 0.05
    assert np.prod(np.abs(result.multipliers)) == pytest.approx(1.0, rel=1e-7)


def test_labels_and_sorting():
    rho = np.array([-0.1, 0.05 + 0.1j, -0.01, 0.05 - 0.1j])
    ordered = rho[sort_order(rho)]
    assert ordered[0] == 0.05 + 0.1j and ordered[1] == 0.05 - 0.1j
    assert list(mode_labels(ordered)) == ["unstable oscillatory", "unstable oscillatory",
                                          "slow subsidence", "fast subsidence"]
    with pytest.raises(ValueError):
        monodromy_matrix(lambda x: x, np.zeros(2), eps=0.0)


def test_split_modes_never_splits_a_conjugate_pair():
    """Block-diagonal M: a real mode of the first coordinates (body), a real mode of the last
    (air), and an oscillation that mixes both equally. Asked for two air modes, the split
    gives the real air mode alone: the pair, whose halves share their share, stays whole with
    the body's, never half on each side."""
    from mjhover.numerics.floquet import split_modes

    rotation = 0.6 * np.array([[np.cos(0.4), -np.sin(0.4)], [np.sin(0.4), np.cos(0.4)]])
    M = np.zeros((4, 4))
    M[0, 0] = 0.9                      # body
    M[3, 3] = 0.2                      # air
    M[np.ix_([1, 2], [1, 2])] = rotation   # coordinate 1 body, 2 air: the mixed pair
    body, air = split_modes(exponents(M), rows=[2, 3], count=2)
    assert np.allclose(air.multipliers, [0.2])
    assert len(body.exponents) == 3
    assert np.sum(np.abs(body.exponents.imag) > 1e-12) == 2   # both halves of the pair
