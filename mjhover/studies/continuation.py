"""Continuation of the hover orbit in one spec value, with its stability along the branch.

docs/checks.md#5-continuation-and-stability-changes. :func:`continue_orbit` follows the hover
limit cycle as one numeric spec value (a dotted key, e.g.
``body.wing_root_offset_body_lengths``) goes from ``start`` to ``stop``:

* **Predictor-corrector.** The next point's orbit unknowns
(:func:`mjhover.analysis.orbit.orbit_unknowns`)
  are predicted along the secant of the last two points and corrected by the shooting,
  warm-started there with the last point's Jacobian (natural parameter). The step adapts: it
  grows by 1.5 when the corrector needs at most four Newton-Broyden iterations, halves when
  it needs eight or more or fails.
* **Pseudo-arclength where the branch folds.** Where the branch turns steep (the secant's
  parameter component below :data:`FOLD_SLOPE`) or the natural corrector fails, the
  parameter becomes an unknown too: the corrector solves the shooting conditions plus
  tangent . (y - y_predicted) = 0 in y = (unknowns, scaled parameter), so it can go round a
  fold; it returns to the natural mode once the branch runs forward again.
* **At every point** the full study record of :func:`mjhover.studies.point.record_of`: Floquet
  multipliers and exponents (and the lateral ones with ``body="free"``), Sun's averaged model
  and the along-orbit average. Each point is the analysis
  :func:`mjhover.studies.point.analyse_point` makes at the same value, up to the shooting tolerance.
* **Stability changes** between consecutive points (:mod:`mjhover.numerics.events`): a complex pair
of
  Floquet multipliers through |mu| = 1 (``neimark_sacker``), a real one through +1 (``fold``)
  or -1 (``flip``); for the averaged model a complex pair through Re = 0 (``hopf``) or a real
  eigenvalue through 0 (``real``). Each is located by Brent's method to :data:`EVENT_XTOL` in
  the parameter (in the arclength along a segment that folds).
* **The end.** The branch ends at ``stop``, or where the trim or the orbit fails for good,
  with the reason and the last good point.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from mjhover.analysis.orbit import (
    MAX_STEP,
    ORBIT_TOLERANCE,
    OrbitGuess,
    OrbitResult,
    orbit_unknowns,
    shooting_residuals,
)
from mjhover.analysis.stability import analyse
from mjhover.core.errors import ConvergenceError, DivergenceError, SpecError
from mjhover.insect.kinematics import spec_kinematics
from mjhover.numerics import events
from mjhover.numerics.shooting import newton_broyden
from mjhover.physics.simulator import Simulator
from mjhover.spec import InsectSpec, check_numeric_key
from mjhover.studies.point import BODIES, STUDY_OPTIONS, STUDY_OPTIONS_FREE, record_of

#: Where the secant's scaled-parameter component falls below this, the branch counts as
#: folding and the corrector switches to pseudo-arclength.
FOLD_SLOPE = 0.2
#: Events are located to this, in the parameter's units.
EVENT_XTOL = 1e-7
#: Specs a branch keeps validated (by parameter value): the range's ends and the simulators'
KEPT_SPECS = 8
#: The spectra that events watch: (theory, family, key in the record, kind)
WATCHED = (("floquet", "longitudinal", "floquet", "multipliers"),
           ("floquet", "lateral", "lateral", "multipliers"),
           ("averaged", "longitudinal", "averaged", "eigenvalues"))
NATURAL, ARCLENGTH = "natural", "arclength"


@dataclass
class BranchPoint:
    """One point of the branch: the parameter, the orbit unknowns, the analysis."""

    value: float
    unknowns: np.ndarray
    jacobian: np.ndarray | None   # the shooting's last Jacobian, for the next point
    nit: int                      # the shooting's Newton iterations
    record: dict
    mode: str


@dataclass
class ContinuationResult:
    """The branch, in scipy's result shape: ``success`` (it reached ``stop``), ``message``
    (why it ended), ``records`` (the study records in branch order, each with ``index`` and
    ``mode``), ``events`` (located stability changes), ``last_good`` (the last record),
    ``nfev`` (analyses run, event location included), ``interrupted`` (by Ctrl-C: the
    points so far are kept)."""

    key: str
    start: float
    stop: float
    body: str
    success: bool
    message: str
    records: list[dict] = field(default_factory=list)
    events: list[dict] = field(default_factory=list)
    nfev: int = 0
    interrupted: bool = False   # Ctrl-C: the points so far are kept

    @property
    def last_good(self) -> dict | None:
        return self.records[-1] if self.records else None

    def to_dict(self) -> dict:
        return {"key": self.key, "start": self.start, "stop": self.stop, "body": self.body,
                "success": self.success, "message": self.message,
                "points": len(self.records), "nfev": self.nfev, "events": self.events,
                "last_good": self.last_good}


def _spectrum(record: dict, key: str, kind: str) -> np.ndarray | None:
    entry = record.get(key)
    if entry is None:
        return None
    if kind == "multipliers":
        return np.asarray(entry["multipliers"], dtype=complex)
    return np.asarray(entry["eigenvalues"], dtype=complex)


class _Branch:
    """The insect at any parameter value: simulators (a few kept), analyses, correctors."""

    def __init__(self, spec: InsectSpec, key: str, start: float, stop: float, body: str):
        self.spec, self.key, self.start, self.stop, self.body = spec, key, start, stop, body
        self.span = stop - start
        self.options = STUDY_OPTIONS if body == "planar" else STUDY_OPTIONS_FREE
        self._sims: OrderedDict[float, Simulator] = OrderedDict()
        self._specs: OrderedDict[float, InsectSpec] = OrderedDict()
        self.nfev = 0

    def spec_at(self, value: float) -> InsectSpec:
        """The spec at ``value``, validated once however often the branch asks (the
        corrector, the point's analysis and the simulators share it, and so share its
        resolved insect, :func:`mjhover.insect.resolved.resolve`)."""
        value = float(value)
        if value not in self._specs:
            self._specs[value] = self.spec.with_values({self.key: value})
            while len(self._specs) > KEPT_SPECS:
                self._specs.popitem(last=False)
        self._specs.move_to_end(value)
        return self._specs[value]

    def scaled(self, value: float) -> float:
        return (value - self.start) / self.span

    def value_of(self, scaled: float) -> float:
        return self.start + scaled * self.span

    def sim(self, value: float) -> Simulator:
        if value not in self._sims:
            self._sims[value] = Simulator(self.spec_at(value), "planar")
            while len(self._sims) > 6:
                self._sims.popitem(last=False)[1].close()
        self._sims.move_to_end(value)
        return self._sims[value]

    def close(self) -> None:
        for sim in self._sims.values():
            sim.close()
        self._sims.clear()

    def point(self, value: float, unknowns: np.ndarray | None, mode: str,
              jacobian: np.ndarray | None = None) -> BranchPoint:
        """The analysis at ``value``, the shooting started from ``unknowns`` (with a
        neighbour's ``jacobian``)."""
        self.nfev += 1
        guess = None if unknowns is None else OrbitGuess(unknowns, jacobian)
        report = analyse(self.spec_at(value), self.options, guess=guess)
        orbit = report.orbit
        point = BranchPoint(float(value), orbit_unknowns(orbit), orbit.jacobian, orbit.nit,
                            record_of(report, {self.key: float(value)}), mode)
        orbit.sim.close()   # its slot in the compiled backend's table: a branch is long
        return point

    def residual(self, value: float, unknowns: np.ndarray) -> np.ndarray:
        sim = self.sim(value)
        return shooting_residuals(sim, [unknowns], spec_kinematics(sim.spec))[0]

    def arclength(self, y_pred: np.ndarray, tangent: np.ndarray
                  ) -> tuple[float, np.ndarray, int]:
        """Solve the shooting conditions and tangent . (y - y_pred) = 0 for y = (unknowns,
        scaled parameter), from y_pred; (parameter, unknowns, Newton iterations), or
        ConvergenceError."""
        n = y_pred.size - 1

        def G(y: np.ndarray) -> np.ndarray:
            return np.append(self.residual(self.value_of(y[n]), y[:n]), tangent @ (y - y_pred))

        def jacobian(y: np.ndarray, step: float = 1e-6) -> np.ndarray:
            value = self.value_of(y[n])
            sim = self.sim(value)
            base = spec_kinematics(sim.spec)
            steps = step * np.eye(n)
            res = shooting_residuals(sim, [*(y[:n] + steps), *(y[:n] - steps)], base)
            dz = np.array([(res[j] - res[j + n]) / (2 * step) for j in range(n)]).T
            dl = (self.residual(self.value_of(y[n] + step), y[:n])
                  - self.residual(self.value_of(y[n] - step), y[:n])) / (2 * step)
            return np.vstack([np.column_stack([dz, dl]), tangent])

        sol = newton_broyden(G, y_pred, jacobian, ORBIT_TOLERANCE, 20,
                             np.append(MAX_STEP, 0.05))
        if not sol.success:
            raise ConvergenceError(f"pseudo-arclength corrector: {sol.message}",
                                   float(sol.history[-1]))
        return self.value_of(sol.x[n]), sol.x[:n], sol.nit

    def y(self, p: BranchPoint) -> np.ndarray:
        return np.append(p.unknowns, self.scaled(p.value))


def _secant(points: list[BranchPoint], value: float) -> np.ndarray:
    last = points[-1]
    if len(points) < 2 or points[-2].value == last.value:
        return last.unknowns
    prev = points[-2]
    return last.unknowns + (last.unknowns - prev.unknowns) * (
        (value - last.value) / (last.value - prev.value))


def _check_inputs(branch: _Branch, key: str, start: float, stop: float,
                  step: float | None, body: str) -> float:
    if body not in BODIES:
        raise SpecError(f"body: {body!r} is not one of {', '.join(BODIES)}")
    check_numeric_key(key, (float,))   # continuation follows a real-valued field
    for which, value in (("start", start), ("stop", stop)):
        if not np.isfinite(value):
            raise SpecError(f"{key}: the {which} {value!r} must be finite")
        branch.spec_at(value)   # the key and its range: SpecError (kept for the branch)
    if start == stop:
        raise SpecError(f"{key}: start and stop are equal ({start:g}); allowed distinct")
    span = abs(stop - start)
    if step is None:
        return span / 50
    if not (np.isfinite(step) and 0 < step <= span):
        raise SpecError(f"--step: {step!r} is outside the allowed range (0, {span:g}]")
    return float(step)


def continue_orbit(spec: InsectSpec, key: str, start: float, stop: float,
                   step: float | None = None, body: str = "planar", *, max_points: int = 300,
                   locate: bool = True, follow_folds: bool = False,
                   progress: bool | None = False) -> ContinuationResult:
    """Follow the hover orbit of ``spec`` as ``key`` goes from ``start`` to ``stop``.

    ``step`` is the first step in the parameter (default 1/50 of the range; the step then
    adapts between 1/64 of it and 8 times it); ``body`` ``"free"`` adds the lateral
    exponents. ``locate`` finds each stability change to :data:`EVENT_XTOL`. Where the
    branch folds back (a turning point: no hover orbit beyond it), it ends there, unless
    ``follow_folds``, which follows it back onto the other orbit until it leaves the range. A
    bad key or range raises :class:`~mjhover.core.errors.SpecError`; a failed orbit or trim ends
    the branch.
    """
    branch = _Branch(spec, key, float(start), float(stop), body)
    h0 = _check_inputs(branch, key, start, stop, step, body)
    direction = 1.0 if stop > start else -1.0
    result = ContinuationResult(key, float(start), float(stop), body, False, "")
    points: list[BranchPoint] = []
    try:
        with tqdm(total=1.0, desc=f"{spec.name} {key}", unit="range", leave=False,
                  bar_format="{l_bar}{bar}| {n:.2f}/1 of the range [{elapsed}<{remaining}]",
                  disable=None if progress is None else not progress) as bar:
            _follow(branch, points, result, h0, direction, max_points, locate, follow_folds,
                    bar)
    except KeyboardInterrupt:
        result.interrupted = True
        result.message = (f"interrupted after {len(points)} points"
                          + (f", at {key} = {points[-1].value:g}" if points else ""))
    finally:
        branch.close()
    result.records = [dict(p.record, index=i, mode=p.mode) for i, p in enumerate(points)]
    result.nfev = branch.nfev
    return result


def _failure(exc: Exception) -> tuple[bool, str]:
    """(whether the orbit failed rather than the trim, the message)."""
    return isinstance(getattr(exc, "result", None), OrbitResult), str(exc)


def _follow(branch: _Branch, points: list[BranchPoint], result: ContinuationResult,
            h0: float, direction: float, max_points: int, locate: bool, follow_folds: bool,
            bar: tqdm) -> None:
    try:
        points.append(branch.point(branch.start, None, NATURAL))
    except (ConvergenceError, DivergenceError) as exc:
        result.message = f"no hover orbit at the start, {branch.key} = {branch.start:g}: {exc}"
        return
    h = direction * h0
    h_min, h_max = h0 / 64, 8 * h0
    mode, arc = NATURAL, 0.0
    arc_min, arc_max = (h_min / abs(branch.span), h_max / abs(branch.span))
    while len(points) < max_points:
        last = points[-1]
        if mode == NATURAL:
            target = last.value + h
            if (target - branch.stop) * direction >= 0:
                target = branch.stop
            try:
                new = branch.point(target, _secant(points, target), NATURAL, last.jacobian)
            except (ConvergenceError, DivergenceError) as exc:
                orbit_failed, message = _failure(exc)
                if orbit_failed and len(points) >= 2:
                    mode, arc = ARCLENGTH, 0.5 * np.linalg.norm(
                        branch.y(points[-1]) - branch.y(points[-2]))
                    continue
                h /= 2
                if abs(h) < h_min:
                    result.message = (f"the branch ends beyond {branch.key} = {last.value:g}: "
                                      f"{message}")
                    return
                continue
            h = direction * _adapted(abs(h), new.nit, h_min, h_max)
        else:
            tangent = branch.y(last) - branch.y(points[-2])
            tangent /= np.linalg.norm(tangent)
            try:
                value, unknowns, nit = branch.arclength(branch.y(last) + arc * tangent,
                                                        tangent)
                if (value - branch.stop) * direction >= 0:   # past stop: land on it
                    weight = (branch.stop - last.value) / (value - last.value)
                    new = branch.point(branch.stop, last.unknowns + weight * (
                        unknowns - last.unknowns), NATURAL, last.jacobian)
                else:
                    new = branch.point(value, unknowns, ARCLENGTH, last.jacobian)
            except (ConvergenceError, DivergenceError, SpecError) as exc:
                arc /= 2
                if arc < arc_min:
                    result.message = (f"the branch ends near {branch.key} = {last.value:g}: "
                                      f"{exc}")
                    return
                continue
            arc = _adapted(arc, nit, arc_min, arc_max)
            if len(points) >= 2 and (new.value - last.value) * (last.value - points[-2].value) < 0:
                turn = _turning_point(branch, points[-2], last, new)
                result.events.append(turn)
                if not follow_folds:
                    value = turn["params"][branch.key]
                    result.message = (
                        f"the branch folds at {branch.key} = {value:.6g} (a turning point): "
                        "no hover orbit beyond it; it turns back onto another orbit, not "
                        "followed (follow_folds follows it)")
                    return
        _record_events(branch, points[-1], new, result, locate)
        points.append(new)
        bar.update(max(0.0, abs(branch.scaled(new.value)) - bar.n))
        if new.value == branch.stop:
            result.success = True
            result.message = f"reached {branch.key} = {branch.stop:g}"
            return
        lo, hi = sorted((branch.start, branch.stop))
        if not lo <= new.value <= hi:
            result.message = (f"the branch folds back and leaves the range at {branch.key} = "
                              f"{new.value:g}")
            return
        if len(points) >= 2:
            secant = branch.y(new) - branch.y(points[-2])
            slope = secant[-1] / np.linalg.norm(secant)
            if mode == NATURAL and abs(slope) < FOLD_SLOPE:
                mode, arc = ARCLENGTH, float(np.linalg.norm(secant))
            elif mode == ARCLENGTH and slope > 2 * FOLD_SLOPE:   # forward again, steadily
                mode, h = NATURAL, new.value - points[-2].value
    result.message = f"stopped after {max_points} points at {branch.key} = {points[-1].value:g}"


def _adapted(step: float, nit: int, smallest: float, largest: float) -> float:
    """The next step after a corrector that took ``nit`` Newton iterations."""
    if nit <= 4:
        return min(1.5 * step, largest)
    if nit >= 8:
        return max(step / 2, smallest)
    return step


def _turning_point(branch: _Branch, a: BranchPoint, b: BranchPoint, c: BranchPoint) -> dict:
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


def _record_events(branch: _Branch, a: BranchPoint, b: BranchPoint,
                   result: ContinuationResult, locate: bool) -> None:
    """Find and locate the stability changes between consecutive points a and b."""
    monotone = a.value != b.value and b.mode == NATURAL
    for theory, family, key, kind in WATCHED:
        spec_a, spec_b = _spectrum(a.record, key, kind), _spectrum(b.record, key, kind)
        if spec_a is None or spec_b is None:
            continue
        for crossing in events.find_crossings(spec_a, spec_b, kind):
            entry = {"type": crossing.type, "theory": theory, "family": family,
                     "between": [a.value, b.value]}
            value, spectrum, located = b.value, spec_b, False
            if locate:
                try:
                    value, spectrum = _locate(branch, a, b, crossing, key, kind, monotone)
                    entry["type"] = events.type_at(spectrum, crossing, kind)
                    located = True
                except (ConvergenceError, DivergenceError, SpecError, ValueError) as exc:
                    entry["message"] = f"not located: {exc}"   # the bracket still holds
            entry["located"] = located
            entry["params"] = {branch.key: float(value)}
            entry["multipliers" if kind == "multipliers" else "eigenvalues"] = spectrum
            result.events.append(entry)


def _locate(branch: _Branch, a: BranchPoint, b: BranchPoint, crossing: events.Crossing,
            key: str, kind: str, monotone: bool) -> tuple[float, np.ndarray]:
    """Locate a crossing between a and b: in the parameter where the segment is monotone,
    else in the fraction s of the chord from a to b (pseudo-arclength at each s)."""
    if monotone:
        def at_value(value: float) -> np.ndarray:
            weight = (value - a.value) / (b.value - a.value)
            guess = (1 - weight) * a.unknowns + weight * b.unknowns
            return _spectrum(branch.point(value, guess, NATURAL, a.jacobian).record, key,
                             kind)

        return events.locate(at_value, a.value, b.value, crossing, kind, EVENT_XTOL)
    y_a, y_b = branch.y(a), branch.y(b)
    chord = (y_b - y_a) / np.linalg.norm(y_b - y_a)
    found: dict[float, float] = {}

    def at_fraction(s: float) -> np.ndarray:
        value, unknowns, _ = branch.arclength(y_a + s * (y_b - y_a), chord)
        found[s] = value
        return _spectrum(branch.point(value, unknowns, ARCLENGTH).record, key, kind)

    s, spectrum = events.locate(at_fraction, 0.0, 1.0, crossing, kind,
                                EVENT_XTOL / max(abs(branch.span), 1e-300))
    return found.get(s, a.value + s * (b.value - a.value)), spectrum
