"""The hover branch as a continuation problem: its points, the predictor and the correctors.

:class:`Branch` is the insect at any value of one spec key: the analysis at a value
(:meth:`Branch.point`, the natural-parameter corrector: the shooting warm-started from a
predicted orbit), the shooting residual, and the pseudo-arclength corrector
(:meth:`Branch.arclength`), which solves the shooting conditions plus
tangent . (y - y_predicted) = 0 in y = (orbit unknowns, scaled parameter). The parameter is
scaled to 0 at ``start`` and 1 at ``stop``. :func:`secant` is the predictor of the natural
mode: the orbit unknowns extrapolated along the last two points.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from mjhover.analysis.orbit import (
    ORBIT_TOLERANCE,
    OrbitGuess,
    orbit_unknowns,
    shooting_residuals,
    step_bounds,
)
from mjhover.analysis.stability import analyse
from mjhover.core.errors import ConvergenceError
from mjhover.insect.kinematics import spec_kinematics
from mjhover.numerics.differences import central_jacobian, central_quotient, central_steps
from mjhover.numerics.shooting import newton_broyden
from mjhover.physics.simulator import Simulator
from mjhover.spec import InsectSpec
from mjhover.studies.point import STUDY_OPTIONS, STUDY_OPTIONS_FREE, record_of

#: the corrector that made a point: the shooting at a given parameter value, or the
#: pseudo-arclength corrector with the parameter among the unknowns
NATURAL, ARCLENGTH = "natural", "arclength"
#: simulators kept, one per parameter value, for the pseudo-arclength corrector's residuals
SIMULATORS_KEPT = 6
#: specs kept validated, one per parameter value: the range's ends and the simulators' values
SPECS_KEPT = SIMULATORS_KEPT + 2
#: Newton-Broyden iterations of the pseudo-arclength corrector
ARCLENGTH_MAX_ITERATIONS = 20
#: largest Newton step of the pseudo-arclength corrector in the scaled parameter (fractions
#: of the range), beside the shooting's own MAX_STEP in the orbit unknowns
ARCLENGTH_MAX_PARAMETER_STEP = 0.05
#: central-difference step of the pseudo-arclength corrector's Jacobian, in the orbit
#: unknowns (non-dimensional) and in the scaled parameter (fractions of the range)
ARCLENGTH_FD_STEP = 1e-6


@dataclass
class BranchPoint:
    """One point of the branch: the parameter, the orbit unknowns, the analysis."""

    value: float
    unknowns: np.ndarray
    jacobian: np.ndarray | None   # the shooting's last Jacobian, for the next point
    nit: int                      # the shooting's Newton iterations
    record: dict
    mode: str


class Branch:
    """The insect at any parameter value: simulators (a few kept), analyses, correctors."""

    def __init__(self, spec: InsectSpec, key: str, start: float, stop: float, body: str):
        self.spec, self.key, self.start, self.stop, self.body = spec, key, start, stop, body
        self.span = stop - start
        self.options = STUDY_OPTIONS if body == "planar" else STUDY_OPTIONS_FREE
        self._sims: OrderedDict[float, Simulator] = OrderedDict()
        self._specs: OrderedDict[float, InsectSpec] = OrderedDict()
        self.nfev = 0

    def spec_at(self, value: float) -> InsectSpec:
        """The spec at ``value``, validated once however often the branch asks (the range
        check, the corrector, the point's analysis and the simulators share it, and so its
        resolved insect, :func:`mjhover.insect.resolved.resolve`)."""
        value = float(value)
        if value not in self._specs:
            self._specs[value] = self.spec.with_values({self.key: value})
            while len(self._specs) > SPECS_KEPT:
                self._specs.popitem(last=False)
        self._specs.move_to_end(value)
        return self._specs[value]

    def scaled(self, value: float) -> float:
        return (value - self.start) / self.span

    def value_of(self, scaled: float) -> float:
        return self.start + scaled * self.span

    def y(self, p: BranchPoint) -> np.ndarray:
        """The point in the pseudo-arclength corrector's unknowns."""
        return np.append(p.unknowns, self.scaled(p.value))

    def sim(self, value: float) -> Simulator:
        if value not in self._sims:
            self._sims[value] = Simulator(self.spec_at(value), "planar")
            while len(self._sims) > SIMULATORS_KEPT:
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
        neighbour's ``jacobian``): the natural-parameter corrector."""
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

        def jacobian(y: np.ndarray, step: float = ARCLENGTH_FD_STEP) -> np.ndarray:
            value = self.value_of(y[n])
            sim = self.sim(value)
            base = spec_kinematics(sim.spec)
            dz = central_jacobian(lambda probes: shooting_residuals(sim, list(probes), base),
                                  y[:n], central_steps(y[:n], step, name="step"))
            dl = central_quotient([self.residual(self.value_of(y[n] + step), y[:n])],
                                  [self.residual(self.value_of(y[n] - step), y[:n])], step)[:, 0]
            return np.vstack([np.column_stack([dz, dl]), tangent])

        bounds = step_bounds(self.sim(self.value_of(y_pred[n])))
        sol = newton_broyden(G, y_pred, jacobian, ORBIT_TOLERANCE, ARCLENGTH_MAX_ITERATIONS,
                             np.append(bounds, ARCLENGTH_MAX_PARAMETER_STEP))
        if not sol.success:
            raise ConvergenceError(f"pseudo-arclength corrector: {sol.message}",
                                   float(sol.history[-1]))
        return self.value_of(sol.x[n]), sol.x[:n], sol.nit

    def unit_tangent(self, a: BranchPoint, b: BranchPoint) -> np.ndarray:
        """The unit secant from a to b in y, the pseudo-arclength corrector's tangent."""
        tangent = self.y(b) - self.y(a)
        tangent /= np.linalg.norm(tangent)
        return tangent


def secant(points: list[BranchPoint], value: float) -> np.ndarray:
    """The natural predictor: the orbit unknowns at ``value`` along the secant of the last two
    points (the last point's with fewer, or two at the same value)."""
    last = points[-1]
    if len(points) < 2 or points[-2].value == last.value:
        return last.unknowns
    prev = points[-2]
    return last.unknowns + (last.unknowns - prev.unknowns) * (
        (value - last.value) / (last.value - prev.value))


__all__ = ["ARCLENGTH", "NATURAL", "Branch", "BranchPoint", "secant"]
