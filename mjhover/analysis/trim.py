"""Hover trim with the body held fixed at the reference attitude.

See docs/equations.md#41-body-fixed-trim.

The body is held at the reference attitude, optionally with a constant velocity (u, w, q) as
in Sun's derivative procedure, while the wings follow the prescribed kinematics. At
``steps_per_wingbeat`` uniform phases (on a refined step grid, ``steps_per_wingbeat`` times
``flip_substeps``: the grid's finest spacing, :attr:`~mjhover.physics.grid.StepGrid.finest_steps`,
everywhere) the wing joints are set to the analytic kinematics
(exact rates), MuJoCo computes positions and velocities, and the aerodynamic wrench is taken
from the same maths the passive callback applies. The cycle mean is the average over those
phases (a trapezoidal rule, spectrally accurate for periodic integrands).

Trim solves for (alpha_d, alpha_u, phi_bar) so that the mean aerodynamic vertical force equals
the weight, and the mean horizontal force and the mean pitch moment about the body's centre
of mass (the wings' weight included; their mean inertial moment vanishes for periodic
motion) are zero. Residuals are non-dimensional: forces over the weight W, the moment over
W times the mean chord.
"""

from __future__ import annotations

from contextlib import ExitStack
from dataclasses import dataclass, field

import mujoco
import numpy as np
from scipy import optimize

from mjhover.analysis.reference import identify
from mjhover.core.cpus import threads
from mjhover.core.errors import (
    ConvergenceError,
    ParameterError,
    SpecError,
    require_in_range,
    require_positive,
)
from mjhover.insect.kinematics import SIDES, WingKinematics, spec_kinematics
from mjhover.physics import native
from mjhover.physics.simulator import Simulator
from mjhover.spec import InsectSpec, field_metadata
from mjhover.spec.fields import range_text

TRIM_TOLERANCE = 1e-10
#: phases of a compiled cycle mean per thread at least (fewer are not worth a thread's start)
PHASES_PER_THREAD = 100


@dataclass(frozen=True)
class CycleMean:
    """Cycle-mean loads on the held body, body axes at the reference attitude (MuJoCo axes:
    x forward, y left, z up). ``aero_*``: aerodynamic force (mN) and moment about the body
    CoM (mN mm); ``wing_weight_moment``: mean moment of the wings' weight about the CoM."""

    aero_force: np.ndarray
    aero_moment: np.ndarray
    wing_weight_moment: np.ndarray
    per_wing_force: dict[str, np.ndarray]

    @property
    def pitch_moment(self) -> float:
        """Nose-up moment (about -y), aero plus wing weight, mN mm."""
        return float(-(self.aero_moment[1] + self.wing_weight_moment[1]))


def cycle_mean(sim: Simulator, kinematics: WingKinematics | dict[str, WingKinematics],
               body_velocity: dict[str, float] | None = None,
               inflow: float = 0.0) -> CycleMean:
    """Cycle-mean wrench on the body held at the reference with constant ``body_velocity``
    (and the inflow state, if the model has one, held at its hover value plus ``inflow``,
    mm/ms). With a Wagner lag (``aero.circulation``) its states take their periodic response
    to the held body's motion (:func:`lag_deficit_means`).

    Works on a scratch MjData: the simulator's own state is left as it was.
    """
    with sim.scratch() as d:
        if isinstance(kinematics, WingKinematics):
            sim.set_kinematics(kinematics, data=d)
        else:
            sim.set_kinematics(kinematics["left"], kinematics["right"], data=d)
        sim.set_body_state(body_velocity or {}, d)
        sim.set_hover_air_state(d, inflow)
        n = sim.grid.finest_steps
        if sim.handler.native:
            out, lag = _compiled_cycle_mean(sim, d, n)
        else:
            out, lag = _numpy_cycle_mean(sim, d, n)
    if lag is not None:
        out = out + lag_deficit_means(sim, lag)
    return CycleMean(aero_force=out[0:3], aero_moment=out[3:6], wing_weight_moment=out[6:9],
                     per_wing_force={"left": out[9:12], "right": out[12:15]})


