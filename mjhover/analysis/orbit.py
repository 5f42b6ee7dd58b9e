"""The hover limit cycle of the free body, by shooting.

See docs/equations.md#42-free-flight-orbit and docs/checks.md#21-periodic-orbit.

Unknowns: the reduced body state at phase 0 (velocities and attitude; position dropped), the
trim variables (alpha_d, alpha_u, phi_bar) and, with air-load states (``aero.inflow``,
``aero.circulation``), their symmetric ones at phase 0. Conditions: periodicity of the
reduced state (and of those air-load states),
zero mean horizontal and vertical velocity over the cycle, and mean pitch equal to the
reference body angle. Solved by :func:`mjhover.numerics.shooting.newton_broyden` with a central
finite-difference Jacobian, each Jacobian's columns flown as one batch of period runs.

States are handled non-dimensionally in Sun's units (velocities / U, rates * T, angles in
rad, positions / (U T)), so one tolerance and one finite-difference step fit every component.
The symmetric (longitudinal) orbit has zero lateral state in 6 DoF as well; the 6-DoF shooting
keeps the lateral state (and the Wagner lag's antisymmetric states) at zero and checks it
stays there.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from mjhover.analysis.periods import PeriodRun, run_period, run_periods
from mjhover.analysis.trim import TrimResult, body_fixed_trim
from mjhover.core.errors import ConvergenceError, ParameterError, require_int, require_positive
from mjhover.insect.bodystate import (
    LATERAL,
    LONGITUDINAL,
    REDUCED,
    nondimensional,
    state_scales,
)
from mjhover.insect.kinematics import WingKinematics
from mjhover.insect.model import BodyJoints
from mjhover.numerics.differences import central_jacobian, central_steps
from mjhover.numerics.shooting import newton_broyden
from mjhover.physics import native
from mjhover.physics.simulator import Simulator
from mjhover.spec import InsectSpec

ORBIT_TOLERANCE = 1e-11
MAX_STEP = np.array([0.2, 0.2, 0.2, 0.2, 0.15, 0.15, 0.15])   # Newton step bound per unknown
AERO_MAX_STEP = 0.2   # Newton step bound of an air-load state's unknown (non-dimensional)
TRIM_NAMES = ("alpha_down", "alpha_up", "mean_stroke")
HOVER_CACHE_SIZE = 32


@dataclass(frozen=True)
class OrbitGuess:
    """Where to start the shooting: the unknowns (:func:`orbit_unknowns`' layout: a nearby
    orbit's, or a continuation's prediction) and optionally an approximate Jacobian of the
    shooting conditions there (a nearby orbit's ``jacobian``), which spares computing one."""

    unknowns: np.ndarray
    jacobian: np.ndarray | None = None


@dataclass
class OrbitResult:
    """The outcome of :func:`find_orbit`, in scipy's result shape.

    ``success``, ``status`` and ``message`` as :func:`mjhover.numerics.shooting.newton_broyden` sets
    them; ``residual`` is the final max |F| (non-dimensional), ``nit`` the Newton iterations,
    ``history`` max |F| after each accepted step. ``state`` is the reduced body state at
    phase 0 (simulation units), ``period_run`` one recorded period of the orbit (only when
    converged).
    """

    sim: Simulator
    kinematics: WingKinematics
    state: dict[str, float]
    success: bool
    status: int
    message: str
    residual: float
    nit: int
    nfev: int
    history: list[float]
    fixed_body_trim: TrimResult
    period_run: PeriodRun | None = field(default=None, repr=False)
    jacobian: np.ndarray | None = field(default=None, repr=False)   # the shooting's last dF/dz

    @property
    def names(self) -> tuple[str, ...]:
        """The state at phase 0's names: the reduced body state and the air-load states."""
        return REDUCED[self.sim.body] + self.sim.aero_states

    def amplitudes(self) -> dict[str, float]:
        """Half peak-to-peak oscillation of each body state over the cycle (sim. units); empty
        for a failed result, which has no recorded period."""
        if self.period_run is None:
            return {}
        s = self.period_run.samples
        return {n: float(0.5 * (s[:, i].max() - s[:, i].min()))
                for i, n in enumerate(self.period_run.names)}

    def to_dict(self) -> dict:
        """The JSON form (the stability report's ``orbit``)."""
        k, f = self.kinematics, self.fixed_body_trim.kinematics
        amp = self.amplitudes()
        U, T = self.sim.insect.reference_velocity, self.sim.period
        chord = self.sim.spec.wing.mean_chord_mm
        amplitudes = {} if not amp else {
            "u_over_U": amp["u"] / U, "w_over_U": amp["w"] / U, "q_times_T": amp["q"] * T,
            "theta_deg": np.degrees(amp["theta"]), "x_mm": amp["x"], "z_mm": amp["z"],
            "x_over_chord": amp["x"] / chord, "z_over_chord": amp["z"] / chord,
        }
        return {
            "converged": self.success,
            "residual": self.residual,
            "iterations": self.nit,
            "residual_history": self.history,
            "body": self.sim.body,
            "state_at_phase_0": {n: self.state[n] / s for n, s in
                                 zip(self.names, state_scales(self.sim.spec, self.names),
                                     strict=True)},
            "amplitudes": amplitudes,
            "trim": {
                "free_flight": {"alpha_down_deg": np.degrees(k.alpha_down),
                                "alpha_up_deg": np.degrees(k.alpha_up),
                                "mean_stroke_angle_deg": np.degrees(k.mean_stroke)},
                "fixed_body": {"alpha_down_deg": np.degrees(f.alpha_down),
                               "alpha_up_deg": np.degrees(f.alpha_up),
                               "mean_stroke_angle_deg": np.degrees(f.mean_stroke)},
            },
        }


#: where the unknowns hold what: the longitudinal state, the trim variables, the air-load states
STATE_SLICE, TRIM_SLICE = slice(0, len(LONGITUDINAL)), slice(len(LONGITUDINAL), 7)
AERO_START = 7


def unknown_count(sim: Simulator) -> int:
    """How many shooting unknowns ``sim``'s orbit has: 7, plus one per symmetric air-load
    state."""
    return AERO_START + len(sim.symmetric_air_states)


def step_bounds(sim: Simulator) -> np.ndarray:
    """The Newton step bound of each shooting unknown."""
    return np.append(MAX_STEP, np.full(len(sim.symmetric_air_states), AERO_MAX_STEP))


def _unknowns_to_start(sim: Simulator, z: np.ndarray, base: WingKinematics
                       ) -> tuple[dict[str, float], WingKinematics]:
    start = dict(zip(LONGITUDINAL, z[STATE_SLICE] * state_scales(sim.spec, LONGITUDINAL),
                     strict=True))
    aero = sim.symmetric_air_states
    if aero:
        start.update(zip(aero, z[AERO_START:] * state_scales(sim.spec, aero), strict=True))
    return start, base.with_changes(**dict(zip(TRIM_NAMES, z[TRIM_SLICE], strict=True)))


def orbit_unknowns(orbit: OrbitResult) -> np.ndarray:
    """The shooting unknowns of an orbit: its non-dimensional longitudinal state at phase 0,
    its trim variables (rad) and its symmetric air-load states at phase 0 (non-dimensional;
    none with quasi-steady air loads), the vector :func:`find_orbit` solves for."""
    k = orbit.kinematics
    spec = orbit.sim.spec
    state = nondimensional(orbit.state, LONGITUDINAL, state_scales(spec, LONGITUDINAL))
    aero = orbit.sim.symmetric_air_states
    return np.concatenate([state, [getattr(k, name) for name in TRIM_NAMES],
                           nondimensional(orbit.state, aero, state_scales(spec, aero))])


def shooting_residuals(sim: Simulator, zs: list[np.ndarray],
                       base: WingKinematics) -> list[np.ndarray]:
    """The shooting residuals of several unknown vectors (:func:`orbit_unknowns`' layout),
    flown as one batch; ``base`` gives the kinematics that the trim variables do not."""
    return _residuals(sim, zs, base, sim.body == "free")


def _residuals(sim: Simulator, zs: list[np.ndarray], base: WingKinematics,
               lateral: bool) -> list[np.ndarray]:
    """Shooting residuals of several unknown vectors, flown as one batch."""
    pairs = [_unknowns_to_start(sim, z, base) for z in zs]
    runs = run_periods(sim, [p[0] for p in pairs], [p[1] for p in pairs])
    return [_residual_of(sim, z, run, lateral) for z, run in zip(zs, runs, strict=True)]


def _residual_of(sim: Simulator, z: np.ndarray, run: PeriodRun, lateral: bool) -> np.ndarray:
    end = nondimensional(run.end, LONGITUDINAL, state_scales(sim.spec, LONGITUDINAL))
    drift = nondimensional(run.end, ("x", "z"), state_scales(sim.spec, ("x", "z")))
    aero = sim.symmetric_air_states
    aero_end = nondimensional(run.end, aero, state_scales(sim.spec, aero))
    res = np.concatenate([end - z[STATE_SLICE], drift, [run.mean_theta],
                          aero_end - z[AERO_START:]])
    if lateral:   # 6 DoF: the symmetric orbit must not leave the sagittal plane
        names = LATERAL + tuple(n for n in sim.aero_states if n not in aero)
        lat = np.array([run.end[n] for n in names]) / state_scales(sim.spec, names)
        if np.max(np.abs(lat)) > 1e-9:
            raise ConvergenceError("the symmetric orbit left the sagittal plane",
                                   float(np.max(np.abs(lat))))
    return res


def _angles(k: WingKinematics) -> str:
    return (f"alpha_d={np.degrees(k.alpha_down):.2f}, alpha_u={np.degrees(k.alpha_up):.2f}, "
            f"phi_bar={np.degrees(k.mean_stroke):.2f} deg")


def failure_cause(result: OrbitResult) -> str:
    """What a failed shooting flew last, beside the fixed-body trim it started from: the
    free body's trim (angles of attack, mean stroke angle) and its velocities at phase 0
    (Sun's units). The held body's trim can look healthy where the free orbit needs far
    larger angles of attack."""
    k, f = result.kinematics, result.fixed_body_trim.kinematics
    scales = state_scales(result.sim.spec, ("u", "w"))
    u, w = (result.state[n] / s for n, s in zip(("u", "w"), scales, strict=True))
    rise = np.degrees(max(k.alpha_down, k.alpha_up) - max(f.alpha_down, f.alpha_up))
    text = (f"the shooting's last iterate flies {_angles(k)}, u={u:+.3f} U, w={w:+.3f} U "
            f"(the fixed-body trim: {_angles(f)})")
    if rise > 0.5:
        text += (f": the free orbit needs {rise:.1f} deg more angle of attack than the held "
                 "body")
    return text


def find_orbit(sim: Simulator, fixed_body: TrimResult | None = None,
               tolerance: float = ORBIT_TOLERANCE, max_iterations: int = 40,
               fd_step: float = 1e-6, guess: OrbitGuess | None = None) -> OrbitResult:
    """Shoot for the hover limit cycle.

    The shooting starts from rest with the fixed-body trim's kinematics, or from ``guess``.
    With air-load states (``aero.inflow``, ``aero.circulation``) the symmetric ones' values
    at phase 0 are unknowns too, and their periodicity conditions.
    Raises :class:`~mjhover.core.errors.ConvergenceError` if there is none; the failed
    :class:`OrbitResult` rides on the error as ``result``.
    """
    tolerance = require_positive("tolerance", tolerance)
    max_iterations = require_int("max_iterations", max_iterations, 0)
    fd_step = require_positive("fd_step", fd_step)
    fixed_body = fixed_body or body_fixed_trim(sim)
    base = fixed_body.kinematics
    lateral = sim.body == "free"
    count = unknown_count(sim)
    if guess is None:   # at rest, the air-load states at hover
        aero = sim.symmetric_air_states
        z0 = np.concatenate([[0.0, 0.0, 0.0, 0.0, base.alpha_down, base.alpha_up,
                              base.mean_stroke],
                             nondimensional(sim.hover_air_state(), aero,
                                            state_scales(sim.spec, aero))])
    else:
        z0 = np.array(guess.unknowns, dtype=float)
        if z0.shape != (count,):
            raise ParameterError(f"guess: expected {count} unknowns, got shape {z0.shape}")
        if not np.all(np.isfinite(z0)):
            raise ParameterError("guess: every unknown must be finite")

    def F(x: np.ndarray) -> np.ndarray:
        return _residuals(sim, [x], base, lateral)[0]

    def jacobian(x: np.ndarray) -> np.ndarray:
        return central_jacobian(lambda probes: _residuals(sim, list(probes), base, lateral),
                                x, central_steps(x, fd_step, name="fd_step"))

    sol = newton_broyden(F, z0, jacobian, tolerance, max_iterations, step_bounds(sim),
                         jacobian0=None if guess is None else guess.jacobian)
    start, kin = _unknowns_to_start(sim, sol.x, base)
    if lateral:
        start.update(dict.fromkeys(LATERAL, 0.0))
    result = OrbitResult(sim=sim, kinematics=kin, state=start, success=sol.success,
                         status=sol.status, message=sol.message, residual=sol.history[-1],
                         nit=sol.nit, nfev=sol.nfev, history=sol.history,
                         fixed_body_trim=fixed_body, jacobian=sol.jac)
    if not sol.success:
        raise ConvergenceError(
            f"{sim.spec.name}: no hover limit cycle found ({sim.body} body) after "
            f"{sol.nit} Newton iterations ({sol.message}); {failure_cause(result)}",
            sol.history[-1], result)
    result.period_run = run_period(sim, start, kin, record=True)
    return result


@dataclass(frozen=True)
class HoverCycle:
    """A hover limit cycle: its kinematics and its body state at phase 0 (simulation units,
    read-only: the cache shares it)."""

    kinematics: WingKinematics
    state: Mapping[str, float]
    residual: float


def hover_cycle(spec: InsectSpec, body: BodyJoints, backend: str = "auto") -> HoverCycle:
    """The free-flight hover orbit of a spec, from a bounded cache (:func:`clear_hover_cache`).

    The cache keeps the last ``HOVER_CACHE_SIZE`` (spec values, body, backend) entries;
    ``"auto"`` counts as the backend it resolves to.
    """
    resolved = native.backend_name() if backend == "auto" else backend
    return _hover_cycle(spec, body, resolved)


@functools.lru_cache(maxsize=HOVER_CACHE_SIZE)
def _hover_cycle(spec: InsectSpec, body: BodyJoints, backend: str) -> HoverCycle:
    orbit = find_orbit(Simulator(spec, body, backend=backend))
    return HoverCycle(kinematics=orbit.kinematics, state=MappingProxyType(dict(orbit.state)),
                      residual=orbit.residual)


def clear_hover_cache() -> None:
    """Forget every cached hover cycle."""
    _hover_cycle.cache_clear()
