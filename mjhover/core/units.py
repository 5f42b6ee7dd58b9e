"""The one unit system of mjhover's simulations: millimetre, milligram, millisecond.

Derived units: velocity mm/ms (= m/s), force mg mm/ms^2 (= mN), moment mN mm, inertia
mg mm^2. Spec files use the units in their key names; conversion happens only here and at the
edges (spec -> model, results -> reports).
"""

from __future__ import annotations

KG_PER_M3_TO_MG_PER_MM3 = 1e-3   # 1 kg/m^3 = 1e6 mg / 1e9 mm^3
M_PER_S2_TO_MM_PER_MS2 = 1e-3    # 1 m/s^2 = 1e3 mm / 1e6 ms^2
HZ_TO_PER_MS = 1e-3


def period_ms(frequency_hz: float) -> float:
    """Wingbeat period T in ms."""
    return 1.0 / (frequency_hz * HZ_TO_PER_MS)
