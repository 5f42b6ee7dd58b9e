"""Quasi-steady blade-element aerodynamics: pure array maths.

The model: docs/reference-model.md#2-quasi-steady-aerodynamics.

Nothing here touches MuJoCo; :mod:`mjhover.physics.handler` feeds it the simulated wing motion.
Units: mm, mg, ms (forces in mN). Frames: the *wing frame* of :mod:`mjhover.insect.planform`
(x chord towards the leading edge, y span, z upper normal, origin at the root on the pitch
axis). Each wing function takes the wing's motion in some frame F (world for the translational
and rotational terms, body for the added mass) and returns the force and the moment about the
wing root in that same frame F.

Per strip (centre radius r, width dr, chord c):

* velocity of the strip's point on the pitch axis, spanwise component removed: ``v``;
  chordwise ``v_c = v . x``, normal ``v_n = v . z``; angle of attack
  ``alpha = atan2(|v_n|, |v_c|)`` in [0, pi/2];
* lift ``0.5 rho |v|^2 C_L(alpha) c dr`` normal to v (in the x-z plane), with the direction
  sign ``sign(cos a) sign(sin a)`` regularised as ``tanh(./eps_lift)``;
* drag ``0.5 rho |v|^2 C_D(alpha) c dr`` along -v;
  (C_L and C_D are the measured set's, times the spec's ``lift_scale`` and ``drag_scale``)
* rotational force ``C_rot rho |v| alpha_dot c^2 dr`` along z, ``C_rot = pi (3/4 - x0)``
  times the spec's ``rotational_scale``,
  ``alpha_dot = -omega . y`` (rotation of the chord towards the upper normal), its sign
  switch on ``v_c`` regularised as ``tanh(v_c / eps_rot)``;
  these act at the centre of pressure ``x_cp`` behind the leading edge;
* added mass ``m_a = (pi/4) rho c^2 dr`` at the half chord, impulse form
  ``F = -d/dt (m_a V_n n)``. In the reference model V_n, n and their rates come from the
  prescribed wing motion relative to the body (the body's own velocity and acceleration are
  neglected in this term), so it is a periodic force fixed to the body frame.

Left out: wake capture, induced downwash beyond the measured coefficients, wing-wing and
wing-body interaction, wing flexibility and body drag.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mjhover.core.units import KG_PER_M3_TO_MG_PER_MM3
from mjhover.insect.planform import Planform
from mjhover.insect.resolved import resolve
from mjhover.spec import InsectSpec

# Berman & Wang 2007 sets: (C_T, C_D0, C_D90)
BERMAN_WANG = {
    "berman_wang_hawkmoth": (1.678, 0.07, 3.06),
    "berman_wang_bumblebee": (1.341, 0.0, 2.93),
    "berman_wang_fruitfly": (1.833, 0.21, 3.35),
}


def force_coefficients(coefficients: str, alpha: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Translational (C_L, C_D) at angle of attack ``alpha`` (rad, in [0, pi/2])."""
    if coefficients == "dickinson1999":
        a = np.degrees(alpha)
        c_lift = 0.225 + 1.58 * np.sin(np.radians(2.13 * a - 7.20))
        c_drag = 1.92 - 1.55 * np.cos(np.radians(2.04 * a - 9.82))
        return c_lift, c_drag
    c_t, c_d0, c_d90 = BERMAN_WANG[coefficients]
    return c_t * np.sin(2 * alpha), c_d0 * np.cos(alpha) ** 2 + c_d90 * np.sin(alpha) ** 2


@dataclass(frozen=True)
class AeroModel:
    """Everything the aerodynamics needs about one wing, in mm, mg, ms."""

    span_y: np.ndarray          # (N,) wing-frame y of each strip centre (sign = side)
    chord: np.ndarray           # (N,) strip chord
    width: float                # strip width dr
    x_cp: np.ndarray            # (N,) wing-frame x of the centre of pressure
    x_half_chord: np.ndarray    # (N,) wing-frame x of the half chord
    rho: float                  # air density, mg/mm^3
    coefficients: str
    lift_scale: float           # factor on C_L (1: the measured set)
    drag_scale: float           # factor on C_D
    rotational_force: bool
    c_rot: float                # pi (3/4 - x0), times the spec's rotational_scale
    eps_lift: float             # tanh width on cos/sin of alpha
    eps_rot_velocity: float     # tanh width on v_c, mm/ms
    added_mass: bool
    # the Wagner lag's reference section (aero.circulation, docs/stateful-aero.md section 7)
    reference_y: float          # wing-frame y of the reference section (r_2, signed; 0: none)
    mean_chord: float           # its chord c_bar (a strip's share of the deficit: c / c_bar)


