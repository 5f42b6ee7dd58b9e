"""Wing planform and mass properties (pure geometry, no MuJoCo).

Frames and units: the *wing frame* has its origin at the wing root on the pitch axis, x along
the chord towards the leading edge, y along the span (towards the tip for the left wing,
away from it for the right wing), z the upper-surface normal. Lengths in mm, masses in mg.

Planform: Ellington's beta distribution, c(r) = c_mean * B(r/R; p, q) with p, q set by the
radii of the first and second moments of area. The span is cut into ``n_strips``
equal-width strips; each strip carries the exact area of its slice (its mean chord), so the
strips reproduce the wing area S = R c_mean.

Mass: linear density along the span putting the centre at ``mass_centre_over_R * R``, uniform
along the chord from the leading to the trailing edge (docs/reference-model.md#62-wing-mass).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import special

from mjhover.spec import WING_THICKNESS_OVER_R, InsectSpec, beta_shape


@dataclass(frozen=True)
class Planform:
    """Strips of one wing: centre radius, width and mean chord of each (mm)."""

    radius_mm: np.ndarray
    width_mm: float
    chord_mm: np.ndarray
    length_mm: float
    pitch_axis_chord: float
    beta_p: float
    beta_q: float

    @property
    def area_mm2(self) -> float:
        return float(np.sum(self.chord_mm) * self.width_mm)

    @property
    def leading_edge_mm(self) -> np.ndarray:
        """Chordwise position of the leading edge in the wing frame (x > 0)."""
        return self.pitch_axis_chord * self.chord_mm

    def outline(self, n_intervals: int = 48) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The continuous beta planform's outline (not the strips): radius, leading-edge x and
        trailing-edge x (mm, wing frame) at ``n_intervals + 1`` spanwise stations from root to
        tip, cosine-spaced (finer near root and tip).

        c(r) = c_mean B(r/R; p, q), the pitch axis at ``pitch_axis_chord`` behind the leading
        edge. Where the beta density is infinite (p < 1 at the root, q < 1 at the tip) the end
        station takes its neighbour's chord. For drawing; the aerodynamics use the strips.
        """
        s = 0.5 * (1.0 - np.cos(np.pi * np.arange(n_intervals + 1) / n_intervals))
        p, q = self.beta_p, self.beta_q
        shape = np.empty_like(s)
        inner = s[1:-1]
        shape[1:-1] = np.exp((p - 1) * np.log(inner) + (q - 1) * np.log1p(-inner)
                             - special.betaln(p, q))
        for end, exponent, neighbour in ((0, p, 1), (-1, q, -2)):
            if exponent > 1:
                shape[end] = 0.0
            elif exponent == 1:
                shape[end] = np.exp(-special.betaln(p, q))
            else:
                shape[end] = shape[neighbour]
        chord = (self.area_mm2 / self.length_mm) * shape
        x_le = self.pitch_axis_chord * chord
        return s * self.length_mm, x_le, x_le - chord


def wing_planform(spec: InsectSpec) -> Planform:
    """The strip discretisation of the spec's wing."""
    w = spec.wing
    p, q = beta_shape(spec.r1_over_R, w.r2_over_R)
    edges = np.linspace(0.0, 1.0, w.n_strips + 1)
    # exact mean of c(r)/c_mean over each strip: difference of the beta CDF / width
    cdf = special.betainc(p, q, edges)
    width = 1.0 / w.n_strips
    chord = w.mean_chord_mm * np.diff(cdf) / width
    radius = 0.5 * (edges[:-1] + edges[1:]) * w.length_mm
    return Planform(radius_mm=radius, width_mm=width * w.length_mm, chord_mm=chord,
                    length_mm=w.length_mm, pitch_axis_chord=w.pitch_axis_chord,
                    beta_p=p, beta_q=q)


@dataclass(frozen=True)
class WingInertia:
    """Mass (mg), centre (mm) and inertia tensor about the centre (mg mm^2), wing frame.

    ``span_sign`` is +1 for the left wing (span along +y) and -1 for the right wing.
    """

    mass_mg: float
    centre_mm: np.ndarray
    inertia_mg_mm2: np.ndarray


def wing_inertia(spec: InsectSpec, planform_: Planform, span_sign: int) -> WingInertia:
    """Exact mass properties of the wing's mass distribution, over the strips.

    Each strip is a plate: mass from the linear spanwise density integrated over the strip,
    spread uniformly over its chord and its width, and over a thickness of
    ``WING_THICKNESS_OVER_R * R`` (which keeps the inertia tensor strictly physical; a
    zero-thickness plate sits exactly on MuJoCo's A + B >= C bound).
    """
    w = spec.wing
    R = w.length_mm
    xbar = w.mass_centre_over_R
    # linear density lambda(s) = a (1 + b s), s = r/R, with centre xbar; at xbar = 2/3 (the
    # spec's upper end) b is infinite and the density is a s
    edges = np.linspace(0.0, 1.0, w.n_strips + 1)
    s0, s1 = edges[:-1], edges[1:]
    if 1 / 3 - xbar / 2 > 0:
        b = (xbar - 0.5) / (1 / 3 - xbar / 2)

        def moment(k: int) -> np.ndarray:  # integral of s^k (1 + b s) ds over each strip
            return ((s1 ** (k + 1) - s0 ** (k + 1)) / (k + 1)
                    + b * (s1 ** (k + 2) - s0 ** (k + 2)) / (k + 2))
    else:
        def moment(k: int) -> np.ndarray:  # integral of s^k s ds over each strip
            return (s1 ** (k + 2) - s0 ** (k + 2)) / (k + 2)

    scale = w.mass_mg / float(np.sum(moment(0)))
    m_strip = scale * moment(0)
    y_mean = span_sign * R * moment(1) / moment(0)           # strip mass centre (span)
    y2_mean = R**2 * moment(2) / moment(0)                     # <y^2> within each strip
    c = planform_.chord_mm
    x_le = planform_.leading_edge_mm
    x_te = x_le - c
    x_mean = 0.5 * (x_le + x_te)
    x2_mean = (x_le**3 - x_te**3) / (3 * c)
    mass = float(np.sum(m_strip))
    centre = np.array([np.sum(m_strip * x_mean), np.sum(m_strip * y_mean), 0.0]) / mass
    # second moments about the wing-frame origin (plate: z = 0)
    sxx = np.sum(m_strip * x2_mean)
    syy = np.sum(m_strip * y2_mean)
    sxy = np.sum(m_strip * x_mean * y_mean)  # x and y independent within a strip
    szz = w.mass_mg * (WING_THICKNESS_OVER_R * R) ** 2 / 12
    inertia_origin = np.array([[syy + szz, -sxy, 0.0], [-sxy, sxx + szz, 0.0],
                               [0.0, 0.0, sxx + syy]])
    d = centre
    parallel = mass * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
    return WingInertia(mass_mg=mass, centre_mm=centre, inertia_mg_mm2=inertia_origin - parallel)
