"""The classical averaged model of hover stability (docs/equations.md#3-the-averaged-model).

(a) Sun's procedure: the body is held fixed at the hover reference with the body-fixed trim
kinematics and given a small constant extra velocity u, w or pitch rate q, one at a time; the
cycle-mean aerodynamic force and moment give central-difference derivatives in Sun's
non-dimensional convention (x forward, z down, pitch nose-up; X+ = X / (0.5 rho U^2 S_t),
M+ = M / (0.5 rho U^2 S_t c), u+ = u / U, q+ = q T, with S_t the area of both wings). The
system matrix :func:`system_matrix` then gives eigenvalues per wingbeat.

(b) The cycle average of the Floquet system matrix A(t) along the periodic orbit of the free
body: the Jacobian of the non-dimensional vector field d(u+, w+, q+, theta)/dt+ at the orbit,
averaged over one period.

m+ uses the total mass; Iy is the pitch inertia of the whole insect (body and wings, the
wings' part averaged over the stroke) about the centre of mass of the body without its wings.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import mujoco.batch
import numpy as np

from mjhover.analysis.orbit import OrbitResult
from mjhover.analysis.trim import cycle_mean
from mjhover.core.cpus import threads
from mjhover.core.errors import ParameterError, require_positive
from mjhover.core.units import KG_PER_M3_TO_MG_PER_MM3, M_PER_S2_TO_MM_PER_MS2
from mjhover.insect.bodystate import LONGITUDINAL, planar_frame_change, state_scales
from mjhover.insect.kinematics import SIDES, WingKinematics
from mjhover.numerics.differences import central_quotient
from mjhover.physics.callbacks import REGISTRY
from mjhover.physics.simulator import Simulator

DERIVATIVE_NAMES = ("Xu", "Xw", "Xq", "Zu", "Zw", "Zq", "Mu", "Mw", "Mq")


def system_matrix(derivatives: dict[str, float], m_plus: float, Iy_plus: float,
                  g_plus: float) -> np.ndarray:
    """Sun's averaged-model matrix for x = [u+, w+, q+, theta] (time in wingbeats).

    ``derivatives`` holds Xu, Xw, Xq, Zu, Zw, Zq, Mu, Mw, Mq (non-dimensional, e.g. published
    CFD values); its eigenvalues are exponents per wingbeat.
    """
    missing = [k for k in DERIVATIVE_NAMES if k not in derivatives]
    if missing:
        raise ParameterError(f"derivatives: missing {', '.join(missing)}")
    d = derivatives
    return np.array([
        [d["Xu"] / m_plus, d["Xw"] / m_plus, d["Xq"] / m_plus, -g_plus],
        [d["Zu"] / m_plus, d["Zw"] / m_plus, d["Zq"] / m_plus, 0.0],
        [d["Mu"] / Iy_plus, d["Mw"] / Iy_plus, d["Mq"] / Iy_plus, 0.0],
        [0.0, 0.0, 1.0, 0.0],
    ])


@dataclass(frozen=True)
class ReferenceScales:
    """Sun's reference quantities (simulation units) and the non-dimensional parameters."""

    U: float                 # mm/ms
    T: float                 # ms
    chord: float             # mm
    force: float             # 0.5 rho U^2 S_t, mN
    m_plus: float
    Iy_plus: float
    g_plus: float
    Iy_body: float           # mg mm^2, body alone about its CoM
    Iy_insect: float         # mg mm^2, body + stroke-averaged wings about the body CoM


def pitch_inertia(sim: Simulator, kinematics: WingKinematics) -> tuple[float, float]:
    """(body alone, body + stroke-averaged wings) pitch inertia about the body CoM."""
    with sim.scratch() as d:
        return _pitch_inertia_on(sim, d, kinematics)