def aero_model(spec: InsectSpec, planform_: Planform, span_sign: int) -> AeroModel:
    """The aerodynamics of one wing (``span_sign`` +1 left, -1 right) from its spec."""
    a = spec.aero
    x0 = spec.wing.pitch_axis_chord
    c = planform_.chord_mm
    lag = resolve(spec).circulation
    return AeroModel(
        span_y=span_sign * planform_.radius_mm,
        chord=c,
        width=planform_.width_mm,
        x_cp=(x0 - a.centre_of_pressure_chord) * c,
        x_half_chord=(x0 - 0.5) * c,
        rho=a.air_density_kg_m3 * KG_PER_M3_TO_MG_PER_MM3,
        coefficients=a.coefficients,
        lift_scale=a.lift_scale,
        drag_scale=a.drag_scale,
        rotational_force=a.rotational_force,
        c_rot=np.pi * (0.75 - x0) * a.rotational_scale,
        eps_lift=a.lift_sign_eps,
        eps_rot_velocity=a.rotation_sign_eps_over_U * resolve(spec).reference_velocity,
        added_mass=a.added_mass == "body_fixed",
        reference_y=0.0 if lag is None else span_sign * lag.reference_radius_mm,
        mean_chord=spec.wing.mean_chord_mm,
    )