def lag_deficit_means(sim: Simulator, lag: np.ndarray) -> np.ndarray:
    """The cycle means (the 15 of :func:`cycle_mean`'s layout) that the Wagner lag's deficit
    adds, from each phase's lag terms ``lag`` (n, 2, 8; :func:`mjhover.physics.native.cycle_mean`):
    per wing, the states' periodic response to the change of its reference circulation on
    its section's clock (:meth:`~mjhover.insect.circulation.CirculationLag.periodic_states`),
    their deficit D, and the mean of D times the unit deficit's force and moment."""
    out = np.zeros(15)
    lag_model = sim.handler.circulation
    for i in range(len(SIDES)):
        change, speed = lag[:, i, 0], lag[:, i, 1]
        states = lag_model.periodic_states(change, speed, sim.period)
        deficit = lag_model.deficit(states, change)
        force = (deficit[:, None] * lag[:, i, 2:5]).mean(axis=0)
        out[0:3] += force
        out[3:6] += (deficit[:, None] * lag[:, i, 5:8]).mean(axis=0)
        out[9 + 3 * i:12 + 3 * i] += force
    return out


def _compiled_cycle_mean(sim: Simulator, d: mujoco.MjData, n: int
                         ) -> tuple[np.ndarray, np.ndarray | None]:
    """The compiled cycle mean of the body state and kinematics in ``d`` and, with a lag, the
    phases' lag terms (:func:`mjhover.physics.native.cycle_mean`), its phases shared among
    the cores (scratch datas given ``d``'s state; the sum runs in phase order, so the bits do
    not depend on the threads)."""
    lag = sim.handler.circulation is not None
    helpers = min(threads(), max(1, n // PHASES_PER_THREAD)) - 1
    if not helpers:
        return native.cycle_mean(sim.model, [d], n, lag)
    m = sim.model
    what = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.empty(mujoco.mj_stateSize(m, what))
    mujoco.mj_getState(m, d, state, what)
    with ExitStack() as stack:
        datas = [d, *(stack.enter_context(sim.scratch()) for _ in range(helpers))]
        for other in datas[1:]:
            mujoco.mj_setState(m, other, state, what)
        return native.cycle_mean(m, datas, n, lag)


def _numpy_cycle_mean(sim: Simulator, d: mujoco.MjData, n: int
                      ) -> tuple[np.ndarray, np.ndarray | None]:
    """The numpy reference of the compiled cycle mean (same phases, same sums, the same lag
    terms)."""
    out = np.zeros(15)
    handler = sim.handler
    lag = None if handler.circulation is None else np.zeros((n, 2, 8))
    g = sim.model.opt.gravity
    body = handler.indices.body_id
    for k in range(n):
        t = k * sim.period / n
        d.time = t
        sim.place_wings(t, data=d)
        if lag is None:
            wrenches = sim.aero_wrenches(d)
        else:
            sim.forward_velocities(d)
            wrenches, terms = handler.lag_terms(sim.model, d)
            for i, side in enumerate(SIDES):
                lag[k, i] = [terms[side].change, terms[side].speed, *terms[side].force,
                             *terms[side].moment]
        for i, (side, wr) in enumerate(wrenches.items()):
            out[0:3] += wr.force
            out[3:6] += wr.moment
            out[9 + 3 * i:12 + 3 * i] += wr.force
            wid = handler.indices.wing_id[side]
            arm = d.xipos[wid] - d.xpos[body]
            out[6:9] += np.cross(arm, sim.model.body_mass[wid] * g)
    return out / n, lag


@dataclass(frozen=True)
class TrimResult:
    """Outcome of :func:`trim`, in scipy's result shape (angles in rad).

    ``success`` says whether the residual is finite and below the tolerance with physical
    angles of attack; ``nfev`` counts residual evaluations; ``history`` holds max |residual|
    per evaluation. :meth:`to_dict` gives the JSON form (whose ``"iterations"`` key carries
    ``nfev``, as it always has).
    """

    success: bool
    nfev: int
    kinematics: WingKinematics
    residual: dict[str, float]
    frequency_hz: float
    message: str = ""
    history: list[float] = field(default_factory=list)

    @property
    def max_residual(self) -> float:
        """max |residual|; NaN where any residual is NaN (never a small residual)."""
        return worst_residual(self.residual)

    def to_dict(self) -> dict:
        k = self.kinematics
        return {
            "converged": self.success,
            "iterations": self.nfev,
            "message": self.message,
            "kinematics": {
                "stroke_amplitude_deg": np.degrees(k.stroke_amplitude),
                "mean_stroke_angle_deg": np.degrees(k.mean_stroke),
                "alpha_down_deg": np.degrees(k.alpha_down),
                "alpha_up_deg": np.degrees(k.alpha_up),
                "rotation_fraction": k.rotation_fraction,
                "rotation_timing": k.rotation_timing,
                "frequency_hz": self.frequency_hz,
            },
            "residual": dict(self.residual),
            "residual_history": list(self.history),
        }


def worst_residual(residual: dict[str, float]) -> float:
    """max |residual|, NaN where any is NaN (Python's ``max`` would skip a NaN after a
    number, and a NaN residual would pass for a small one)."""
    return float(np.max(np.abs(np.array(list(residual.values()), dtype=float))))


def trim_residual(sim: Simulator, kinematics: WingKinematics) -> dict[str, float]:
    """Non-dimensional trim residuals of the body-fixed cycle mean (not finite where the
    weight is zero or overflows: :func:`trim` then reports no convergence)."""
    mean = cycle_mean(sim, kinematics)
    weight = np.float64(sim.weight)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return {
            "vertical_force_over_weight": float(mean.aero_force[2] / weight - 1.0),
            "horizontal_force_over_weight": float(mean.aero_force[0] / weight),
            "pitch_moment_over_weight_chord": float(
                mean.pitch_moment / (weight * sim.spec.wing.mean_chord_mm)),
        }


def body_fixed_trim(spec_or_sim: InsectSpec | Simulator, initial: WingKinematics | None = None,
         tolerance: float = TRIM_TOLERANCE, raise_on_failure: bool = True) -> TrimResult:
    """Solve the body-fixed hover trim for alpha_d, alpha_u and phi_bar.

    Raises :class:`ConvergenceError` (with the residual) if the solver fails or the residual
    stays above ``tolerance``, unless ``raise_on_failure`` is False. A spec without weight
    (``simulation.gravity_m_s2 = 0``, which a spec allows for other uses) has no hover trim:
    :class:`~mjhover.core.errors.SpecError`, whatever ``raise_on_failure``.
    """
    tolerance = require_positive("tolerance", tolerance)
    spec = spec_or_sim.spec if isinstance(spec_or_sim, Simulator) else spec_or_sim
    if not spec.simulation.gravity_m_s2 > 0:
        meta = field_metadata("simulation.gravity_m_s2")
        raise SpecError(f"simulation.gravity_m_s2: {spec.simulation.gravity_m_s2:g} m/s^2 "
                        "leaves no weight to balance; a hover trim needs gravity: allowed "
                        f"{range_text({**meta, 'lo_open': True})} m/s^2")
    sim = spec_or_sim if isinstance(spec_or_sim, Simulator) else Simulator(spec_or_sim)
    base = initial or spec_kinematics(sim.spec)
    history: list[float] = []

    def kin(x: np.ndarray) -> WingKinematics:
        return base.with_changes(alpha_down=x[0], alpha_up=x[1], mean_stroke=x[2])

    def fun(x: np.ndarray) -> np.ndarray:
        res = np.array(list(trim_residual(sim, kin(x)).values()))
        history.append(float(np.max(np.abs(res))))
        return res

    x0 = np.array([base.alpha_down, base.alpha_up, base.mean_stroke])
    sol = optimize.root(fun, x0, method="hybr", options={"xtol": 1e-13})
    final = kin(sol.x)
    residual = trim_residual(sim, final)
    worst = worst_residual(residual)
    physical = 0 < final.alpha_down < np.pi / 2 and 0 < final.alpha_up < np.pi / 2
    ok = bool(np.isfinite(worst) and worst < tolerance and physical)
    if ok:
        message = "converged"
    elif not np.isfinite(worst):
        message = "trim did not converge: the residual is not finite"
    elif worst >= tolerance:
        message = f"trim did not converge: {trim_guidance(residual, final)}"
    else:
        message = ("trim did not converge: it needs angles of attack outside (0, 90) deg "
                   f"(alpha_d {np.degrees(final.alpha_down):.1f}, alpha_u "
                   f"{np.degrees(final.alpha_up):.1f} deg); the wings make far more lift than "
                   "the weight: lower the stroke amplitude or the frequency")
    result = TrimResult(success=ok, nfev=int(sol.nfev), kinematics=final,
                        residual=residual, frequency_hz=sim.spec.kinematics.frequency_hz,
                        message=message, history=history)
    if not ok and raise_on_failure:
        raise ConvergenceError(f"{sim.spec.name}: body-fixed {message} ({sol.nfev} evaluations)",
                               worst, result)
    return result


def trim_guidance(residual: dict[str, float], kinematics: WingKinematics) -> str:
    """What is out of balance at the trim's last point, and what to change."""
    vertical = residual["vertical_force_over_weight"]
    where = (f"at alpha_d {np.degrees(kinematics.alpha_down):.1f}, alpha_u "
             f"{np.degrees(kinematics.alpha_up):.1f}, phi_bar "
             f"{np.degrees(kinematics.mean_stroke):.1f} deg")
    if abs(vertical) >= max(abs(residual["horizontal_force_over_weight"]),
                            abs(residual["pitch_moment_over_weight_chord"])):
        if vertical < 0:
            return (f"the mean vertical force is {-vertical:.0%} short of the weight {where}; "
                    "raise the stroke amplitude, the wingbeat frequency or the wing area, or "
                    "lower the mass")
        excess = (f"exceeds the weight by {vertical:.0%}" if vertical < 100   # else 1e285 %
                  else f"is {vertical + 1:.3g} times the weight")
        return (f"the mean vertical force {excess} {where}; lower the stroke amplitude or the "
                "wingbeat frequency")
    if abs(residual["pitch_moment_over_weight_chord"]) >= abs(
            residual["horizontal_force_over_weight"]):
        return (f"the mean pitch moment stays at "
                f"{residual['pitch_moment_over_weight_chord']:+.3f} weight x chord {where}; "
                "move the wing roots (body.wing_root_offset_body_lengths) nearer the centre "
                "of mass, or change the body angle")
    return (f"the mean horizontal force stays at "
            f"{residual['horizontal_force_over_weight']:+.1%} of the weight {where}; check "
            "the stroke plane and body angles")


@dataclass(frozen=True)
class StrokeAmplitudeRule:
    """How an insect's stroke amplitude is chosen where no source confirms one (an
    assumption, tag A): the smallest amplitude >= ``min_stroke_amplitude_deg`` whose
    body-fixed trim has max(alpha_d, alpha_u) <= ``max_alpha_deg``. ``reason`` says why."""

    min_stroke_amplitude_deg: float
    max_alpha_deg: float
    reason: str = "given"


#: The built-ins whose stroke amplitude such a rule chose, and their rules
#: (docs/reference-model.md#8-dronefly-stroke-amplitude, docs/insects.md): only the dronefly.
#: The others' amplitudes are read or recalled (tags V, R), so no rule is theirs.
STROKE_AMPLITUDE_RULES = {
    "dronefly": StrokeAmplitudeRule(
        107.0, 40.0, "the dronefly's (docs/reference-model.md#8-dronefly-stroke-amplitude): "
        "about 107 deg recalled (R, unconfirmed) as the least, and at most 40 deg angle of "
        "attack, near the Dickinson coefficients' lift maximum (an assumption, A)"),
}


def stroke_amplitude_rule(spec: InsectSpec, min_stroke_amplitude_deg: float | None = None,
                          max_alpha_deg: float | None = None) -> StrokeAmplitudeRule:
    """The rule for ``spec``: the values given, the others from the rule of the built-in
    insect ``spec`` is (or was modified from, :func:`mjhover.analysis.reference.identify`;
    :data:`STROKE_AMPLITUDE_RULES`). ParameterError naming what is missing where that
    insect has no rule, or a value out of range: min_stroke_amplitude_deg in (0, 180],
    max_alpha_deg in (0, 90)."""
    own = STROKE_AMPLITUDE_RULES.get(identify(spec).builtin or "")
    given = {"min_stroke_amplitude_deg": min_stroke_amplitude_deg,
             "max_alpha_deg": max_alpha_deg}
    missing = [name for name, value in given.items() if value is None]
    if missing and own is None:
        dronefly = STROKE_AMPLITUDE_RULES["dronefly"]
        raise ParameterError(
            f"{missing[0]}: {spec.name} has no stroke-amplitude rule of its own (only the "
            f"dronefly has one: at least {dronefly.min_stroke_amplitude_deg:g} deg, angles "
            f"of attack at most {dronefly.max_alpha_deg:g} deg); give the rule's least "
            "stroke amplitude and its largest angle of attack")
    if not missing:
        reason = "given"
    elif len(missing) == len(given):
        reason = own.reason
    else:
        reason = f"given, the rest {own.reason}"
    lowest = require_in_range("min_stroke_amplitude_deg", own.min_stroke_amplitude_deg
                              if min_stroke_amplitude_deg is None
                              else min_stroke_amplitude_deg, 0, 180, lo_open=True)
    alpha = require_in_range("max_alpha_deg", own.max_alpha_deg if max_alpha_deg is None
                             else max_alpha_deg, 0, 90, lo_open=True, hi_open=True)
    return StrokeAmplitudeRule(lowest, alpha, reason)


def resolve_stroke_amplitude(spec: InsectSpec, min_stroke_amplitude_deg: float | None = None,
                             max_alpha_deg: float | None = None, tol_deg: float = 1e-3
                             ) -> float:
    """Smallest stroke amplitude (deg) >= ``min_stroke_amplitude_deg`` whose body-fixed trim
    has max(alpha_d, alpha_u) <= ``max_alpha_deg`` (deg), to ``tol_deg``: the rule of
    :func:`stroke_amplitude_rule` (omitted values: the insect's own rule, the dronefly's
    107 and 40 deg, docs/reference-model.md#8-dronefly-stroke-amplitude; an insect without
    one must be given both). Returns the minimum itself where its trim already satisfies
    the rule."""
    rule = stroke_amplitude_rule(spec, min_stroke_amplitude_deg, max_alpha_deg)
    tol_deg = require_positive("tol_deg", tol_deg)
    min_deg, max_alpha_deg = rule.min_stroke_amplitude_deg, rule.max_alpha_deg

    def excess(amplitude_deg: float) -> float:
        s = spec.with_values({"kinematics.stroke_amplitude_deg": amplitude_deg})
        result = body_fixed_trim(s, raise_on_failure=False)
        if not result.success:      # cannot lift the weight at all: far too small
            return 90.0
        k = result.kinematics
        return float(np.degrees(max(k.alpha_down, k.alpha_up)) - max_alpha_deg)

    if excess(min_deg) <= 0:
        return min_deg
    upper = min(180.0, min_deg + 10.0)
    while excess(upper) > 0:
        if upper >= 180.0:
            raise ConvergenceError(
                f"{spec.name}: no stroke amplitude in [{min_deg:g}, 180] deg trims with "
                f"max(alpha_d, alpha_u) <= {max_alpha_deg:g} deg; at 180 deg the excess over "
                f"{max_alpha_deg:g} deg is the residual", excess(upper))
        upper = min(180.0, upper + 10.0)
    return float(optimize.brentq(excess, min_deg, upper, xtol=tol_deg))