def _pitch_inertia_on(sim: Simulator, d: mujoco.MjData,
                      kinematics: WingKinematics) -> tuple[float, float]:
    m = sim.model
    sim.set_kinematics(kinematics, data=d)
    body = sim.handler.indices.body_id
    wings = [sim.handler.indices.wing_id[s] for s in SIDES]
    y_axis = np.array([0.0, 1.0, 0.0])
    principal = {b: np.diag(m.body_inertia[b]) for b in (body, *wings)}
    ximat, xipos, xpos = d.ximat, d.xipos, d.xpos

    def inertia_about_centre(b: int) -> float:
        rot = ximat[b].reshape(3, 3)
        own = y_axis @ rot @ principal[b] @ rot.T @ y_axis
        arm = xipos[b] - xpos[body]
        return own + m.body_mass[b] * (arm[0] ** 2 + arm[2] ** 2)

    n = sim.steps_per_wingbeat   # the wings' inertia is smooth in time: no finer phases
    total = 0.0
    for phase in sim.phase_joint_states(n, d):   # Simulator.place_wings at t = k T / n
        sim.set_wing_states(phase, d)
        mujoco.mj_kinematics(m, d)
        total += sum(inertia_about_centre(b) for b in wings)
    mujoco.mj_kinematics(m, d)
    body_only = inertia_about_centre(body)
    return body_only, body_only + total / n


def reference_scales(sim: Simulator, kinematics: WingKinematics) -> ReferenceScales:
    """Sun's reference quantities of an insect flying ``kinematics`` (see ReferenceScales)."""
    spec = sim.spec
    U, T, c = sim.insect.reference_velocity, sim.period, spec.wing.mean_chord_mm
    rho = spec.aero.air_density_kg_m3 * KG_PER_M3_TO_MG_PER_MM3
    s_t = 2 * spec.wing.length_mm * c
    force = 0.5 * rho * U**2 * s_t
    iy_body, iy_insect = pitch_inertia(sim, kinematics)
    g = spec.simulation.gravity_m_s2 * M_PER_S2_TO_MM_PER_MS2
    return ReferenceScales(
        U=U, T=T, chord=c, force=force,
        m_plus=spec.body.mass_mg / (0.5 * rho * U * s_t * T),
        Iy_plus=iy_insect / (0.5 * rho * U**2 * s_t * c * T**2),
        g_plus=g * T / U, Iy_body=iy_body, Iy_insect=iy_insect)


def nondim_loads(sim: Simulator, kinematics: WingKinematics, scales: ReferenceScales,
                 velocity: dict[str, float], inflow: float = 0.0) -> np.ndarray:
    """Cycle-mean (X+, Z+, M+) on the held body (Sun's axes: z down, pitch nose-up); with an
    inflow state, the inflow held ``inflow`` (mm/ms) above its hover value."""
    return _nondim(cycle_mean(sim, kinematics, velocity, inflow), scales)


def _nondim(mean, scales: ReferenceScales) -> np.ndarray:
    pitch = -mean.aero_moment[1]
    return np.array([mean.aero_force[0], -mean.aero_force[2], pitch / scales.chord]) / (
        scales.force)


def held_climb(sim: Simulator, kinematics: WingKinematics, velocity: dict[str, float]
               ) -> float:
    """The climb velocity of the inflow's disc (mm/ms, along its normal) of the body held at
    the reference attitude with ``velocity`` (Sun's convention, simulation units): that of
    the disc's area centroid, fixed in the body for the ``kinematics``, so the wings' motion
    does not change it."""
    with sim.scratch() as d:
        sim.set_kinematics(kinematics, data=d)
        sim.set_body_state(velocity, d)
        mujoco.mj_forward(sim.model, d)   # no callbacks installed: kinematics only
        return sim.handler.disc_climb(sim.model, d)


