"""Prescribed wing kinematics, pure maths with exact derivatives.

The kinematics: docs/reference-model.md#1-wing-kinematics.

Angles in rad, time in ms (the package's unit system, see :mod:`mjhover.core.units`).

* Stroke angle, in the stroke plane, positive forward: ``phi = phi_bar - (Phi/2) cos(2 pi t/T)``
  so the downstroke (first half of the period) moves forward.
* Deviation: none (the hinge exists and is held at 0).
* Pitch ``eta``: the angle of the chord (leading-edge direction) from the stroke direction of
  the downstroke, rotating towards the upper surface normal. It is ``alpha_d`` in mid
  downstroke and ``pi - alpha_u`` in mid upstroke; around each reversal it flips with a
  raised-cosine rate over ``rotation_fraction`` of the period, centred ``rotation_timing``
  periods after the reversal.

The wing frame relative to the body is ``R_y(beta) R_stroke(phi) R_dev(0) R_pitch(eta)``. The
joint axes are mirror images for the two wings (left: -z, +x, -y; right: +z, -x, -y), so both
wings have the same joint angles when they flap symmetrically.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields, replace

import numpy as np

from mjhover.spec import InsectSpec

TWO_PI = 2.0 * np.pi

# Joint axes of (stroke, deviation, pitch) in the root frame, per wing.
JOINT_AXES = {
    "left": np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]),
    "right": np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]),
}
SPAN_SIGN = {"left": 1, "right": -1}
SIDES = ("left", "right")


@dataclass(frozen=True)
class WingKinematics:
    """Kinematic parameters of one wing (angles in rad)."""

    stroke_amplitude: float
    mean_stroke: float
    alpha_down: float
    alpha_up: float
    rotation_fraction: float = 0.25
    rotation_timing: float = 0.0

    def to_array(self) -> np.ndarray:
        """The parameters in field order (``astuple`` would deep-copy each float)."""
        return np.array([getattr(self, name) for name in FIELD_NAMES], dtype=float)

    @classmethod
    def from_array(cls, values: np.ndarray) -> WingKinematics:
        return cls(*(float(v) for v in values))

    def with_changes(self, **changes: float) -> WingKinematics:
        return replace(self, **changes)


FIELD_NAMES = tuple(f.name for f in fields(WingKinematics))
N_PARAMS = len(FIELD_NAMES)


def spec_kinematics(spec: InsectSpec) -> WingKinematics:
    """The spec's kinematics (its alpha and phi_bar are the trim's initial guesses)."""
    k = spec.kinematics
    return WingKinematics(
        stroke_amplitude=np.radians(k.stroke_amplitude_deg),
        mean_stroke=np.radians(k.mean_stroke_angle_deg),
        alpha_down=np.radians(k.alpha_down_deg),
        alpha_up=np.radians(k.alpha_up_deg),
        rotation_fraction=k.rotation_fraction,
        rotation_timing=k.rotation_timing,
    )
JointState = tuple[np.ndarray, np.ndarray, np.ndarray]   # angles, rates, accelerations (3,)
WingMotion = tuple[np.ndarray, np.ndarray, np.ndarray]   # R (3, 3), omega (3,), omega_dot (3,)

# Layout of the kinematic state in MjData.userdata: the parameters in force before a switch
# (left, right), those after it (left, right), and the switch time. Between t_switch and
# t_switch + T the joint angles blend from the old to the new kinematics with the smooth ramp
# b = tau - sin(2 pi tau) / (2 pi), tau = (t - t_switch) / T, whose rate and acceleration
# vanish at both ends: a parameter change never makes a wing angle, rate or acceleration jump.
OLD, NEW, SWITCH = 0, 2 * N_PARAMS, 4 * N_PARAMS
USERDATA_SIZE = 4 * N_PARAMS + 1
NO_SWITCH = -1e300


def pack_userdata(old: tuple[WingKinematics, WingKinematics],
                  new: tuple[WingKinematics, WingKinematics] | None = None,
                  t_switch: float = NO_SWITCH) -> np.ndarray:
    """A userdata row: (left, right) kinematics before and after a switch at ``t_switch``."""
    new = old if new is None else new
    return np.concatenate([old[0].to_array(), old[1].to_array(), new[0].to_array(),
                           new[1].to_array(), [t_switch]])


def unpack_userdata(userdata: np.ndarray) -> tuple[tuple[WingKinematics, WingKinematics],
                                                   tuple[WingKinematics, WingKinematics], float]:
    """Inverse of :func:`pack_userdata`: ((old left, old right), (new left, new right), t)."""
    def pair(block: int) -> tuple[WingKinematics, WingKinematics]:
        return (WingKinematics.from_array(userdata[block:block + N_PARAMS]),
                WingKinematics.from_array(userdata[block + N_PARAMS:block + 2 * N_PARAMS]))

    return pair(OLD), pair(NEW), float(userdata[SWITCH])


def side_offset(side: str) -> int:
    return 0 if side == "left" else N_PARAMS


def blend_weight(t: float, t_switch: float, period: float) -> tuple[float, float, float]:
    """The ramp b(t) from 0 to 1 over one period after ``t_switch``, and its derivatives."""
    tau = (t - t_switch) / period
    c, s = math.cos(TWO_PI * tau), math.sin(TWO_PI * tau)
    return tau - s / TWO_PI, (1 - c) / period, TWO_PI * s / period**2


@functools.lru_cache(maxsize=256)
def _kinematics_of(raw: bytes) -> WingKinematics:
    """The WingKinematics of one userdata block's bytes (:meth:`WingKinematics.from_array`,
    kept: the callbacks and the analyses read the same few blocks at every step)."""
    return WingKinematics.from_array(np.frombuffer(raw))


def joint_state(userdata: np.ndarray, side: str, t: float, period: float) -> JointState:
    """(angles, rates, accelerations) of one wing's joints at t from the userdata layout."""
    off = side_offset(side)
    t_switch = float(userdata[SWITCH])
    new = _kinematics_of(userdata[NEW + off:NEW + off + N_PARAMS].tobytes())
    if t >= t_switch + period:
        return joint_angles(new, t, period)
    old = _kinematics_of(userdata[OLD + off:OLD + off + N_PARAMS].tobytes())
    if t < t_switch:
        return joint_angles(old, t, period)
    b, bd, bdd = blend_weight(t, t_switch, period)
    qo, qdo, qddo = joint_angles(old, t, period)
    qn, qdn, qddn = joint_angles(new, t, period)
    dq, dqd = qn - qo, qdn - qdo
    return (qo + b * dq, qdo + b * dqd + bd * dq,
            qddo + b * (qddn - qddo) + 2 * bd * dqd + bdd * dq)


