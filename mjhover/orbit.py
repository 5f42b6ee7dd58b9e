"""The hover limit cycle of the free body, by shooting (SCIENCE.md sections 3 and 7).

Unknowns: the reduced body state at phase 0 (velocities and attitude; position dropped) and
the trim variables (alpha_d, alpha_u, phi_bar). Conditions: periodicity of the reduced state,
zero mean horizontal and vertical velocity over the cycle, and mean pitch equal to the
reference body angle. Solved by Newton's method with a central finite-difference Jacobian,
Broyden updates between Jacobians and a backtracking line search.

States are handled non-dimensionally in Sun's units (velocities / U, rates * T, angles in
rad, positions / (U T)), so one tolerance and one finite-difference step fit every component.
The symmetric (longitudinal) orbit has zero lateral state in 6 DoF as well; the 6-DoF shooting
keeps the lateral state at zero and checks it stays there.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

import mujoco
import numpy as np
from mujoco import rollout

from mjhover.aero import reference_velocity
from mjhover.callbacks import REGISTRY
from mjhover.errors import ConvergenceError
from mjhover.kinematics import WingKinematics
from mjhover.sim import LATERAL, LONGITUDINAL, Simulator
from mjhover.spec import InsectSpec
from mjhover.trim import TrimResult, trim

ORBIT_TOLERANCE = 1e-11
REDUCED = {"planar": LONGITUDINAL, "free": LONGITUDINAL + LATERAL}
POSITIONS = {"planar": ("x", "z"), "free": ("x", "y", "z", "psi")}
VELOCITIES = ("u", "w", "v")
RATES = ("q", "p", "r")
LENGTHS = ("x", "y", "z")


def state_scales(sim: Simulator, names: tuple[str, ...]) -> np.ndarray:
    """Simulation-unit size of one non-dimensional unit of each named state."""
    U, T = reference_velocity(sim.spec), sim.period
    return np.array([U if n in VELOCITIES else 1 / T if n in RATES else U * T if n in LENGTHS
                     else 1.0 for n in names])


@dataclass
class PeriodRun:
    """One period flown from phase 0: end state (simulation units) and cycle statistics."""

    end: dict[str, float]
    mean_theta: float
    samples: np.ndarray | None = None   # (N+1, len(names)) if recorded
    names: tuple[str, ...] = ()


def _apply_kinematics(sim: Simulator, kinematics: WingKinematics | np.ndarray,
                      d: mujoco.MjData) -> None:
    if isinstance(kinematics, WingKinematics):
        sim.set_kinematics(kinematics, data=d)
    else:
        d.userdata[:] = kinematics


def run_period(sim: Simulator, start: dict[str, float],
               kinematics: WingKinematics | np.ndarray,
               data: mujoco.MjData | None = None, record: bool = False) -> PeriodRun:
    """Fly one period from ``start`` (body state, simulation units) at phase 0."""
    d = sim.data if data is None else data
    _apply_kinematics(sim, kinematics, d)
    sim.reset(start, time=0.0, data=d)
    n = sim.steps_per_wingbeat
    names = REDUCED[sim.body_joints] + POSITIONS[sim.body_joints]
    rows = []
    theta_sum = 0.0
    warnings0 = 0   # reset() cleared the counters: any warning since is this run's
    for k in range(n + 1):
        if k:
            sim.step(data=d)
        state = sim.body_state(d)
        if k == n and _warning_count(d) > warnings0:
            # MuJoCo resets a blown-up state and carries on: report it as not finite
            state = dict.fromkeys(state, np.nan)
        weight = 0.5 if k in (0, n) else 1.0
        theta_sum += weight * state["theta"]
        if record:
            rows.append([state[name] for name in names])
    return PeriodRun(end=state, mean_theta=theta_sum / n,
                     samples=np.array(rows) if record else None, names=names)


STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS


def threads() -> int:
    """Threads for batched rollouts: the cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:   # not on Linux
        return max(1, os.cpu_count() or 1)