def inflow_derivatives(sim: Simulator, kinematics: WingKinematics, scales: ReferenceScales,
                       delta: float = 1e-4) -> dict[str, float]:
    """The inflow part of each of Sun's derivatives (0 without an inflow state): the held
    body's velocity x (u+, w+, q+) changes the cycle-mean thrust T and the disc's climb V_c,
    the inflow settles where the cycle-mean momentum balance R = T - 2 rho A |V_c + v| v holds
    again (quasi-static: it relaxes within a fraction of a wingbeat), and its change dv acts
    on the loads L (X+, Z+, M+):

        dL/dx (inflow part) = dL/dv dv/dx,  dv/dx = -(dR/dx) / (dR/dv),

    linearised at hover (V_c = 0, v = v_0: dR/dx = dT/dx - 2 rho A v_0 dV_c/dx,
    dR/dv = dT/dv - 4 rho A v_0), every partial a central difference of step ``delta`` (in
    u+, w+, q+; in the inflow, ``delta`` U) of the cycle means
    (docs/stateful-aero.md#4-the-averaged-model-and-the-budget)."""
    disc = sim.handler.inflow
    if disc is None:
        return dict.fromkeys(DERIVATIVE_NAMES, 0.0)
    normal = np.array(disc.normal_body)   # the held body's axes are the world's
    rho_a = disc.air_density * disc.area_mm2

    def loads_and_thrust(velocity: dict[str, float], inflow: float = 0.0):
        mean = cycle_mean(sim, kinematics, velocity, inflow)
        return _nondim(mean, scales), float(mean.aero_force @ normal)

    step = delta * scales.U
    (l_plus, t_plus), (l_minus, t_minus) = (loads_and_thrust({}, sign * step)
                                            for sign in (1, -1))
    dl_dv = central_quotient([l_plus], [l_minus], step)[:, 0]
    dr_dv = (t_plus - t_minus) / (2 * step) - 4 * rho_a * disc.hover_inflow
    unit = {"u": scales.U, "w": scales.U, "q": 1 / scales.T}
    out = {}
    for var in ("u", "w", "q"):
        probes = [{var: sign * delta * unit[var]} for sign in (1, -1)]
        (_, thrust_plus), (_, thrust_minus) = (loads_and_thrust(v) for v in probes)
        climb_plus, climb_minus = (held_climb(sim, kinematics, v) for v in probes)
        dr_dx = ((thrust_plus - thrust_minus)
                 - 2 * rho_a * disc.hover_inflow * (climb_plus - climb_minus)) / (2 * delta)
        for load, value in zip("XZM", dl_dv * (-dr_dx / dr_dv), strict=True):
            out[f"{load}{var}"] = float(value)
    return {k: out[k] for k in DERIVATIVE_NAMES}


def inertial_loads(sim: Simulator, kinematics: WingKinematics, scales: ReferenceScales,
                   velocities: list[dict[str, float]]) -> list[np.ndarray]:
    """Cycle-mean (X+, Z+, M+) of the wings' inertia and of gravity on the held body, for
    each of ``velocities``.

    At each of the N phases the body is held at the reference with the constant velocity
    while the wings follow their kinematics exactly (angles, rates and accelerations);
    ``mj_inverse`` without the air loads gives the generalized force that holds the body,
    whose opposite is the load of the wings' inertia and of the weights.
    """
    with sim.scratch() as d:
        return _inertial_loads_on(sim, d, kinematics, scales, velocities)


def _inertial_loads_on(sim: Simulator, d: mujoco.MjData, kinematics: WingKinematics,
                       scales: ReferenceScales, velocities: list[dict[str, float]]
                       ) -> list[np.ndarray]:
    m = sim.model
    sim.set_kinematics(kinematics, data=d)
    ix = sim.handler.indices
    n = sim.steps_per_wingbeat   # the wings' inertial loads are smooth: no finer phases
    body_qvel = []   # the held body's joint velocities, one row per velocity (qpos stays 0)
    for velocity in velocities:
        sim.set_body_state(velocity, d)
        body_qvel.append(d.qvel[:3].copy())
    totals = np.zeros((len(velocities), 3))
    for k, phase in enumerate(sim.phase_joint_states(n, d)):
        t = k * sim.period / n
        d.qacc[:] = 0.0
        sim.set_wing_states(phase, d)   # the wings on their kinematics (place_wings), exactly
        for side in SIDES:
            d.qacc[ix.wing_dof[side]] = phase[side][2]
        d.time = t
        for i, qvel in enumerate(body_qvel):
            d.qvel[:3] = qvel           # the body's joints only: the wings stay put
            mujoco.mj_inverse(m, d)   # no callbacks installed: no air loads
            totals[i] += d.qfrc_inverse[:3]
    # planar joints: world x, world z, pitch about -y (nose-up); the load is -(holding force)
    return [np.array([-x, z, -pitch / scales.chord]) / (n * scales.force)
            for x, z, pitch in totals]


