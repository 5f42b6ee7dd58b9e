"""The stroke-plane disc of the momentum inflow model (``aero.inflow = "momentum"``).

docs/stateful-aero.md#1-the-momentum-inflow-model-aeroinflow--momentum. Both wings sweep a
disc of area A = Phi R^2 whose normal n is the body z axis turned by the stroke plane angle
about the body y axis. The inflow v (mm/ms = m/s, along -n, positive for downwash) follows
Pitt-Peters' uniform inflow mode with Rankine-Froude momentum theory,

    m_a dv/dt = T - 2 rho A |V_c + v| v,

T the thrust (mN) along n, V_c the disc's climb velocity (mm/ms) along n, and
m_a = (8/3) rho R_d^3 the apparent mass of a disc of radius R_d = sqrt(A / pi). A steady
thrust at hover gives v = sqrt(T / (2 rho A)); linearised at the hover inflow
v_0 = sqrt(W / (2 rho A)) (W the weight, mN) a disturbance relaxes with
tau = m_a / (4 rho A v_0). MuJoCo integrates v as the activation of a filter actuator,
dv/dt = (ctrl - v) / tau, whose control the passive callback sets to :meth:`InflowDisc.control`
so that the two rates are the same.

Only the perturbation v - v_0 acts on the wings (the force coefficients were measured in
their own developed wake). Units mm, mg, ms: rho in mg/mm^3, so T / (rho A) is in (mm/ms)^2.
Every choice here is an assumption, listed in docs/stateful-aero.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mjhover.core.errors import SpecError
from mjhover.core.units import KG_PER_M3_TO_MG_PER_MM3, M_PER_S2_TO_MM_PER_MS2
from mjhover.spec import InsectSpec

#: the apparent mass of a rigid circular disc of radius R_d moving normal to itself, over
#: rho R_d^3 (potential flow)
DISC_APPARENT_MASS = 8.0 / 3.0


@dataclass(frozen=True)
class InflowDisc:
    """The stroke-plane disc of one insect: area (mm^2), radius (the wing length, mm), air
    density (mg/mm^3), normal (body frame, unit, up), hover inflow v_0 (mm/ms) and time
    constant tau (ms)."""

    area_mm2: float
    radius_mm: float
    air_density: float
    normal_body: tuple[float, float, float]
    hover_inflow: float
    time_constant_ms: float

    def control(self, inflow: float, thrust: float, climb: float) -> float:
        """The inflow actuator's control (mm/ms) that makes its filter dynamics
        (ctrl - v) / tau the Pitt-Peters rate (T - 2 rho A |V_c + v| v) / m_a, for the inflow
        v (mm/ms), the thrust T (mN) along n and the disc's climb velocity V_c (mm/ms) along
        n; m_a / tau = 4 rho A v_0."""
        flux = 2.0 * self.air_density * self.area_mm2 * abs(climb + inflow) * inflow
        return inflow + (thrust - flux) / (4.0 * self.air_density * self.area_mm2
                                           * self.hover_inflow)


def sector_centroid(stroke_amplitude: float, mean_stroke: float, radius: float,
                    span_sign: int) -> np.ndarray:
    """One wing's sector of the disc: its area centroid from the hinge, stroke-plane axes
    (mm): (2/3) R sin(Phi/2) / (Phi/2) out along the wing's span direction at the mean stroke
    angle (the stroke angle swings the span forward, +x, from the lateral +-y)."""
    half = 0.5 * stroke_amplitude
    d = 2.0 / 3.0 * radius * math.sin(half) / half if half > 0 else 2.0 / 3.0 * radius
    return np.array([d * math.sin(mean_stroke), span_sign * d * math.cos(mean_stroke), 0.0])


def disc_normal(stroke_plane_angle_rad: float) -> np.ndarray:
    """The stroke-plane normal in the body frame: body z turned by beta about body y."""
    return np.array([math.sin(stroke_plane_angle_rad), 0.0, math.cos(stroke_plane_angle_rad)])


def inflow_disc(spec: InsectSpec) -> InflowDisc | None:
    """The disc of ``spec``, or None when ``aero.inflow`` is ``"none"``."""
    if spec.aero.inflow == "none":
        return None
    area = math.radians(spec.kinematics.stroke_amplitude_deg) * spec.wing.length_mm ** 2
    rho = spec.aero.air_density_kg_m3 * KG_PER_M3_TO_MG_PER_MM3
    weight = spec.body.mass_mg * spec.simulation.gravity_m_s2 * M_PER_S2_TO_MM_PER_MS2
    if weight <= 0:
        raise SpecError("aero.inflow: 'momentum' needs a weight to set the hover inflow "
                        "(simulation.gravity_m_s2 > 0); allowed without one: 'none'")
    v0 = math.sqrt(weight / (2.0 * rho * area))
    radius = math.sqrt(area / math.pi)
    apparent_mass = DISC_APPARENT_MASS * rho * radius ** 3
    tau = apparent_mass / (4.0 * rho * area * v0)
    normal = disc_normal(math.radians(spec.kinematics.stroke_plane_angle_deg))
    return InflowDisc(area_mm2=area, radius_mm=spec.wing.length_mm, air_density=rho,
                      normal_body=(float(normal[0]), float(normal[1]), float(normal[2])),
                      hover_inflow=v0, time_constant_ms=tau)
