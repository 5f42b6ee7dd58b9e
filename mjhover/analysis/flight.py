"""Headless free-flight simulation with recording and divergence checks.

:func:`simulate` flies an insect for a number of wingbeats, by default (``start="orbit"``) from
the hover limit cycle: its own kinematics and its body state at phase 0. With ``start="trim"``
it flies from rest at the reference attitude with the body-fixed trim kinematics; with
``start="given"``, the ``kinematics`` and ``initial`` state passed in. An optional perturbation
is added to the start. It records, ``samples_per_wingbeat`` times per wingbeat, the time, the
body state, the wing joint angles and the aerodynamic force and moment, and stops with a
:class:`~mjhover.core.errors.DivergenceError` carrying the time and the state as soon as the state
stops being finite, MuJoCo flags the flight (see :mod:`mjhover.physics.guard`), or the pitch or roll
angle leaves ``max_attitude_deg``.

Perturbations are given in Sun's non-dimensional units: velocities in the reference velocity U
= 2 Phi n r2, rates in 1/T, angles in rad.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from tqdm import tqdm

from mjhover.analysis.orbit import hover_cycle
from mjhover.analysis.trim import body_fixed_trim
from mjhover.core.errors import (
    OutputPathError,
    ParameterError,
    require_finite,
    require_int,
    require_positive,
)
from mjhover.core.io import write_csv_atomic, write_npz_atomic
from mjhover.core.units import M_PER_S2_TO_MM_PER_MS2
from mjhover.insect.bodystate import ALL_STATES, perturbation
from mjhover.insect.kinematics import SIDES, WingKinematics
from mjhover.insect.model import WING_JOINTS
from mjhover.physics.guard import DivergenceGuard
from mjhover.physics.simulator import Simulator

MAX_ATTITUDE_DEG = 90.0
STARTS = ("orbit", "trim", "given")


@dataclass
class SimulationResult:
    """Recorded flight. Units: ms, mm, rad, m/s (= mm/ms), rad/s, mN, mN mm."""

    columns: dict[str, np.ndarray]
    kinematics: dict[str, WingKinematics]
    wingbeats: float
    mean_aero_force_over_weight: np.ndarray   # (x, z) world, exact: from the momentum balance

    def save(self, path: str | Path) -> Path:
        """Write ``.npz`` or ``.csv`` (atomically)."""
        path = Path(path)
        if path.suffix == ".npz":
            return write_npz_atomic(path, self.columns)
        if path.suffix == ".csv":
            return write_csv_atomic(path, self.columns)
        raise OutputPathError(f"path: {path.name!r} must end in .npz or .csv")

    def summary(self, sim: Simulator) -> str:
        """A few lines: what was flown, the mean aerodynamic force, where the insect ended."""
        c = self.columns
        fx, fz = self.mean_aero_force_over_weight
        lines = [
            f"{sim.spec.name} ({sim.body} body): {self.wingbeats:g} wingbeats, "
            f"{c['t_ms'][-1]:.2f} ms simulated, {len(c['t_ms'])} samples",
            f"  mean aerodynamic force / weight over the flight: vertical {fz:.6f}, "
            f"horizontal {round(fx, 6) + 0.0:+.6f} (momentum balance)",
            f"  final u = {c['u_m_s'][-1]:+.4f} m/s, w = {c['w_m_s'][-1]:+.4f} m/s, "
            f"q = {c['q_rad_s'][-1]:+.4f} rad/s, theta = {np.degrees(c['theta_rad'][-1]):+.3f} deg",
            f"  final position x = {c['x_mm'][-1]:+.3f} mm, z = {c['z_mm'][-1]:+.3f} mm",
            f"  max |theta| = {np.degrees(np.max(np.abs(c['theta_rad']))):.3f} deg",
        ]
        return "\n".join(lines)


def simulate(sim: Simulator, wingbeats: float, kinematics: WingKinematics | None = None,
             perturb: dict[str, float] | None = None, initial: dict[str, float] | None = None,
             samples_per_wingbeat: int = 50, max_attitude_deg: float = MAX_ATTITUDE_DEG,
             progress: bool | None = False, start: str = "orbit") -> SimulationResult:
    """Fly ``wingbeats`` wingbeats and record the flight (see the module docstring).

    ``start``: ``"orbit"`` (the hover limit cycle, its kinematics and state), ``"trim"``
    (rest, body-fixed trim kinematics) or ``"given"`` (``kinematics``, required, and
    ``initial``, body state in simulation units, default rest). Kinematics passed with another
    start are refused: the limit cycle flies its own. ``perturb`` is added to the start in
    Sun's non-dimensional units. ``progress=None`` shows a bar only on a terminal.
    """
    wingbeats = require_positive("wingbeats", wingbeats)
    samples_per_wingbeat = require_int("samples_per_wingbeat", samples_per_wingbeat, 1)
    if start not in STARTS:
        raise ParameterError(f"start: {start!r} is not one of {', '.join(STARTS)}")
    if start == "given" and kinematics is None:
        raise ParameterError("kinematics: start='given' flies the kinematics you pass; give them")
    if start != "given" and (kinematics is not None or initial is not None):
        raise ParameterError(
            f"kinematics: start={start!r} brings its own kinematics and start state (the "
            f"{'hover limit cycle' if start == 'orbit' else 'body-fixed trim, from rest'}); "
            "pass start='given' to fly the kinematics and initial state you pass")
    for key, value in (initial or {}).items():   # NaN would only show as a divergence
        if key not in ALL_STATES:
            raise ParameterError(f"initial: unknown state {key!r}; allowed "
                                 f"{', '.join(ALL_STATES)}")
        try:
            require_finite("initial", value)
        except ParameterError:
            raise ParameterError(f"initial: {key} must be a finite number, got {value!r}") \
                from None
    steps = wingbeats * sim.steps_per_wingbeat
    if not np.isfinite(steps):
        raise ParameterError(f"wingbeats: {wingbeats:g} wingbeats overflow the step count "
                             f"({sim.steps_per_wingbeat} steps per wingbeat)")
    n_steps = round(steps)
    if n_steps < 1:
        raise ParameterError(f"wingbeats: {wingbeats:g} wingbeats is less than one timestep; "
                             f"at least {1 / sim.steps_per_wingbeat:g}")
    require_positive("max_attitude_deg", max_attitude_deg)
    if start == "orbit":
        hover = hover_cycle(sim.spec, sim.body, sim.backend)
        kinematics, initial = hover.kinematics, hover.state
    elif start == "trim":
        kinematics = body_fixed_trim(sim).kinematics
    sim.set_kinematics(kinematics)
    start = {**sim.hover_air_state(), **(initial or {})}
    for key, value in perturbation(sim.spec, sim.body, perturb or {}, sim.aero_states).items():
        start[key] = start.get(key, 0.0) + value
    sim.reset(start)
    d = sim.data
    every = max(1, sim.steps_per_wingbeat // samples_per_wingbeat)
    guard = DivergenceGuard(d, sim.body, max_attitude_deg, from_reset=True)
    rows: list[np.ndarray] = []
    names = _column_names(sim)
    rows.append(_record(sim))
    momentum0 = _centre_of_mass_velocity(sim)
    bar = tqdm(total=n_steps, unit="step", disable=None if progress is None else not progress,
               desc=f"{sim.spec.name}", leave=False)
    try:
        for k in range(1, n_steps + 1):
            sim.step()
            if k % every == 0 or k == n_steps:
                guard.check()
                rows.append(_record(sim))
                bar.update(every)
    finally:
        bar.close()
    table = np.array(rows)
    # the aerodynamic force is the only external force beside gravity, so its mean over the
    # flight is exactly the insect's momentum change over the time, plus the weight
    g = sim.spec.simulation.gravity_m_s2 * M_PER_S2_TO_MM_PER_MS2
    dv = _centre_of_mass_velocity(sim) - momentum0
    flown = d.time - table[0, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        mean_force = np.array([dv[0] / (g * flown), 1.0 + dv[2] / (g * flown)])
    return SimulationResult(columns={n: table[:, i] for i, n in enumerate(names)},
                            kinematics=sim.kinematics(), wingbeats=n_steps / sim.steps_per_wingbeat,
                            mean_aero_force_over_weight=mean_force)


def _centre_of_mass_velocity(sim: Simulator) -> np.ndarray:
    """Velocity of the whole insect's centre of mass (body and wings), world axes, mm/ms."""
    mujoco.mj_subtreeVel(sim.model, sim.data)
    return sim.data.subtree_linvel[sim.handler.indices.body_id].copy()


