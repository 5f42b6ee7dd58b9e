"""Stability plots, written atomically as PNG files.

Figures are matplotlib's object-oriented :class:`~matplotlib.figure.Figure`, drawn on the Agg
canvas without pyplot: no backend is picked, no global figure state is touched, and it works
headless.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from mjhover.io import atomic_write


def _save(fig: Figure, path: Path) -> Path:
    def write(tmp: Path) -> None:
        fig.savefig(tmp, format="png", dpi=120, bbox_inches="tight")

    return atomic_write(path, write)


AVERAGED_LABEL = "mjhover averaged, Sun's procedure (QS)"
ALONG_ORBIT_LABEL = "mjhover averaged, mean A(t) on the orbit (QS)"
# the recorded orbit (simulation units: mm, ms, rad) in units a reader knows
ORBIT_UNITS = {"u": ("u (m/s)", 1.0), "w": ("w, down (m/s)", 1.0), "v": ("v (m/s)", 1.0),
               "q": ("q (rad/s)", 1e3), "p": ("p (rad/s)", 1e3), "r": ("r (rad/s)", 1e3),
               "theta": ("theta (deg)", 180 / np.pi), "phi": ("phi (deg)", 180 / np.pi),
               "psi": ("psi (deg)", 180 / np.pi), "x": ("x (mm)", 1.0), "y": ("y (mm)", 1.0),
               "z": ("z (mm)", 1.0)}


def exponent_plane_figure(report: dict) -> Figure:
    """Exponents per wingbeat in the complex plane: both theories and the reference."""
    fig = Figure(figsize=(6.4, 4.8), layout="constrained")
    ax = fig.subplots()
    series = [("mjhover Floquet (QS)", report["floquet"]["exponents"], "o", "C0"),
              (AVERAGED_LABEL, report["averaged"]["eigenvalues"], "s", "C1"),
              (ALONG_ORBIT_LABEL, report["averaged_along_orbit"]["eigenvalues"], "^", "C2")]
    ref = report.get("reference")
    if ref:
        series += [("Wu & Sun 2012 Floquet (CFD)", ref["floquet"], "x", "C3"),
                   ("Wu & Sun 2012 averaged (CFD)", ref["averaged"], "+", "C4")]
    for label, values, marker, color in series:
        v = np.asarray(values, dtype=complex)
        filled = marker in ("o", "s", "^")
        ax.scatter(v.real, v.imag, marker=marker, label=label, color=color,
                   facecolors="none" if filled else None, s=60)
    ax.axvline(0, color="k", lw=0.8)
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel("growth rate Re rho (1/wingbeat)")
    ax.set_ylabel("frequency Im rho (rad/wingbeat)")
    ax.set_title(f"{report['insect']}: longitudinal characteristic exponents\n"
                 "(right of the line: unstable)")
    ax.legend(fontsize=7)
    return fig


def orbit_figure(report: dict, samples: np.ndarray, names: tuple[str, ...]) -> Figure:
    """The hover limit cycle over one wingbeat, body state in physical units."""
    fig = Figure(figsize=(6.4, 1.5 * len(names) + 0.8), layout="constrained")
    axes = fig.subplots(len(names), 1, sharex=True)
    phase = np.linspace(0, 1, len(samples))
    for ax, i, name in zip(axes, range(len(names)), names, strict=True):
        label, factor = ORBIT_UNITS[name]
        ax.plot(phase, samples[:, i] * factor)
        ax.set_ylabel(label, fontsize=8)
    axes[-1].set_xlabel("wingbeat phase t/T (1)")
    fig.suptitle(f"{report['insect']}: body motion over one wingbeat of the hover limit cycle")
    return fig


def validation_figure(report: dict) -> Figure:
    """Once-per-wingbeat deviation of the perturbed flight against the predicted envelopes."""
    val = report["validation"]
    fig = Figure(figsize=(6.4, 2.4 * len(val) + 0.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(len(val), 1))
    for ax, (mode, v) in zip(axes, val.items(), strict=True):
        s = np.asarray(v["samples"])
        k = np.arange(len(s))
        size = np.linalg.norm(s, axis=1)
        ax.semilogy(k, size, "o", ms=3, label="nonlinear flight")
        for label, rho, style in (("Floquet", v["floquet_exponent"], "-"),
                                  ("averaged", v["averaged_exponent"], "--")):
            envelope = size[0] * np.exp(complex(rho).real * k)
            ax.semilogy(k, envelope, style, label=f"{label} prediction")
        ax.set_title(mode.replace("_", " "), fontsize=9)
        ax.set_xlabel("time (wingbeats)")
        ax.set_ylabel("deviation |dx| (non-dim.)", fontsize=8)
        ax.legend(fontsize=7)
    fig.suptitle(f"{report['insect']}: nonlinear flight against the linear theories")
    return fig


def exponent_plane(report: dict, path: Path) -> Path:
    """Write :func:`exponent_plane_figure` as PNG."""
    return _save(exponent_plane_figure(report), path)


def orbit_period(report: dict, samples: np.ndarray, names: tuple[str, ...], path: Path) -> Path:
    """Write :func:`orbit_figure` as PNG."""
    return _save(orbit_figure(report, samples, names), path)


def validation_history(report: dict, path: Path) -> Path:
    """Write :func:`validation_figure` as PNG."""
    return _save(validation_figure(report), path)