def strip_forces(model: AeroModel, v_origin: np.ndarray,
                 omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Translational + rotational force of each strip, wing frame.

    ``v_origin`` and ``omega``: velocity of the wing root and angular velocity of the wing
    through still air, in wing-frame components. Returns ``(fx, fz)``, each (N,), acting at
    ``(x_cp, span_y, 0)``; the spanwise force is zero by construction.
    """
    y = model.span_y
    v_c = v_origin[0] - omega[2] * y
    v_n = v_origin[2] + omega[0] * y
    speed = np.hypot(v_c, v_n)
    safe = np.where(speed > 0, speed, 1.0)
    alpha = np.arctan2(np.abs(v_n), np.abs(v_c))
    c_lift, c_drag = force_coefficients(model.coefficients, alpha)
    c_lift, c_drag = c_lift * model.lift_scale, c_drag * model.drag_scale
    sign = np.tanh(v_c / (safe * model.eps_lift)) * np.tanh(v_n / (safe * model.eps_lift))
    q_area = 0.5 * model.rho * model.chord * model.width * speed   # times |v| below
    fx = q_area * (c_lift * sign * v_n - c_drag * v_c)
    fz = q_area * (-c_lift * sign * v_c - c_drag * v_n)
    if model.rotational_force:
        alpha_dot = -omega[1]
        f_rot = (model.c_rot * model.rho * speed * alpha_dot * model.chord**2 * model.width
                 * np.tanh(v_c / model.eps_rot_velocity))
        fz = fz + f_rot
    return fx, fz


def quasi_steady_wrench(model: AeroModel, rotation: np.ndarray, v_origin: np.ndarray,
                        omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Translational and rotational aerodynamic force and moment about the root of one wing.

    ``rotation`` maps wing-frame vectors to frame F; ``v_origin`` (root velocity) and
    ``omega`` are given in F. Returns force (mN) and moment about the root (mN mm), in F.
    """
    fx, fz = strip_forces(model, rotation.T @ v_origin, rotation.T @ omega)
    y, x = model.span_y, model.x_cp
    force_w = np.array([fx.sum(), 0.0, fz.sum()])
    torque_w = np.array([np.dot(y, fz), -np.dot(x, fz), -np.dot(y, fx)])
    return rotation @ force_w, rotation @ torque_w


def section_circulation(model: AeroModel, v_origin: np.ndarray,
                        omega: np.ndarray) -> tuple[float, float]:
    """The quasi-steady bound circulation (mm^2/ms) of the wing's reference section and its
    speed (mm/ms), for the root velocity and angular velocity in wing-frame components: the
    strips' formulas at y = r_2 with the chord c_bar, 1/2 c |v| C_L(alpha) times the lift's
    direction switch, signed so that the lift is rho Gamma (v_n, -v_c) per unit span."""
    y = model.reference_y
    v_c = float(v_origin[0] - omega[2] * y)
    v_n = float(v_origin[2] + omega[0] * y)
    speed = float(np.hypot(v_c, v_n))
    if speed == 0:
        return 0.0, 0.0
    alpha = np.arctan2(abs(v_n), abs(v_c))
    c_lift = float(force_coefficients(model.coefficients, alpha)[0]) * model.lift_scale
    sign = np.tanh(v_c / (speed * model.eps_lift)) * np.tanh(v_n / (speed * model.eps_lift))
    return 0.5 * model.mean_chord * speed * c_lift * float(sign), speed


def lag_inputs(model: AeroModel, rotation: np.ndarray, v_air: np.ndarray,
               omega_air: np.ndarray, v_wing: np.ndarray,
               omega_wing: np.ndarray) -> tuple[float, float]:
    """(dGamma, |V|) of the Wagner lag (docs/stateful-aero.md section 7): the reference
    section's circulation through the air (root velocity ``v_air``, angular velocity
    ``omega_air``) less that of the wing's motion relative to the body alone (``v_wing``,
    ``omega_wing``), mm^2/ms, and the section's speed through the air, mm/ms. ``rotation``
    maps wing-frame vectors to the frame F of the four vectors."""
    gamma_air, speed = section_circulation(model, rotation.T @ v_air, rotation.T @ omega_air)
    gamma_wing, _ = section_circulation(model, rotation.T @ v_wing, rotation.T @ omega_wing)
    return gamma_air - gamma_wing, speed


def deficit_wrench(model: AeroModel, rotation: np.ndarray, v_origin: np.ndarray,
                   omega: np.ndarray, deficit: float) -> tuple[np.ndarray, np.ndarray]:
    """The Kutta-Joukowski force and moment about the root of a circulation deficit D
    (mm^2/ms) spread over the strips in proportion to their chords: each strip gains
    rho dr (D c / c_bar) (v_n, -v_c) in the wing's x-z plane, at its centre of pressure.
    Frames as :func:`quasi_steady_wrench`."""
    v, w = rotation.T @ v_origin, rotation.T @ omega
    y, x = model.span_y, model.x_cp
    v_c = v[0] - w[2] * y
    v_n = v[2] + w[0] * y
    k = model.rho * model.width * deficit * (model.chord / model.mean_chord)
    fx, fz = k * v_n, -k * v_c
    force_w = np.array([fx.sum(), 0.0, fz.sum()])
    torque_w = np.array([np.dot(y, fz), -np.dot(x, fz), -np.dot(y, fx)])
    return rotation @ force_w, rotation @ torque_w


def added_mass_wrench(model: AeroModel, rotation: np.ndarray, omega: np.ndarray,
                      omega_dot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Impulse-form added-mass force and moment about the root, F = -d/dt (m_a V_n n).

    Inputs are the wing's orientation, angular velocity and angular acceleration relative to
    a frame F in which the root is fixed (the body, in the reference model); output in F.
    Worked in the wing frame, where the half-chord point p = (x, y, 0) and the normal z are
    fixed: V_n = w_x y - w_y x, dV_n/dt = wd_x y - wd_y x and dn/dt = w x z = (w_y, -w_x, 0),
    with w and wd the angular velocity and acceleration in wing-frame components.
    """
    if not model.added_mass:
        return np.zeros(3), np.zeros(3)
    w = rotation.T @ omega
    wd = rotation.T @ omega_dot
    x, y = model.x_half_chord, model.span_y
    m_a = 0.25 * np.pi * model.rho * model.chord**2 * model.width
    v_n = w[0] * y - w[1] * x
    v_n_dot = wd[0] * y - wd[1] * x
    fx = -m_a * v_n * w[1]
    fy = m_a * v_n * w[0]
    fz = -m_a * v_n_dot
    force_w = np.array([fx.sum(), fy.sum(), fz.sum()])
    torque_w = np.array([np.dot(y, fz), -np.dot(x, fz), np.dot(x, fy) - np.dot(y, fx)])
    return rotation @ force_w, rotation @ torque_w
