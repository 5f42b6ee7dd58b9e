"""One insect, resolved: a validated spec and every derived quantity the layers need.

A spec file is validated once into an :class:`~mjhover.spec.InsectSpec`; :func:`resolve`
then derives, once, what model building, the wing handler, the body-state convention, the
trim, the orbit and the environments all need: the wingbeat period, Sun's reference velocity
U, the wing's strip planform and mass properties, the wing roots and the body's mass and
inertia. Every layer asks :func:`resolve` for them instead of deriving them again from the
raw spec, and a spec resolved twice gives the same object (the cache keeps the most recent
specs by identity, so equal specs with other provenance are resolved apart). A parameter
change makes a new one: ``resolve(spec).with_values({"wing.mass_mg": 0.3})``.

Units mm, mg, ms (:mod:`mjhover.core.units`); vectors in the body frame (x forward along the
hover reference, y left, z up).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np

from mjhover.core.errors import ParameterError
from mjhover.core.units import HZ_TO_PER_MS, period_ms
from mjhover.insect.circulation import CirculationLag, circulation_lag
from mjhover.insect.inflow import InflowDisc, inflow_disc
from mjhover.insect.kinematics import SIDES, SPAN_SIGN
from mjhover.insect.planform import Planform, WingInertia, wing_inertia, wing_planform
from mjhover.spec import InsectSpec

#: how many resolved insects the cache keeps (a continuation keeps eight specs alive)
RESOLVED_CACHE_SIZE = 64


@dataclass(frozen=True, eq=False)
class ResolvedInsect:
    """A validated spec and its derived quantities (mm, mg, ms; body frame), read-only: the
    mappings are proxies and the arrays are not writeable, since every layer shares them."""

    spec: InsectSpec
    period_ms: float                      #: one wingbeat, ms
    reference_velocity: float             #: Sun's U = 2 Phi n r2, mm/ms (= m/s)
    planform: Planform                    #: the wing's strips (same for both wings)
    wing_inertia: Mapping[str, WingInertia]  #: mass properties of each wing, wing frame
    wing_roots_mm: Mapping[str, np.ndarray]  #: each wing root in the body frame, mm
    body_mass_mg: float                   #: the body without its wings, mg
    body_principal_inertia: np.ndarray    #: the body ellipsoid's, long axis first, mg mm^2
    inflow: InflowDisc | None = None      #: the momentum inflow's disc (aero.inflow), or None
    #: the Wagner lag's reference section (aero.circulation), or None
    circulation: CirculationLag | None = None

    @property
    def name(self) -> str:
        return self.spec.name

    def with_values(self, overrides: dict[str, Any]) -> ResolvedInsect:
        """The insect with some dotted spec keys changed, validated and resolved anew."""
        return resolve(self.spec.with_values(overrides))


def reference_velocity(spec: InsectSpec) -> float:
    """U = 2 Phi n r2 in mm/ms (= m/s), Sun's reference velocity."""
    k = spec.kinematics
    r2 = spec.wing.r2_over_R * spec.wing.length_mm
    return 2 * np.radians(k.stroke_amplitude_deg) * k.frequency_hz * HZ_TO_PER_MS * r2


def wing_root_position(spec: InsectSpec, side: str) -> np.ndarray:
    """Wing root in the body frame (mm): on the body axis at l1 from the CoM, offset sideways."""
    chi = np.radians(spec.kinematics.body_angle_deg)
    l1 = spec.body.wing_root_offset_body_lengths * spec.body.length_mm
    half_sep = 0.5 * spec.body.wing_root_separation_mm
    return np.array([l1 * np.cos(chi), SPAN_SIGN[side] * half_sep, l1 * np.sin(chi)])


def body_inertia(spec: InsectSpec) -> tuple[float, np.ndarray]:
    """Body mass (mg) and principal inertias (mg mm^2) of the solid ellipsoid, long axis first."""
    m = spec.body_mass_mg
    a, b = 0.5 * spec.body.length_mm, 0.5 * spec.body.diameter_mm
    return m, np.array([2 * m * b * b / 5, m * (a * a + b * b) / 5, m * (a * a + b * b) / 5])


def _read_only(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False   # shared by every layer that asks: nobody may change it
    return array


def _resolve(spec: InsectSpec) -> ResolvedInsect:
    strips = wing_planform(spec)
    for values in (strips.radius_mm, strips.chord_mm):
        _read_only(values)
    inertia = {side: wing_inertia(spec, strips, SPAN_SIGN[side]) for side in SIDES}
    for wing in inertia.values():
        _read_only(wing.centre_mm)
        _read_only(wing.inertia_mg_mm2)
    mass, principal = body_inertia(spec)
    return ResolvedInsect(
        spec=spec, period_ms=period_ms(spec.kinematics.frequency_hz),
        reference_velocity=reference_velocity(spec), planform=strips,
        wing_inertia=MappingProxyType(inertia),
        wing_roots_mm=MappingProxyType({side: _read_only(wing_root_position(spec, side))
                                        for side in SIDES}),
        body_mass_mg=mass, body_principal_inertia=_read_only(principal),
        inflow=inflow_disc(spec),
        circulation=circulation_lag(spec, reference_velocity(spec)))


_cache: OrderedDict[int, ResolvedInsect] = OrderedDict()
_lock = threading.Lock()


def resolve(spec: InsectSpec | ResolvedInsect) -> ResolvedInsect:
    """The resolved insect of ``spec`` (the same object for the same spec object)."""
    if isinstance(spec, ResolvedInsect):
        return spec
    if not isinstance(spec, InsectSpec):
        raise ParameterError(f"spec: must be an InsectSpec (mjhover.load_spec) or a "
                             f"ResolvedInsect, got {type(spec).__name__}")
    with _lock:
        hit = _cache.get(id(spec))
        if hit is not None and hit.spec is spec:   # the entry holds its spec: no id reuse
            _cache.move_to_end(id(spec))
            return hit
    insect = _resolve(spec)
    with _lock:
        _cache[id(spec)] = insect
        while len(_cache) > RESOLVED_CACHE_SIZE:
            _cache.popitem(last=False)
    return insect