def stroke_angle(k: WingKinematics, t: float, period: float) -> tuple[float, float, float]:
    """Stroke angle phi and its first two time derivatives at time t (ms)."""
    w = TWO_PI / period
    half = 0.5 * k.stroke_amplitude
    c, s = math.cos(w * t), math.sin(w * t)
    return k.mean_stroke - half * c, half * w * s, half * w * w * c


def pitch_angle(k: WingKinematics, t: float, period: float) -> tuple[float, float, float]:
    """Pitch angle eta and its first two time derivatives (raised-cosine flips)."""
    d = k.rotation_fraction
    eta_down, eta_up = k.alpha_down, math.pi - k.alpha_up
    # phase relative to the pronation flip centre (up -> down), wrapped to [-0.5, 0.5)
    u = (t / period - k.rotation_timing + 0.5) % 1.0 - 0.5
    if abs(u) < 0.5 * d:                      # pronation
        s, start, change = (u + 0.5 * d) / d, eta_up, eta_down - eta_up
    elif abs(u) > 0.5 - 0.5 * d:              # supination, centred at u = +-0.5
        s = (u - (0.5 - 0.5 * d) if u > 0 else u + 0.5 + 0.5 * d) / d
        start, change = eta_down, eta_up - eta_down
    else:
        return (eta_down if u > 0 else eta_up), 0.0, 0.0
    tau = d * period
    return (start + change * (s - math.sin(TWO_PI * s) / TWO_PI),
            change * (1 - math.cos(TWO_PI * s)) / tau,
            change * TWO_PI * math.sin(TWO_PI * s) / tau**2)


def joint_angles(k: WingKinematics, t: float, period: float) -> JointState:
    """(stroke, deviation, pitch) angles, rates and accelerations at time t, each (3,)."""
    phi = stroke_angle(k, t, period)
    eta = pitch_angle(k, t, period)
    return (np.array([phi[0], 0.0, eta[0]]), np.array([phi[1], 0.0, eta[1]]),
            np.array([phi[2], 0.0, eta[2]]))


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (numpy's np.cross is slow on small arrays)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix about a unit axis (right-handed)."""
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    C = 1 - c
    return np.array([
        [c + x * x * C, x * y * C - z * s, x * z * C + y * s],
        [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
        [z * x * C - y * s, z * y * C + x * s, c + z * z * C],
    ])


def stroke_plane_rotation(stroke_plane_angle: float) -> np.ndarray:
    """Root frame in body axes: the stroke plane tilted by beta about +y (forward-down)."""
    return axis_rotation(np.array([0.0, 1.0, 0.0]), stroke_plane_angle)


def wing_motion(k: WingKinematics, t: float, period: float, side: str,
                stroke_plane_angle: float = 0.0) -> WingMotion:
    """Wing orientation, angular velocity and angular acceleration relative to the body.

    Returns ``(R, omega, omega_dot)`` with R mapping wing-frame vectors to body axes and the
    rates in body axes (rad/ms, rad/ms^2).
    """
    return joint_motion(*joint_angles(k, float(t), period), side, stroke_plane_angle)


def joint_motion(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, side: str,
                 stroke_plane_angle: float = 0.0) -> WingMotion:
    """:func:`wing_motion` from given joint angles, rates and accelerations."""
    axes = JOINT_AXES[side]
    R = stroke_plane_rotation(stroke_plane_angle)
    omega = np.zeros(3)
    omega_dot = np.zeros(3)
    for i in range(3):
        a = R @ axes[i]
        # d/dt (qd_i a) where a rotates with the frames before joint i
        omega_dot = omega_dot + qdd[i] * a + qd[i] * cross(omega, a)
        omega = omega + qd[i] * a
        R = R @ axis_rotation(axes[i], q[i])
    return R, omega, omega_dot
