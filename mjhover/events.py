"""Stability changes between two points of a branch, and where they happen (generic maths).

Two kinds of spectra (docs/checks.md#5-continuation-and-stability-changes):

* ``"multipliers"`` (Floquet): a value crosses the unit circle. A complex pair is a
  ``neimark_sacker`` crossing; a real multiplier through +1 a ``fold``, through -1 a ``flip``.
* ``"eigenvalues"`` (the averaged model): a value crosses the imaginary axis. A complex pair is
  a ``hopf`` crossing; a real eigenvalue through 0 a ``real`` one.

:func:`find_crossings` compares the spectra of two points, matched one to one by distance;
:func:`locate` brackets a crossing and finds the parameter where the tracked value's indicator
(|mu| - 1, or Re lambda) is zero, with :func:`scipy.optimize.brentq`. Nothing here knows an
insect: the tests run it on linear periodic systems whose crossing is analytic.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import optimize

KINDS = ("multipliers", "eigenvalues")
#: a value whose imaginary part is below this counts as real
IMAG_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Crossing:
    """A value that crosses between two points: its type, and its values at both points."""

    type: str
    value_a: complex
    value_b: complex


def indicator(value: complex, kind: str) -> float:
    """|mu| - 1 for a multiplier, Re(lambda) for an eigenvalue: zero on the boundary."""
    return float(abs(value) - 1.0) if kind == "multipliers" else float(np.real(value))


def crossing_type(value: complex, kind: str) -> str:
    """The name of a crossing by ``value`` (at or near the boundary)."""
    value = complex(value)
    if abs(value.imag) > IMAG_TOLERANCE:
        return "neimark_sacker" if kind == "multipliers" else "hopf"
    if kind == "multipliers":
        return "fold" if value.real > 0 else "flip"
    return "real"


def _check_kind(kind: str) -> None:
    if kind not in KINDS:
        raise ValueError(f"kind: {kind!r} is not one of {', '.join(KINDS)}")


def _matched(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Indices into b of the values nearest a, one to one."""
    rows, cols = optimize.linear_sum_assignment(np.abs(a[:, None] - b[None, :]))
    return cols[np.argsort(rows)]


def find_crossings(values_a: np.ndarray, values_b: np.ndarray, kind: str) -> list[Crossing]:
    """The values that cross the boundary between point a and point b (a complex pair
    once, by its member with Im >= 0)."""
    _check_kind(kind)
    a = np.asarray(values_a, dtype=complex)
    b = np.asarray(values_b, dtype=complex)
    if a.shape != b.shape:
        raise ValueError(f"values: {a.shape} and {b.shape} differ in shape")
    out = []
    for va, vb in zip(a, b[_matched(a, b)], strict=True):
        if indicator(va, kind) * indicator(vb, kind) >= 0:
            continue
        if min(va.imag, vb.imag) < -IMAG_TOLERANCE:
            continue   # the conjugate of a pair counted by its upper member
        boundary = vb if abs(indicator(vb, kind)) < abs(indicator(va, kind)) else va
        out.append(Crossing(crossing_type(boundary, kind), complex(va), complex(vb)))
    return out


def locate(evaluate: Callable[[float], np.ndarray], lo: float, hi: float,
           crossing: Crossing, kind: str, xtol: float = 1e-7
           ) -> tuple[float, np.ndarray]:
    """The parameter in [lo, hi] where ``crossing``'s value meets the boundary, and the whole
    spectrum there.

    ``evaluate(p)`` returns the spectrum at parameter p; ``crossing.value_a`` belongs to
    ``lo`` and ``value_b`` to ``hi``. At each trial point the tracked value is the one
    nearest the straight line between the two, so a pair's other member or another mode is
    never followed. Brent's method stops within ``xtol`` of the root.
    """
    _check_kind(kind)
    spectra: dict[float, np.ndarray] = {}

    def tracked(p: float) -> float:
        if p == lo:
            return indicator(crossing.value_a, kind)
        if p == hi:
            return indicator(crossing.value_b, kind)
        values = np.asarray(evaluate(p), dtype=complex)
        spectra[p] = values
        weight = (p - lo) / (hi - lo)
        guess = (1 - weight) * crossing.value_a + weight * crossing.value_b
        return indicator(values[int(np.argmin(np.abs(values - guess)))], kind)

    root = float(optimize.brentq(tracked, lo, hi, xtol=xtol))
    if root not in spectra:
        spectra[root] = np.asarray(evaluate(root), dtype=complex)
    return root, spectra[root]
