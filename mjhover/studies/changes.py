"""Stability changes and turning points along a continuation's branch.

Between consecutive points, :func:`record_events` finds where a watched spectrum
(:data:`WATCHED`) crosses its stability boundary (:mod:`mjhover.numerics.events`): a complex
pair of Floquet multipliers through |mu| = 1 (``neimark_sacker``), a real one through +1
(``fold``) or -1 (``flip``); for the averaged model a complex pair through Re = 0 (``hopf``)
or a real eigenvalue through 0 (``real``). Each is located by Brent's method to
:data:`EVENT_XTOL` in the parameter (in the fraction of the chord, pseudo-arclength at each,
along a segment that folds). :func:`turning_point` estimates where the branch folds.
"""

from __future__ import annotations

import numpy as np

from mjhover.core.errors import ConvergenceError, DivergenceError, SpecError
from mjhover.numerics import events
from mjhover.studies.branch import ARCLENGTH, NATURAL, Branch, BranchPoint

#: Events are located to this, in the parameter's units.
EVENT_XTOL = 1e-7
#: A floor under the range's span when EVENT_XTOL becomes a fraction of it (parameter units;
#: the span is never 0, start and stop being distinct).
SMALLEST_SPAN = 1e-300
#: The spectra that events watch: (theory, family, key in the record, kind)
WATCHED = (("floquet", "longitudinal", "floquet", "multipliers"),
           ("floquet", "lateral", "lateral", "multipliers"),
           ("averaged", "longitudinal", "averaged", "eigenvalues"))


def spectrum(record: dict, key: str, kind: str) -> np.ndarray | None:
    """The multipliers or eigenvalues of one theory in a record (None where it has none)."""
    entry = record.get(key)
    if entry is None:
        return None
    if kind == "multipliers":
        return np.asarray(entry["multipliers"], dtype=complex)
    return np.asarray(entry["eigenvalues"], dtype=complex)


def turned(points: list[BranchPoint], new: BranchPoint) -> bool:
    """Whether the parameter turned back at the last point, from it to ``new``."""
    if len(points) < 2:
        return False
    last, prev = points[-1], points[-2]
    return (new.value - last.value) * (last.value - prev.value) < 0


def turning_point(branch: Branch, a: BranchPoint, b: BranchPoint, c: BranchPoint) -> dict:
    """The branch's turning point near b (the parameter's extremum of the parabola through
    three points, in the arclength along them)."""
    ys = [branch.y(p) for p in (a, b, c)]
    s = np.array([0.0, np.linalg.norm(ys[1] - ys[0]),
                  np.linalg.norm(ys[1] - ys[0]) + np.linalg.norm(ys[2] - ys[1])])
    c2, c1, c0 = np.polyfit(s, [a.value, b.value, c.value], 2)
    value = c0 - c1 * c1 / (4 * c2) if c2 != 0 else b.value
    values = (a.value, b.value, c.value, float(value))
    return {"type": "turning_point", "theory": "orbit", "family": "longitudinal",
            "between": [min(values), max(values)], "located": False,
            "params": {branch.key: float(value)},
            "note": "the hover branch folds: the parameter's extremum along it, from a "
                    "parabola through three points"}


def record_events(branch: Branch, a: BranchPoint, b: BranchPoint, found: list[dict],
                  locate: bool) -> None:
    """Find (and, with ``locate``, locate) the stability changes between consecutive points
    a and b, appended to ``found``."""
    monotone = a.value != b.value and b.mode == NATURAL
    for theory, family, key, kind in WATCHED:
        spec_a, spec_b = spectrum(a.record, key, kind), spectrum(b.record, key, kind)
        if spec_a is None or spec_b is None:
            continue
        for crossing in events.find_crossings(spec_a, spec_b, kind):
            entry = {"type": crossing.type, "theory": theory, "family": family,
                     "between": [a.value, b.value]}
            value, at, located = b.value, spec_b, False
            if locate:
                try:
                    value, at = _locate(branch, a, b, crossing, key, kind, monotone)
                    entry["type"] = events.type_at(at, crossing, kind)
                    located = True
                except (ConvergenceError, DivergenceError, SpecError, ValueError) as exc:
                    entry["message"] = f"not located: {exc}"   # the bracket still holds
            entry["located"] = located
            entry["params"] = {branch.key: float(value)}
            entry["multipliers" if kind == "multipliers" else "eigenvalues"] = at
            found.append(entry)


def _locate(branch: Branch, a: BranchPoint, b: BranchPoint, crossing: events.Crossing,
            key: str, kind: str, monotone: bool) -> tuple[float, np.ndarray]:
    """Locate a crossing between a and b: in the parameter where the segment is monotone,
    else in the fraction s of the chord from a to b (pseudo-arclength at each s)."""
    if monotone:
        def at_value(value: float) -> np.ndarray:
            weight = (value - a.value) / (b.value - a.value)
            guess = (1 - weight) * a.unknowns + weight * b.unknowns
            return spectrum(branch.point(value, guess, NATURAL, a.jacobian).record, key, kind)

        return events.locate(at_value, a.value, b.value, crossing, kind, EVENT_XTOL)
    y_a, y_b = branch.y(a), branch.y(b)
    chord = (y_b - y_a) / np.linalg.norm(y_b - y_a)
    found: dict[float, float] = {}

    def at_fraction(s: float) -> np.ndarray:
        value, unknowns, _ = branch.arclength(y_a + s * (y_b - y_a), chord)
        found[s] = value
        return spectrum(branch.point(value, unknowns, ARCLENGTH).record, key, kind)

    s, at = events.locate(at_fraction, 0.0, 1.0, crossing, kind,
                          EVENT_XTOL / max(abs(branch.span), SMALLEST_SPAN))
    return found.get(s, a.value + s * (b.value - a.value)), at


__all__ = ["EVENT_XTOL", "WATCHED", "record_events", "spectrum", "turned", "turning_point"]
