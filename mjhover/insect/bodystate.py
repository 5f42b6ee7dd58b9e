"""Sun's body-state convention: state names, reference scales, and qpos/qvel conversions.

The one home of the convention (docs/equations.md#5-body-state-and-frames). Units mm, mg, ms
(:mod:`mjhover.core.units`). MuJoCo frames: world x forward, y left, z up; the body frame
coincides with the world at the reference attitude. Sun's convention, used for every reported
body state: ``u`` forward and ``w`` *downward* velocity of the body's centre of mass (wings
excluded) in body axes, ``q`` nose-up pitch rate, ``theta`` nose-up pitch angle from the
reference attitude; in 6 DoF also ``v`` (to the right), roll rate ``p``, yaw rate ``r``, roll
angle ``phi`` and heading ``psi`` (aerospace Z-Y-X angles, z down); positions ``x``, ``y``,
``z`` in the world (mm).

Non-dimensional units (Sun's): velocities in the reference velocity U = 2 Phi n r2, rates
times the wingbeat period T, angles in rad, positions in U T; the air-load states: the
inflow in U, the Wagner lag's circulations in c_bar U (c_bar the mean chord).

The body's joints come first in every mjhover model: planar ``x``, ``z`` slides and a
``pitch`` hinge (qpos[:3]), or a free joint (qpos[:7]).
"""

from __future__ import annotations

import mujoco
import numpy as np

from mjhover.core.errors import ParameterError, require_finite
from mjhover.insect.model import BodyJoints
from mjhover.insect.resolved import resolve
from mjhover.spec import InsectSpec

LONGITUDINAL = ("u", "w", "q", "theta")
LATERAL = ("v", "p", "r", "phi")
REDUCED = {"planar": LONGITUDINAL, "free": LONGITUDINAL + LATERAL}
"""The reduced state of the Floquet analysis: the body state without its symmetry
coordinates (positions; heading in 6 DoF)."""
POSITIONS = {"planar": ("x", "z"), "free": ("x", "y", "z", "psi")}
INFLOW = "inflow"
"""The momentum inflow's state (``aero.inflow``, docs/stateful-aero.md): the mean induced
velocity through the stroke-plane disc, mm/ms, non-dimensional in U like the velocities. An
air-load state, not the body's: the Floquet coordinates hold it after the reduced state."""
LAG_SYMMETRIC = ("lag_slow", "lag_fast")
"""The Wagner lag's states (``aero.circulation``, docs/stateful-aero.md section 7), mm^2/ms,
non-dimensional in c_bar U: the mean of the two wings' slow and fast term. The planar model
carries these; in 6 DoF :data:`LAG_ANTISYMMETRIC` joins them."""
LAG_ANTISYMMETRIC = ("lag_slow_asym", "lag_fast_asym")
"""Half the left wing's term less the right's (0 in symmetric flight): lateral states."""
LAG_STATES = {"planar": LAG_SYMMETRIC, "free": LAG_SYMMETRIC + LAG_ANTISYMMETRIC}
VELOCITIES = ("u", "w", "v", INFLOW)
RATES = ("q", "p", "r")
LENGTHS = ("x", "y", "z")
ALL_STATES = ("u", "w", "q", "theta", "x", "z", "v", "p", "r", "phi", "y", "psi")
FLIP = np.diag([1.0, -1.0, -1.0])   # MuJoCo axes (y left, z up) <-> Sun's (y right, z down)


def state_scales(spec: InsectSpec, names: tuple[str, ...]) -> np.ndarray:
    """Simulation-unit size of one non-dimensional unit of each named state."""
    insect = resolve(spec)
    U, T = insect.reference_velocity, insect.period_ms
    circulation = spec.wing.mean_chord_mm * U
    return np.array([U if n in VELOCITIES else 1 / T if n in RATES else U * T if n in LENGTHS
                     else circulation if n in LAG_STATES["free"] else 1.0 for n in names])


def nondimensional(state: dict[str, float], names: tuple[str, ...],
                   scales: np.ndarray) -> np.ndarray:
    """A body-state dict (simulation units) as a non-dimensional vector over ``names``."""
    return np.array([state[n] for n in names]) / scales