def run_periods(sim: Simulator, starts: list[dict[str, float]],
                kinematics: list[WingKinematics | np.ndarray]) -> list[PeriodRun]:
    """:func:`run_period` for many starts at once: one threaded ``mujoco.rollout`` call.

    The kinematic parameters travel as the rollout's per-step "control" (``d.userdata``), so
    each start may fly its own kinematics: a WingKinematics (both wings, no switch) or a whole
    userdata row (see mjhover.kinematics, e.g. a switch at t = 0). Falls back to serial runs
    whenever a step would run Python callbacks (numpy backend, or a user's callback chained),
    which must not run in rollout threads.
    """
    if not REGISTRY.dispatches_natively():
        return [run_period(sim, st, k) for st, k in zip(starts, kinematics, strict=True)]
    m = sim.model
    scratch = mujoco.MjData(m)
    x0 = np.zeros((len(starts), mujoco.mj_stateSize(m, STATE)))
    controls = np.zeros((len(starts), 1, m.nuserdata))
    blown = np.zeros(len(starts), dtype=bool)
    for i, (start, kin) in enumerate(zip(starts, kinematics, strict=True)):
        _apply_kinematics(sim, kin, scratch)
        sim.reset(start, time=0.0, data=scratch)
        blown[i] = _warning_count(scratch) > 0   # already unphysical at the start
        mujoco.mj_getState(m, scratch, x0[i], STATE)
        controls[i, 0] = scratch.userdata
    workers = sim.rollout_workers(min(threads(), len(starts)))
    n = sim.steps_per_wingbeat
    warnings0 = sum(_warning_count(w) for w in workers)
    with REGISTRY.installed():
        states, _ = rollout.rollout(m, workers, x0, controls, nstep=n,
                                    control_spec=mujoco.mjtState.mjSTATE_USERDATA)
    if sum(_warning_count(w) for w in workers) > warnings0:
        # MuJoCo reset a blown-up rollout and carried on; find out which one, serially
        return [run_period(sim, st, k) for st, k in zip(starts, kinematics, strict=True)]
    runs = []
    for i in range(len(starts)):
        qpos = np.vstack([x0[i, 1:1 + m.nq], states[i, :, 1:1 + m.nq]])
        theta = _pitch_series(sim, qpos)
        mean_theta = (0.5 * (theta[0] + theta[-1]) + theta[1:-1].sum()) / n
        mujoco.mj_setState(m, scratch, states[i, -1], STATE)
        end = sim.body_state(scratch)
        if blown[i] or not np.all(np.isfinite(states[i, -1])):
            end = dict.fromkeys(end, np.nan)
        runs.append(PeriodRun(end=end, mean_theta=mean_theta))
    return runs


def _pitch_series(sim: Simulator, qpos: np.ndarray) -> np.ndarray:
    """Sun's nose-up pitch angle for rows of qpos."""
    if sim.body_joints == "planar":
        return qpos[:, 2]
    w, x, y, z = qpos[:, 3], qpos[:, 4], qpos[:, 5], qpos[:, 6]
    return np.arcsin(np.clip(2 * (x * z - w * y), -1.0, 1.0))


def _warning_count(d: mujoco.MjData) -> int:
    w = mujoco.mjtWarning
    return sum(int(d.warning[k].number) for k in (w.mjWARN_BADQACC, w.mjWARN_BADQPOS,
                                                   w.mjWARN_BADQVEL, w.mjWARN_BADCTRL))


MAX_STEP = np.array([0.2, 0.2, 0.2, 0.2, 0.15, 0.15, 0.15])   # Newton step bound per unknown