def _central_differences(loads, scales: ReferenceScales, delta: float) -> dict[str, float]:
    """Derivatives w.r.t. u+, w+ and q+ of ``loads(velocities) -> [(X+, Z+, M+), ...]``."""
    unit = {"u": scales.U, "w": scales.U, "q": 1 / scales.T}
    names = ("u", "w", "q")
    velocities = [{var: sign * delta * unit[var]} for var in names for sign in (1, -1)]
    values = np.asarray(loads(velocities), dtype=float)
    jacobian = central_quotient(values[0::2], values[1::2], delta)   # (X Z M) x (u w q)
    out = {}
    for i, var in enumerate(names):
        for load, value in zip("XZM", jacobian[:, i], strict=True):
            out[f"{load}{var}"] = float(value)
    return {k: out[k] for k in DERIVATIVE_NAMES}


def _air_loads(sim: Simulator, kinematics: WingKinematics, scales: ReferenceScales):
    return lambda velocities: [nondim_loads(sim, kinematics, scales, v) for v in velocities]


#: The inertial loads are quadratic in the body's velocity (the bias forces of rigid bodies),
#: so their central difference is exact at any step: a step of 1 (u = U, q = 1/T) keeps
#: rounding far below the aerodynamic derivatives' (docs/equations.md#35-the-derivative-budget).
INERTIAL_DELTA = 1.0


def inertial_derivatives(sim: Simulator, kinematics: WingKinematics,
                         scales: ReferenceScales) -> dict[str, float]:
    """The derivatives of the wings' inertia and gravity (:func:`inertial_loads`, step
    :data:`INERTIAL_DELTA`): the part of :func:`sun_derivatives` and the
    ``wing_inertia_and_gravity`` ingredient of :func:`derivative_budget`."""
    return _central_differences(lambda v: inertial_loads(sim, kinematics, scales, v),
                                scales, INERTIAL_DELTA)


def sun_derivatives(sim: Simulator, kinematics: WingKinematics, scales: ReferenceScales,
                    delta: float = 1e-4, inertia: dict[str, float] | None = None,
                    inflow: dict[str, float] | None = None) -> dict[str, float]:
    """Central-difference derivatives of the cycle-mean loads on the held body w.r.t. u+, w+
    and q+: the air loads (step ``delta``, the inflow state at hover) plus the wings' inertia
    and gravity (:func:`inertial_derivatives`, whose derivatives vanish: see
    :func:`derivative_budget`; ``inertia``: those of the same sim, kinematics and scales,
    computed already) plus, with an inflow state, the quasi-static inflow's part
    (:func:`inflow_derivatives`; ``inflow``: computed already)."""
    delta = require_positive("delta", delta)
    if sim.body != "planar":
        raise ParameterError(f"sim: Sun's derivatives use the planar (longitudinal) model, got "
                             f"a {sim.body} one")
    air = _central_differences(_air_loads(sim, kinematics, scales), scales, delta)
    if inertia is None:
        inertia = inertial_derivatives(sim, kinematics, scales)
    if sim.handler.inflow is None:   # today's sum, bit for bit
        return {k: air[k] + inertia[k] for k in DERIVATIVE_NAMES}
    if inflow is None:
        inflow = inflow_derivatives(sim, kinematics, scales, delta)
    return {k: air[k] + inertia[k] + inflow[k] for k in DERIVATIVE_NAMES}


#: The quasi-steady ingredients of the air loads, each alone: the spec values that switch the
#: others off (aero.py: the terms add, so the parts sum to the whole).
AIR_INGREDIENTS = {
    "translational": {"aero.rotational_force": False, "aero.added_mass": "none",
                      "aero.circulation": "quasi_steady"},
    "rotational": {"aero.lift_scale": 0.0, "aero.drag_scale": 0.0, "aero.added_mass": "none"},
    "added_mass": {"aero.lift_scale": 0.0, "aero.drag_scale": 0.0,
                   "aero.rotational_force": False},
}
BUDGET_INGREDIENTS = (*AIR_INGREDIENTS, "wing_inertia_and_gravity", "inflow", "lag")
#: the translational forces with the Wagner lag: less the quasi-steady ones, the lag's part
LAGGED_TRANSLATIONAL = {key: value for key, value in AIR_INGREDIENTS["translational"].items()
                        if key != "aero.circulation"}