def perturbation(spec: InsectSpec, body: BodyJoints, nondim: dict[str, float],
                 air_states: tuple[str, ...] = ()) -> dict[str, float]:
    """A perturbation of the reduced state (and of the model's ``air_states``, if given) in
    Sun's non-dimensional units, in simulation units.

    Raises :class:`~mjhover.core.errors.ParameterError` for a state the body does not have, or a
    value that is not finite.
    """
    allowed = REDUCED[body] + tuple(air_states)
    out = {}
    for key, value in nondim.items():
        if key not in allowed:
            raise ParameterError(f"perturb: unknown state {key!r} for a {body} body; "
                                 f"allowed {', '.join(allowed)}")
        try:
            value = require_finite("perturb", value)
        except ParameterError:
            raise ParameterError(f"perturb: {key} must be a finite number, got {value!r}") \
                from None
        out[key] = value * float(state_scales(spec, (key,))[0])
    return out


def planar_frame_change(a: float | np.ndarray, b: float | np.ndarray,
                        cos_theta: float | np.ndarray, sin_theta: float | np.ndarray
                        ) -> tuple[float | np.ndarray, float | np.ndarray]:
    """(a cos + b sin, a sin - b cos): a vector of the planar body from Sun's body axes
    (forward, down) to the joints' world axes (x forward, z up) at pitch theta, or back (the
    map is its own inverse). Scalars or arrays alike; the one place these products are written,
    so that every caller rounds them the same way."""
    return a * cos_theta + b * sin_theta, a * sin_theta - b * cos_theta


def set_body_state(d: mujoco.MjData, body: BodyJoints, state: dict[str, float]) -> None:
    """Write the body's qpos and qvel from Sun-convention values (missing keys are zero)."""
    g = {k: float(state.get(k, 0.0)) for k in ALL_STATES}
    if body == "planar":
        th = g["theta"]
        d.qpos[:3] = [g["x"], g["z"], th]
        d.qvel[:3] = [*planar_frame_change(g["u"], g["w"], np.cos(th), np.sin(th)), g["q"]]
        return
    rot_sun = euler_to_matrix(g["phi"], g["theta"], g["psi"])
    rot = FLIP @ rot_sun @ FLIP
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rot.ravel())
    d.qpos[:7] = [g["x"], g["y"], g["z"], *quat]
    v_body = FLIP @ np.array([g["u"], g["v"], g["w"]])
    d.qvel[:6] = [*(rot @ v_body), *(FLIP @ np.array([g["p"], g["q"], g["r"]]))]


def body_state(d: mujoco.MjData, body: BodyJoints) -> dict[str, float]:
    """The body state in Sun's convention, with positions (mm) and heading."""
    if body == "planar":
        x, z, th = d.qpos[:3]
        vx, vz, qd = d.qvel[:3]
        u, w = planar_frame_change(vx, vz, np.cos(th), np.sin(th))
        return {"u": u, "w": w, "q": qd, "theta": th, "x": x, "z": z}
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, d.qpos[3:7])
    rot = rot.reshape(3, 3)
    phi, theta, psi = matrix_to_euler(FLIP @ rot @ FLIP)
    u, v, w = FLIP @ (rot.T @ d.qvel[:3])
    p, q, r = FLIP @ d.qvel[3:6]
    return {"u": u, "w": w, "q": q, "theta": theta, "v": v, "p": p, "r": r, "phi": phi,
            "x": d.qpos[0], "y": d.qpos[1], "z": d.qpos[2], "psi": psi}


def pitch_series(body: BodyJoints, qpos: np.ndarray) -> np.ndarray:
    """Sun's nose-up pitch angle theta for rows of qpos."""
    if body == "planar":
        return qpos[:, 2]
    w, x, y, z = qpos[:, 3], qpos[:, 4], qpos[:, 5], qpos[:, 6]
    return np.arcsin(np.clip(2 * (x * z - w * y), -1.0, 1.0))


def euler_to_matrix(phi: float, theta: float, psi: float) -> np.ndarray:
    """Body-to-world rotation from Z-Y-X (yaw psi, pitch theta, roll phi) angles."""
    cf, sf, ct, st, cp, sp = (np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta),
                              np.cos(psi), np.sin(psi))
    return np.array([
        [ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
        [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
        [-st, sf * ct, cf * ct],
    ])


def matrix_to_euler(rot: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`euler_to_matrix`: (phi, theta, psi)."""
    theta = -np.arcsin(np.clip(rot[2, 0], -1.0, 1.0))
    return float(np.arctan2(rot[2, 1], rot[2, 2])), float(theta), float(
        np.arctan2(rot[1, 0], rot[0, 0]))