#: the recorded air-load states' units (column suffixes); the Wagner lag's are mm^2/ms
AIR_STATE_UNITS = {"inflow": "m_s"}


def _column_names(sim: Simulator) -> list[str]:
    names = ["t_ms", "u_m_s", "w_m_s", "q_rad_s", "theta_rad", "x_mm", "z_mm"]
    if sim.body == "free":
        names += ["v_m_s", "p_rad_s", "r_rad_s", "phi_rad", "y_mm", "psi_rad"]
    names += [f"{s}_{j}_rad" for s in SIDES for j in WING_JOINTS]
    names += ["aero_fx_world_mN", "aero_fy_world_mN", "aero_fz_world_mN",
              "aero_pitch_moment_mN_mm"]
    names += [f"{n}_{AIR_STATE_UNITS.get(n, 'mm2_ms')}" for n in sim.aero_states]
    return names


def _record(sim: Simulator) -> np.ndarray:
    d = sim.data
    s = sim.body_state(d)
    row = [d.time, s["u"], s["w"], s["q"] * 1e3, s["theta"], s["x"], s["z"]]
    if sim.body == "free":
        row += [s["v"], s["p"] * 1e3, s["r"] * 1e3, s["phi"], s["y"], s["psi"]]
    row += list(sim.wing_angles(d))
    wrenches = sim.aero_wrenches(d)
    force = sum(w.force for w in wrenches.values())
    moment = sum(w.moment for w in wrenches.values())
    rot = d.xmat[sim.handler.indices.body_id].reshape(3, 3)
    row += [*force, -(rot.T @ moment)[1]]
    row += list(sim.air_state(d).values())
    return np.array(row, dtype=float)