def derivative_budget(sim: Simulator, kinematics: WingKinematics, scales: ReferenceScales,
                      delta: float = 1e-4, inertia: dict[str, float] | None = None,
                      inflow: dict[str, float] | None = None
                      ) -> dict[str, dict[str, float]]:
    """Each of the nine derivatives of :func:`sun_derivatives`, split by the ingredient
    that makes it: translational lift and drag (quasi-steady), rotational force, added mass
    (each computed alone, on the same kinematics and scales, the inflow at hover), the
    wings' inertia and gravity, the quasi-static inflow's response (:func:`inflow_derivatives`:
    0 without an inflow state; ``inflow``: computed already) and the Wagner lag's part (0
    without the lag: the translational forces with the lag's periodic response, less
    without, docs/stateful-aero.md section 7).

    Returns ``{ingredient: {"Xu": ..., ...}}``; the ingredients sum to the derivatives
    (to rounding). Two ingredients vanish, and the budget measures how closely: the
    reference model's added mass does not depend on the body's velocity at all, and the
    wings' inertia and gravity have no cycle-mean derivative (Galilean invariance for u and
    w; for q, the Coriolis pitch moment is the time derivative of a periodic quantity), see
    docs/equations.md#35-the-derivative-budget. ``inertia``: :func:`inertial_derivatives`
    of the same sim, kinematics and scales, computed already.
    """
    delta = require_positive("delta", delta)

    def alone(switches: dict) -> dict[str, float]:
        part = Simulator(sim.spec.with_values(switches), "planar", backend=sim.backend)
        try:
            return _central_differences(_air_loads(part, kinematics, scales), scales, delta)
        finally:
            part.close()

    out = {ingredient: alone(switches) for ingredient, switches in AIR_INGREDIENTS.items()}
    out["wing_inertia_and_gravity"] = dict(
        inertial_derivatives(sim, kinematics, scales) if inertia is None else inertia)
    out["inflow"] = dict(inflow_derivatives(sim, kinematics, scales, delta) if inflow is None
                         else inflow)
    if sim.handler.circulation is None:
        out["lag"] = dict.fromkeys(DERIVATIVE_NAMES, 0.0)
    else:
        lagged = alone(LAGGED_TRANSLATIONAL)
        out["lag"] = {k: lagged[k] - out["translational"][k] for k in DERIVATIVE_NAMES}
    return out


def vector_field(sim: Simulator, d: mujoco.MjData, state: dict[str, float],
                  scales: np.ndarray) -> np.ndarray:
    """Non-dimensional d(u+, w+, q+, theta)/dt+ of the planar body at ``state``, with the
    wings and the time as ``d`` has them (the callbacks installed by the caller); ``scales``:
    ``state_scales`` of the longitudinal state. The definition :func:`along_orbit_matrix`
    evaluates, batched (a test checks they agree bitwise)."""
    sim.set_body_state(state, d)
    mujoco.mj_forward(sim.model, d)
    th, q = d.qpos[2], d.qvel[2]
    vx, vz = d.qvel[0], d.qvel[1]
    ax, az = d.qacc[0], d.qacc[1]
    c, s = np.cos(th), np.sin(th)
    u, w = planar_frame_change(vx, vz, c, s)   # bodystate.body_state's u and w
    a_forward, a_down = planar_frame_change(ax, az, c, s)
    rates = np.array([a_forward - q * w, a_down + q * u, d.qacc[2], q])
    return rates * sim.period / scales


def along_orbit_matrix(orbit: OrbitResult, eps: float = 1e-6) -> np.ndarray:
    """Cycle average of the Floquet system matrix A(t) along the orbit (per wingbeat;
    central differences of step ``eps`` in the non-dimensional state).

    At each of the N phases the wings are placed once and the body is set to the orbit's
    state with one of u, w, q, theta moved by +-eps (one ``mj_forward`` each); on a refined
    step grid the nodes are the starts of every MuJoCo step of one period (the substeps
    around the flips included, where A(t) holds the rotational switch), weighted by
    :func:`sectioned_trapezoid_weights`. The
    arithmetic is :func:`vector_field`'s and
    :func:`~mjhover.numerics.differences.central_quotient`'s, written out for the planar
    body's three joints (x, z, pitch: ``bodystate.set_body_state``), with the quotients
    summed phase by phase in order.
    """
    eps = require_positive("eps", eps)
    sim = orbit.sim
    if sim.body != "planar":
        raise ParameterError(f"orbit: the averaged A(t) is computed on the planar model, got "
                             f"a {sim.body} one")
    with sim.scratch() as d:
        return _along_orbit_on(orbit, d, eps)