@dataclass
class Orbit:
    """A converged hover limit cycle (see :func:`find_orbit`)."""

    sim: Simulator
    kinematics: WingKinematics
    state: dict[str, float]            # reduced state at phase 0, simulation units
    residual: float
    iterations: int
    history: list[float]
    fixed_body_trim: TrimResult
    period_run: PeriodRun = field(repr=False)

    @property
    def names(self) -> tuple[str, ...]:
        return REDUCED[self.sim.body_joints]

    def amplitudes(self) -> dict[str, float]:
        """Half peak-to-peak oscillation of each body state over the cycle (sim. units)."""
        s = self.period_run.samples
        return {n: float(0.5 * (s[:, i].max() - s[:, i].min()))
                for i, n in enumerate(self.period_run.names)}

    def to_dict(self) -> dict:
        k, f = self.kinematics, self.fixed_body_trim.kinematics
        amp = self.amplitudes()
        U, T = reference_velocity(self.sim.spec), self.sim.period
        return {
            "converged": True,
            "residual": self.residual,
            "iterations": self.iterations,
            "residual_history": self.history,
            "body": self.sim.body_joints,
            "state_at_phase_0": {n: self.state[n] / s for n, s in
                                 zip(self.names, state_scales(self.sim, self.names),
                                     strict=True)},
            "amplitudes": {
                "u_over_U": amp["u"] / U, "w_over_U": amp["w"] / U, "q_times_T": amp["q"] * T,
                "theta_deg": np.degrees(amp["theta"]), "x_mm": amp["x"], "z_mm": amp["z"],
                "x_over_chord": amp["x"] / self.sim.spec.wing.mean_chord_mm,
                "z_over_chord": amp["z"] / self.sim.spec.wing.mean_chord_mm,
            },
            "trim": {
                "free_flight": {"alpha_down_deg": np.degrees(k.alpha_down),
                                "alpha_up_deg": np.degrees(k.alpha_up),
                                "mean_stroke_angle_deg": np.degrees(k.mean_stroke)},
                "fixed_body": {"alpha_down_deg": np.degrees(f.alpha_down),
                               "alpha_up_deg": np.degrees(f.alpha_up),
                               "mean_stroke_angle_deg": np.degrees(f.mean_stroke)},
            },
        }


TRIM_NAMES = ("alpha_down", "alpha_up", "mean_stroke")


def _start(sim: Simulator, z: np.ndarray, base: WingKinematics):
    start = dict(zip(LONGITUDINAL, z[:4] * state_scales(sim, LONGITUDINAL), strict=True))
    return start, base.with_changes(**dict(zip(TRIM_NAMES, z[4:], strict=True)))


def _residuals(sim: Simulator, zs: list[np.ndarray], base: WingKinematics,
               lateral: bool) -> list[np.ndarray]:
    """Shooting residuals of several unknown vectors, flown as one batch."""
    pairs = [_start(sim, z, base) for z in zs]
    runs = run_periods(sim, [p[0] for p in pairs], [p[1] for p in pairs])
    return [_residual_of(sim, z, run, lateral) for z, run in zip(zs, runs, strict=True)]


def _residual_of(sim: Simulator, z: np.ndarray, run: PeriodRun, lateral: bool) -> np.ndarray:
    names = LONGITUDINAL
    scales = state_scales(sim, names)
    end = np.array([run.end[n] for n in names]) / scales
    U, T = reference_velocity(sim.spec), sim.period
    drift = [run.end["x"] / (U * T), run.end["z"] / (U * T)]
    res = np.concatenate([end - z[:4], drift, [run.mean_theta]])
    if lateral:   # 6 DoF: the symmetric orbit must not leave the sagittal plane
        lat = np.array([run.end[n] for n in LATERAL]) / state_scales(sim, LATERAL)
        if np.max(np.abs(lat)) > 1e-9:
            raise ConvergenceError("the symmetric orbit left the sagittal plane",
                                   float(np.max(np.abs(lat))))
    return res


