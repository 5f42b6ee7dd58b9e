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


def exponent_plane(report: dict, path: Path) -> Path:
    """Exponents per wingbeat in the complex plane: both theories and the reference."""
    fig = Figure(figsize=(6, 4.5))
    ax = fig.subplots()
    series = [("mjhover Floquet (QS)", report["floquet"]["exponents"], "o", "C0"),
              ("mjhover averaged, Sun (QS)", report["averaged"]["eigenvalues"], "s", "C1"),
              ("mjhover averaged, mean A(t) (QS)",
               report["averaged_along_orbit"]["eigenvalues"], "^", "C2")]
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
    ax.set_xlabel("Re rho (per wingbeat)")
    ax.set_ylabel("Im rho (per wingbeat)")
    ax.set_title(f"{report['insect']}: longitudinal exponents")
    ax.legend(fontsize=7)
    return _save(fig, path)


def orbit_period(report: dict, samples: np.ndarray, names: tuple[str, ...], path: Path,
                 scales: np.ndarray) -> Path:
    """The periodic orbit over one wingbeat, non-dimensional."""
    fig = Figure(figsize=(6, 1.6 * len(names)))
    axes = fig.subplots(len(names), 1, sharex=True)
    phase = np.linspace(0, 1, len(samples))
    for ax, i, name in zip(axes, range(len(names)), names, strict=True):
        ax.plot(phase, samples[:, i] / scales[i])
        ax.set_ylabel(name)
    axes[-1].set_xlabel("t / T")
    axes[0].set_title(f"{report['insect']}: hover limit cycle (non-dimensional)")
    return _save(fig, path)


def validation_history(report: dict, path: Path) -> Path:
    """Once-per-wingbeat deviation of the perturbed flight against the predicted envelopes."""
    val = report["validation"]
    fig = Figure(figsize=(6, 2.4 * len(val)))
    axes = fig.subplots(len(val), 1)
    axes = np.atleast_1d(axes)
    for ax, (mode, v) in zip(axes, val.items(), strict=True):
        s = np.asarray(v["samples"])
        k = np.arange(len(s))
        size = np.linalg.norm(s, axis=1)
        ax.semilogy(k, size, "o", ms=3, label="nonlinear flight |dx|")
        for label, rho, style in (("Floquet", v["floquet_exponent"], "-"),
                                  ("averaged", v["averaged_exponent"], "--")):
            envelope = size[0] * np.exp(complex(rho).real * k)
            ax.semilogy(k, envelope, style, label=f"{label} envelope")
        ax.set_title(mode.replace("_", " "), fontsize=9)
        ax.set_xlabel("wingbeats")
        ax.legend(fontsize=7)
    fig.suptitle(f"{report['insect']}: nonlinear validation")
    return _save(fig, path)
