"""Generic Floquet analysis of a period map (knows nothing about insects).

A *period map* is a function P taking a state x (shape (n,)) to the state one period later.
Around a periodic point x0 (P(x0) = x0) the monodromy matrix is M = dP/dx(x0); its eigenvalues
mu_j are the Floquet multipliers and rho_j = ln(mu_j) / period the characteristic exponents
(with ``period=1`` they are per period, e.g. per wingbeat).

Finite differences: column j of M is (P(x0 + h_j e_j) - P(x0 - h_j e_j)) / (2 h_j), with the
absolute step h_j = eps * scale_j. ``scale`` sets each state's natural size (never a relative
step: hover states are zero), so with states already non-dimensional the default scale of 1
is right. The columns are independent and may be computed in one batch: pass
``batch_map``, a function from a (k, n) array of states to the (k, n) array of their images.
Frames: whatever frame the states are expressed in; M maps perturbations in that frame.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mjhover.core.errors import ParameterError
from mjhover.numerics.differences import central_jacobian, central_steps

StateMap = Callable[[np.ndarray], np.ndarray]   # a period map: state (n,) -> state (n,)


def monodromy_matrix(period_map: StateMap | None, x0: np.ndarray, eps: float = 1e-6,
              scale: np.ndarray | None = None,
              batch_map: Callable[[np.ndarray], np.ndarray] | None = None) -> np.ndarray:
    """Central finite-difference monodromy matrix of ``period_map`` at ``x0`` (steps
    ``eps * scale``; ``batch_map`` maps all probes at once)."""
    steps = central_steps(x0, eps, scale)
    if batch_map is None and period_map is None:
        raise ParameterError("period_map, batch_map: give one of them, got neither")
    if batch_map is None:
        def batch_map(probes: np.ndarray) -> np.ndarray:
            return np.array([period_map(p) for p in probes])
    return central_jacobian(batch_map, x0, steps)


def sort_order(values: np.ndarray) -> np.ndarray:
    """Indices sorting by real part descending, the positive imaginary part first in a pair."""
    return np.lexsort((-np.imag(values), -np.round(np.real(values), 12)))


def display_order(values: np.ndarray) -> np.ndarray:
    """Complex pairs first (positive imaginary part), then real values ascending (fast first),
    the order of Wu & Sun's Table 1."""
    v = np.asarray(values, dtype=complex)
    pairs = sorted([x for x in v if x.imag > 1e-12], key=lambda x: -x.real)
    real = sorted([x for x in v if abs(x.imag) <= 1e-12], key=lambda x: x.real)
    return np.array([p for x in pairs for p in (x, np.conj(x))] + real)


def display_names(count: int) -> list[str]:
    """The names of ``count`` exponents in :func:`display_order`: ``rho_1``, ``rho_2``, ...
    (the names the tables, the study records and the stability diagnostics use)."""
    return [f"rho_{j}" for j in range(1, count + 1)]


@dataclass(frozen=True)
class FloquetResult:
    """Multipliers, exponents (per ``period``) and eigenvectors, sorted by :func:`sort_order`."""

    multipliers: np.ndarray
    exponents: np.ndarray
    vectors: np.ndarray   # columns


def exponents(M: np.ndarray, period: float = 1.0) -> FloquetResult:
    """Floquet multipliers and characteristic exponents rho = ln(mu) / period of ``M``.

    The principal branch of the logarithm is used, so |Im rho| * period <= pi: a mode turning
    more than half a revolution per period is aliased (not the case for body modes of a
    hovering insect, which take several wingbeats per oscillation).
    """
    mu, vec = np.linalg.eig(np.asarray(M, dtype=float))
    rho = np.log(mu.astype(complex)) / period
    order = sort_order(rho)
    return FloquetResult(multipliers=mu[order], exponents=rho[order], vectors=vec[:, order])


def split_modes(result: FloquetResult, rows: list[int], count: int
                ) -> tuple[FloquetResult, FloquetResult]:
    """The ``count`` modes whose eigenvectors lie most in the coordinates ``rows`` (largest
    share of the vector's squared norm there), apart from the others; each part keeps
    ``result``'s order. A conjugate pair is never split: where the cut falls between its
    two halves (equal shares), the pair stays in the first part, which then holds one mode
    more than ``len - count`` (a mode that mixes both kinds of coordinates into an
    oscillation is reported with the first kind's). ``count = 0`` leaves every mode in the
    first part."""
    vectors = np.asarray(result.vectors)
    total = np.sum(np.abs(vectors) ** 2, axis=0)
    share = np.sum(np.abs(vectors[rows]) ** 2, axis=0) / np.where(total > 0, total, 1.0)
    picked = np.zeros(vectors.shape[1], dtype=bool)
    picked[np.argsort(-share, kind="stable")[:count]] = True
    rho = np.asarray(result.exponents, dtype=complex)
    for j in np.flatnonzero(picked & (np.abs(rho.imag) > 1e-12)):
        partner = int(np.argmin(np.abs(rho - np.conj(rho[j]))))
        if partner != j and not picked[partner]:
            picked[j] = False   # its conjugate was left out: the pair stays together

    def part(mask: np.ndarray) -> FloquetResult:
        return FloquetResult(multipliers=result.multipliers[mask],
                             exponents=result.exponents[mask], vectors=vectors[:, mask])

    return part(~picked), part(picked)


def mode_labels(rho: np.ndarray) -> list[str]:
    """Names of the modes in the usual flight-dynamics terms, for exponents sorted as above.

    Complex pairs are oscillatory (unstable when Re > 0), real exponents subsidences (the most
    negative is the fast one) or divergences.
    """
    labels = [""] * len(rho)
    real_negative = [i for i, r in enumerate(rho) if abs(r.imag) < 1e-12 and r.real < 0]
    for i, r in enumerate(rho):
        if abs(r.imag) >= 1e-12:
            labels[i] = ("unstable" if r.real > 0 else "stable") + " oscillatory"
        elif r.real >= 0:
            labels[i] = "divergence"
    if real_negative:
        fastest = min(real_negative, key=lambda i: rho[i].real)
        for i in real_negative:
            labels[i] = "subsidence"
        if len(real_negative) > 1:
            slowest = max(real_negative, key=lambda i: rho[i].real)
            labels[fastest] = "fast subsidence"
            labels[slowest] = "slow subsidence"
    return labels


def mode_shape(vector: np.ndarray, names: tuple[str, ...]) -> dict[str, dict[str, float]]:
    """Relative magnitude (largest = 1) and phase (deg, relative to the largest) per state."""
    v = np.asarray(vector, dtype=complex)
    ref = v[np.argmax(np.abs(v))]
    rel = v / ref
    return {n: {"magnitude": float(abs(c)), "phase_deg": float(np.degrees(np.angle(c)))}
            for n, c in zip(names, rel, strict=True)}
