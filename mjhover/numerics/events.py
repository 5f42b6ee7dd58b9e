"""Stability changes between two points of a branch, and where they happen (generic maths).

Two kinds of spectra (docs/checks.md#5-continuation-and-stability-changes):

* ``"multipliers"`` (Floquet): a value crosses the unit circle. A complex pair is a
  ``neimark_sacker`` crossing; a real multiplier through +1 a ``fold``, through -1 a ``flip``.
* ``"eigenvalues"`` (the averaged model): a value crosses the imaginary axis. A complex pair is
  a ``hopf`` crossing; a real eigenvalue through 0 a ``real`` one.

:func:`find_crossings` compares the spectra of two points by counting the values outside
(|mu| > 1, or Re lambda > 0): where the count differs, the values have crossed. Each crossing
is a *level* of the ordered spectrum: with c values outside on one side and c + 1 on the
other, the (c + 1)-th largest indicator (|mu| - 1, or Re lambda) changes sign, and that order
statistic is a continuous function of the parameter whatever the values do in between (a
complex pair that splits into two reals, or two modes that swap places). :func:`locate`
finds its zero with :func:`scipy.optimize.brentq`; the crossing's type is that of the value at
that level there. Nothing here knows an insect: the tests run it on linear periodic systems
whose crossing is analytic.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import optimize

from mjhover.core.errors import ParameterError

KINDS = ("multipliers", "eigenvalues")
#: a value whose imaginary part is below this counts as real
IMAG_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Crossing:
    """A crossing between two points: its type, its level (0: the largest indicator) and the
    values at that level at both points."""

    type: str
    level: int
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
        raise ParameterError(f"kind: {kind!r} is not one of {', '.join(KINDS)}")


def ordered(values: np.ndarray, kind: str) -> np.ndarray:
    """The values by indicator, largest first."""
    values = np.asarray(values, dtype=complex)
    return values[np.argsort([-indicator(v, kind) for v in values], kind="stable")]


def outside(values: np.ndarray, kind: str) -> int:
    """How many values lie outside the boundary (unstable)."""
    return sum(indicator(v, kind) > 0 for v in np.asarray(values, dtype=complex))


def find_crossings(values_a: np.ndarray, values_b: np.ndarray, kind: str) -> list[Crossing]:
    """The crossings between point a and point b, one per level whose indicator changes
    sign (a complex pair once: its two members share a level's zero)."""
    _check_kind(kind)
    a, b = ordered(values_a, kind), ordered(values_b, kind)
    if a.shape != b.shape:
        raise ParameterError(f"values: {a.shape} and {b.shape} differ in shape")
    count_a, count_b = outside(a, kind), outside(b, kind)
    side = a if count_a > count_b else b
    out: list[Crossing] = []
    level = min(count_a, count_b)
    while level < max(count_a, count_b):
        value = side[level]
        out.append(Crossing(crossing_type(value, kind), level, complex(a[level]),
                            complex(b[level])))
        pair = abs(value.imag) > IMAG_TOLERANCE
        level += 2 if pair and level + 1 < max(count_a, count_b) else 1
    return out


def locate(evaluate: Callable[[float], np.ndarray], lo: float, hi: float,
           crossing: Crossing, kind: str, xtol: float = 1e-7
           ) -> tuple[float, np.ndarray]:
    """The parameter between ``lo`` (point a) and ``hi`` (point b) where ``crossing``'s level
    meets the boundary, and the whole spectrum there.

    ``evaluate(p)`` returns the spectrum at parameter p. Brent's method on the level's
    indicator stops within ``xtol`` of the root; either order of ``lo`` and ``hi`` works.
    """
    _check_kind(kind)
    ends = {lo: indicator(crossing.value_a, kind), hi: indicator(crossing.value_b, kind)}
    spectra: dict[float, np.ndarray] = {}

    def level_indicator(p: float) -> float:
        if p in ends:
            return ends[p]
        spectra[p] = np.asarray(evaluate(p), dtype=complex)
        return indicator(ordered(spectra[p], kind)[crossing.level], kind)

    root = float(optimize.brentq(level_indicator, min(lo, hi), max(lo, hi), xtol=xtol))
    if root not in spectra:
        spectra[root] = np.asarray(evaluate(root), dtype=complex)
    return root, spectra[root]


def type_at(spectrum: np.ndarray, crossing: Crossing, kind: str) -> str:
    """The type of ``crossing`` from the spectrum at its located root."""
    return crossing_type(ordered(spectrum, kind)[crossing.level], kind)