def find_orbit(sim: Simulator, fixed_body: TrimResult | None = None,
               tolerance: float = ORBIT_TOLERANCE, max_iterations: int = 40,
               fd_step: float = 1e-6) -> Orbit:
    """Shoot for the hover limit cycle; raise :class:`ConvergenceError` if there is none."""
    fixed_body = fixed_body or trim(sim)
    base = fixed_body.kinematics
    lateral = sim.body_joints == "free"
    z = np.array([0.0, 0.0, 0.0, 0.0, base.alpha_down, base.alpha_up, base.mean_stroke])

    def F(x: np.ndarray) -> np.ndarray:
        return _residuals(sim, [x], base, lateral)[0]

    def jacobian(x: np.ndarray) -> np.ndarray:
        steps = fd_step * np.eye(x.size)
        res = _residuals(sim, [*(x + steps), *(x - steps)], base, lateral)
        return np.array([(res[j] - res[j + x.size]) / (2 * fd_step)
                         for j in range(x.size)]).T

    r = F(z)
    history = [float(np.max(np.abs(r)))]
    J = jacobian(z)
    fresh = True
    iterations = 0
    while history[-1] >= tolerance:
        if iterations >= max_iterations:
            break
        iterations += 1
        try:
            dz = -np.linalg.solve(J, r)
        except np.linalg.LinAlgError:
            dz = -np.linalg.lstsq(J, r, rcond=None)[0]
        dz *= min(1.0, float(np.min(MAX_STEP / np.maximum(np.abs(dz), 1e-300))))
        step, accepted = 1.0, False
        norm = np.linalg.norm(r)
        while step > 1 / 64:
            z_new = z + step * dz
            r_new = F(z_new)
            if np.all(np.isfinite(r_new)) and np.linalg.norm(r_new) < (1 - 1e-4 * step) * norm:
                accepted = True
                break
            step /= 2
        if not accepted:
            if fresh:
                break          # a fresh Jacobian gives no descent: no orbit nearby
            J, fresh = jacobian(z), True
            continue
        # Broyden update of the Jacobian with the accepted step
        s, y = z_new - z, r_new - r
        J = J + np.outer(y - J @ s, s) / (s @ s)
        z, r, fresh = z_new, r_new, False
        history.append(float(np.max(np.abs(r))))
    if history[-1] >= tolerance:
        raise ConvergenceError(
            f"{sim.spec.name}: no hover limit cycle found ({sim.body_joints} body) after "
            f"{iterations} Newton iterations; fixed-body trim alpha_d="
            f"{np.degrees(base.alpha_down):.2f}, alpha_u={np.degrees(base.alpha_up):.2f} deg",
            history[-1])
    kin = base.with_changes(**dict(zip(TRIM_NAMES, z[4:], strict=True)))
    state = dict(zip(LONGITUDINAL, z[:4] * state_scales(sim, LONGITUDINAL), strict=True))
    if lateral:
        state.update(dict.fromkeys(LATERAL, 0.0))
    run = run_period(sim, state, kin, record=True)
    return Orbit(sim=sim, kinematics=kin, state=state, residual=history[-1],
                 iterations=iterations, history=history, fixed_body_trim=fixed_body,
                 period_run=run)


class PeriodMap:
    """A period map in non-dimensional coordinates ``names`` (reduced + positions).

    ``__call__(x)`` flies one period from the non-dimensional state x at phase 0 with the
    given kinematics and returns the non-dimensional state at the end; ``batch`` maps rows.
    ``x0`` is the reference state (the orbit's). Build it from an orbit with :meth:`of`.
    """

    def __init__(self, sim: Simulator, kinematics: WingKinematics | np.ndarray,
                 state: dict[str, float], names: tuple[str, ...] | None = None):
        self.sim = sim
        self.kinematics = kinematics
        self.names = names or (REDUCED[sim.body_joints] + POSITIONS[sim.body_joints])
        self.scales = state_scales(sim, self.names)
        self.x0 = self.nondim({**dict.fromkeys(self.names, 0.0), **state})

    @classmethod
    def of(cls, orbit: Orbit, names: tuple[str, ...] | None = None) -> PeriodMap:
        return cls(orbit.sim, orbit.kinematics, orbit.state, names)

    def nondim(self, state: dict[str, float]) -> np.ndarray:
        """A body-state dict (simulation units) as a non-dimensional vector over ``names``."""
        return np.array([state[n] for n in self.names]) / self.scales

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.batch([x])[0]

    def batch(self, xs: np.ndarray) -> np.ndarray:
        """The period map of many states in one threaded rollout."""
        starts = [dict(zip(self.names, np.asarray(x) * self.scales, strict=True)) for x in xs]
        runs = run_periods(self.sim, starts, [self.kinematics] * len(starts))
        return np.array([self.nondim(run.end) for run in runs])


@dataclass(frozen=True)
class Hover:
    """A hover limit cycle: its kinematics and its body state at phase 0 (simulation units)."""

    kinematics: WingKinematics
    state: dict[str, float]
    residual: float


_HOVER_CACHE: dict[tuple[str, str], Hover] = {}


def hover_cycle(spec: InsectSpec, body: str) -> Hover:
    """The free-flight hover orbit of a spec (computed once per process)."""
    key = (json.dumps(spec.to_dict(), sort_keys=True), body)
    if key not in _HOVER_CACHE:
        orbit = find_orbit(Simulator(spec, body))
        _HOVER_CACHE[key] = Hover(kinematics=orbit.kinematics, state=dict(orbit.state),
                                  residual=orbit.residual)
    return _HOVER_CACHE[key]