def sectioned_trapezoid_weights(times: np.ndarray, period: float) -> np.ndarray:
    """Weights of the cycle mean over periodic nodes ``times`` (ms, increasing, from 0) that
    are uniform in sections of different spacing (a refined step grid's): the trapezoidal
    rule, plus at each node where the spacing changes from h1 to h2 the Euler-Maclaurin term
    -(h1^2 - h2^2) f' / 12 that the sections' rules no longer cancel, with f' from the node and
    its two neighbours (second order). Without it the rule is second order at each edge;
    with it the edges err at fourth order."""
    spans = np.diff(np.append(times, period))          # h after each node
    before = np.roll(spans, 1)                         # h before it
    weights = 0.5 * (spans + before)
    n = len(times)
    for j in np.flatnonzero(~np.isclose(before, spans, rtol=1e-9, atol=0.0)):
        h1, h2 = before[j], spans[j]
        term = (h1 * h1 - h2 * h2) / 12.0 / (h1 * h2 * (h1 + h2))   # times the f' stencil
        weights[(j + 1) % n] -= term * h1 * h1
        weights[(j - 1) % n] += term * h2 * h2
        weights[j] += term * (h1 * h1 - h2 * h2)
    return weights / period


def _refined_nodes(orbit: OrbitResult, d: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    """The orbit's time and recorded state (``period_run.names``) at the start of every
    MuJoCo step of one period flown on its refined step grid."""
    sim = orbit.sim
    sim.reset(orbit.state, time=0.0, data=d)
    names = orbit.period_run.names
    times, rows = [], []
    with REGISTRY.installed():
        for model, nstep, _ in sim.plan(0.0, sim.steps_per_wingbeat):
            for _ in range(nstep):
                state = sim.state(d)
                times.append(d.time)
                rows.append([state[name] for name in names])
                mujoco.mj_step(model, d)
    return np.array(times), np.array(rows)


def _body_accelerations(sim: Simulator, d: mujoco.MjData, times, qpos: np.ndarray,
                        qvel: np.ndarray, air: np.ndarray | None = None
                        ) -> tuple[np.ndarray, np.ndarray | None]:
    """The planar body's (x, z, pitch) accelerations (simulation units) of ``mj_forward`` at
    each phase ``times[k]`` (ms) and probe ``p``: the wings placed on the kinematics in ``d``
    at that time, the body at ``qpos[k, p]``, ``qvel[k, p]`` (x, z, pitch), and with
    air-load states (``air``: their values per phase and probe, the order of
    ``sim.aero_states``) their rates too (else None). One threaded ``mujoco.batch`` forward
    where the callbacks dispatch natively (each probe's state is the whole of what mj_forward
    reads: the model has no constraints and no activations but the air-load states', a test
    checks it against the loop), else a loop on ``d``."""
    m = sim.model
    n, probes = qpos.shape[:2]
    reading, writing = sim.air_reading, sim.air_writing
    air_dot = None if air is None else np.empty(air.shape)
    placed_qpos, placed_qvel = np.empty((n, m.nq)), np.empty((n, m.nv))
    for k, t in enumerate(times):   # once per phase: the body's state moves the body only
        sim.place_wings(t, data=d)
        placed_qpos[k], placed_qvel[k] = d.qpos, d.qvel
    qacc = np.empty_like(qvel)
    with REGISTRY.installed():
        if not REGISTRY.dispatches_natively():
            for k, t in enumerate(times):
                d.time = t
                d.qpos[:], d.qvel[:] = placed_qpos[k], placed_qvel[k]
                for p in range(probes):
                    d.qpos[:3] = qpos[k, p]
                    d.qvel[:3] = qvel[k, p]
                    if air is not None:
                        d.act[:] = writing @ air[k, p]
                    mujoco.mj_forward(m, d)
                    qacc[k, p] = d.qacc[:3]
                    if air_dot is not None:
                        air_dot[k, p] = reading @ d.act_dot
            return qacc, air_dot
        batch = mujoco.batch.Batch(m, nsim=n * probes, nthread=threads())
        batch.set_models(m)   # the registered model: the compiled callbacks key on it
        accelerations = batch.bind("qacc")   # outputs are copied only into bound fields
        rates = None if air is None else batch.bind("act_dot")
        full_qpos = np.repeat(placed_qpos[:, None], probes, axis=1)
        full_qvel = np.repeat(placed_qvel[:, None], probes, axis=1)
        full_qpos[..., :3], full_qvel[..., :3] = qpos, qvel
        batch.bind("qpos")[:] = full_qpos.reshape(n * probes, m.nq)
        batch.bind("qvel")[:] = full_qvel.reshape(n * probes, m.nv)
        batch.bind("time")[:] = np.repeat(np.asarray(times, dtype=float), probes)
        batch.bind("userdata")[:] = d.userdata
        if air is not None:
            batch.bind("act")[:] = air.reshape(n * probes, -1) @ writing.T
        batch.forward()
        qacc[:] = np.asarray(accelerations)[:, :3].reshape(n, probes, 3)
        if air_dot is not None:
            air_dot[:] = (np.asarray(rates) @ reading.T).reshape(air.shape)
    return qacc, air_dot


def _along_orbit_on(orbit: OrbitResult, d: mujoco.MjData, eps: float) -> np.ndarray:
    sim = orbit.sim
    sim.set_kinematics(orbit.kinematics, data=d)
    names = orbit.period_run.names
    weights = None
    if sim.fine_model is None:
        n = sim.steps_per_wingbeat
        rows = orbit.period_run.samples[:n]
        times = [k * sim.period / n for k in range(n)]
    else:
        times, rows = _refined_nodes(orbit, d)
        n = len(times)
        weights = sectioned_trapezoid_weights(np.asarray(times), sim.period)
    variables = LONGITUDINAL + sim.aero_states   # the air-load states after theta
    scales = state_scales(sim.spec, variables)
    nvar = len(variables)
    # the probes of phase k, in the order they are flown: u+, u-, w+, w-, q+, q-, th+, th-
    # (then each air-load state's + and -)
    base = rows[:, [names.index(v) for v in variables]]
    state = np.repeat(base[:, None, :], 2 * nvar, axis=1)   # (phase, probe, u w q theta ..)
    for j in range(nvar):
        offset = eps * scales[j]
        state[:, 2 * j, j] = base[:, j] + offset
        state[:, 2 * j + 1, j] = base[:, j] - offset
    u, w, q, th = (state[..., i] for i in range(len(LONGITUDINAL)))
    air = state[..., len(LONGITUDINAL):] if sim.aero_states else None
    cos, sin = np.empty_like(th), np.empty_like(th)
    turned = 2 * LONGITUDINAL.index("theta")   # the probes th+ and th-; the others: the orbit's
    for k in range(n):   # scalar np.cos and np.sin, as bodystate.set_body_state takes them
        orbit_theta = float(base[k, LONGITUDINAL.index("theta")])
        cos[k], sin[k] = np.cos(orbit_theta), np.sin(orbit_theta)
        for p in (turned, turned + 1):
            cos[k, p], sin[k, p] = np.cos(float(th[k, p])), np.sin(float(th[k, p]))
    vx, vz = planar_frame_change(u, w, cos, sin)   # the planar joints' velocities
    xz = rows[:, [names.index("x"), names.index("z")]]
    qpos = np.concatenate([np.repeat(xz[:, None, :], 2 * nvar, axis=1), th[..., None]], axis=2)
    qvel = np.stack([vx, vz, q], axis=2)
    qacc, air_rates = _body_accelerations(sim, d, times, qpos, qvel, air)
    ax, az, aq = qacc[..., 0], qacc[..., 1], qacc[..., 2]
    ub, wb = planar_frame_change(vx, vz, cos, sin)   # bodystate.body_state's u and w
    a_forward, a_down = planar_frame_change(ax, az, cos, sin)
    rates = np.stack([a_forward - q * wb, a_down + q * ub, aq, q], axis=2)
    if air_rates is not None:
        rates = np.concatenate([rates, air_rates], axis=2)
    vectors = rates * sim.period / scales   # (phase, probe, d(u+ w+ q+ theta ..)/dt+)
    two_h = 2 * np.broadcast_to(np.asarray(eps, dtype=float), (nvar,))[:, None]
    total = np.zeros((nvar, nvar))
    for k in range(n):   # central_quotient, summed phase by phase in order
        quotient = ((vectors[k, 0::2] - vectors[k, 1::2]) / two_h).T
        total += quotient if weights is None else weights[k] * quotient
    return total / n if weights is None else total
