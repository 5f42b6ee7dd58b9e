"""The Wagner lag of the bound circulation (``aero.circulation = "wagner"``).

docs/stateful-aero.md#7-the-unsteady-circulatory-lag-aerocirculation--wagner. Each wing
carries two states z_1, z_2 (R. T. Jones' two-state approximation of Wagner's function,
phi(s) = 1 - A_1 e^{-b_1 s} - A_2 e^{-b_2 s}), at a reference section at the radius of
gyration r_2 of the wing's area with the mean chord c_bar. With dGamma the change of the
section's quasi-steady circulation from its flapping's own (mm^2/ms) and |V| its speed through
the air (mm/ms), the states follow

    dz_i/dt = (2 b_i |V| / c_bar) (dGamma - z_i),

and the circulation deficit D = A_1 (z_1 - dGamma) + A_2 (z_2 - dGamma) (mm^2/ms) is added to
every strip in proportion to its chord. MuJoCo integrates each z_i as the activation of a
filter actuator, dz/dt = (ctrl - z) / tau_i with tau_i = c_bar / (2 b_i U) (U the reference
velocity, mm/ms), whose control the passive callback sets to :meth:`CirculationLag.control`,
so that the two rates are the same. Units mm, ms. Every choice here is an assumption, listed
in docs/stateful-aero.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mjhover.spec import InsectSpec

#: Jones' approximation of Wagner's function: (A_i, b_i) of its slow and its fast term
JONES_TERMS = ((0.165, 0.0455), (0.335, 0.3))
#: the names of the two terms, in the order of JONES_TERMS
LAG_TERMS = ("slow", "fast")


@dataclass(frozen=True)
class CirculationLag:
    """The reference section of one insect's wings: radius r_2 (mm), mean chord c_bar (mm),
    the reference velocity U (mm/ms) and each term's filter time constant tau_i (ms)."""

    reference_radius_mm: float
    mean_chord_mm: float
    reference_velocity: float
    time_constants_ms: tuple[float, float]

    def control(self, state: float, change: float, speed: float) -> float:
        """The control (mm^2/ms) of a term's filter actuator that makes its rate
        (ctrl - z) / tau_i Jones' (2 b_i |V| / c_bar)(dGamma - z), for its state z, the
        circulation's change dGamma and the section's speed |V| (mm/ms); 2 b_i tau_i / c_bar
        is 1 / U."""
        return state + speed / self.reference_velocity * (change - state)

    @staticmethod
    def deficit(states: tuple[float, float] | np.ndarray, change: float | np.ndarray
                ) -> float | np.ndarray:
        """The circulation deficit D = sum_i A_i (z_i - dGamma), mm^2/ms (``states`` along
        the first axis, slow then fast)."""
        return sum(a * (states[i] - change) for i, (a, _) in enumerate(JONES_TERMS))

    def periodic_states(self, change: np.ndarray, speed: np.ndarray,
                        period: float) -> np.ndarray:
        """The periodic solution of both terms' states on ``n`` uniform phases of one period
        (ms) of a prescribed change dGamma and speed |V| (arrays of n; phase k at k T / n):
        array (2, n). Each step of T / n integrates dz/dt = kappa (g - z) exactly for kappa
        and g taken as their means over the step (second order), and the cycle closes
        z(T) = z(0) exactly (the equation is linear)."""
        change, speed = np.asarray(change, dtype=float), np.asarray(speed, dtype=float)
        n = change.size
        h = period / n
        out = np.empty((2, n))
        for i, tau in enumerate(self.time_constants_ms):
            kappa = speed / (self.reference_velocity * tau)
            rate = 0.5 * h * (kappa + np.roll(kappa, -1))   # the exponent of step k -> k + 1
            source = -np.expm1(-rate) * 0.5 * (change + np.roll(change, -1))
            # z_k = P_k sum_{j<k} source_j / P_{j+1}, P_k = prod_{j<k} e^{-rate_j}: from z_0 = 0
            # (over one period P falls at most to e^-(T / tau_i), so no under- or overflow)
            exponent = np.concatenate(([0.0], np.cumsum(rate)))
            decayed = np.exp(-exponent)
            particular = decayed[:n] * np.concatenate(
                ([0.0], np.cumsum(source[:-1] / decayed[1:n])))
            end = decayed[n] * np.sum(source / decayed[1:])   # z_n from z_0 = 0
            out[i] = particular + end / (1.0 - decayed[n]) * decayed[:n]
        return out


def circulation_lag(spec: InsectSpec, reference_velocity: float) -> CirculationLag | None:
    """The lag of ``spec`` (U in mm/ms), or None when ``aero.circulation`` is
    ``"quasi_steady"``: the reference section at the spec's r_2 with its mean chord."""
    if spec.aero.circulation == "quasi_steady":
        return None
    c_bar = spec.wing.mean_chord_mm
    taus = tuple(c_bar / (2.0 * b * reference_velocity) for _, b in JONES_TERMS)
    return CirculationLag(reference_radius_mm=spec.wing.r2_over_R * spec.wing.length_mm,
                          mean_chord_mm=c_bar, reference_velocity=reference_velocity,
                          time_constants_ms=(taus[0], taus[1]))
