"""Stability plots, written atomically as PNG files.

Figures are matplotlib's object-oriented :class:`~matplotlib.figure.Figure`, drawn on the Agg
canvas without pyplot: no backend is picked, no global figure state is touched, and it works
headless.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from mjhover.core.io import atomic_write, complex_value, complex_values
from mjhover.spec import air_load_label


def _save(fig: Figure, path: Path) -> Path:
    def write(tmp: Path) -> None:
        fig.savefig(tmp, format="png", dpi=120, bbox_inches="tight")

    return atomic_write(path, write)


FLOQUET_LABEL = "mjhover Floquet (QS)"
AVERAGED_LABEL = "mjhover averaged, Sun's procedure (QS)"
ALONG_ORBIT_LABEL = "mjhover averaged, mean A(t) on the orbit (QS)"
# the recorded orbit (simulation units: mm, ms, rad) in units a reader knows
ORBIT_UNITS = {"u": ("u (m/s)", 1.0), "w": ("w, down (m/s)", 1.0), "v": ("v (m/s)", 1.0),
               "q": ("q (rad/s)", 1e3), "p": ("p (rad/s)", 1e3), "r": ("r (rad/s)", 1e3),
               "theta": ("theta (deg)", 180 / np.pi), "phi": ("phi (deg)", 180 / np.pi),
               "psi": ("psi (deg)", 180 / np.pi), "x": ("x (mm)", 1.0), "y": ("y (mm)", 1.0),
               "z": ("z (mm)", 1.0), "inflow": ("induced inflow (m/s)", 1.0),
               "lag_slow": ("Wagner lag, slow term (mm^2/ms)", 1.0),
               "lag_fast": ("Wagner lag, fast term (mm^2/ms)", 1.0)}


def _legend_below(fig: Figure, handles: list, ncols: int = 2) -> None:
    """One legend for the figure, below its axes, where it covers no data."""
    if handles:
        fig.legend(handles=handles, loc="outside lower center", ncols=ncols, fontsize=7,
                   frameon=False)


def exponent_plane_figure(report: dict) -> Figure:
    """Exponents per wingbeat in the complex plane: both theories and the reference."""
    fig = Figure(figsize=(6.4, 4.8), layout="constrained")
    ax = fig.subplots()
    aero = report.get("aero_model") or {}
    label = air_load_label(aero.get("inflow", "none"), aero.get("circulation", "quasi_steady"))
    model = f"({label})"
    series = [(label.replace("(QS)", model), values, marker, color)
              for label, values, marker, color in (
                  (FLOQUET_LABEL, report["floquet"]["exponents"], "o", "C0"),
                  (AVERAGED_LABEL, report["averaged"]["eigenvalues"], "s", "C1"),
                  (ALONG_ORBIT_LABEL, report["averaged_along_orbit"]["eigenvalues"], "^",
                   "C2"))]
    ref = report.get("reference")
    if ref:
        series += [("Wu & Sun 2012 Floquet (CFD)", ref["floquet"], "x", "C3"),
                   ("Wu & Sun 2012 averaged (CFD)", ref["averaged"], "+", "C4")]
    for label, values, marker, color in series:
        v = complex_values(values)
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


def mode_envelopes(samples: np.ndarray, fitted: np.ndarray, growth_rate: float,
                   frequency: float) -> tuple[np.ndarray, np.ndarray]:
    """The measured and the fitted envelope of a validation flight's deviation, per wingbeat.

    The validation fits x_k = Re(a lambda^k), lambda = exp(growth_rate + i frequency)
    (:func:`mjhover.analysis.validation.fit_mode`). For an oscillatory mode |x_k| dips and
    recovers as the mode turns between the directions Re a and Im a; its size in that plane,
    |p_k + i q_k| for x_k = p_k Re a - q_k Im a (least squares in each sample), does not. Here
    a is read back from ``fitted`` (exactly, by linear least squares), and both envelopes are
    scaled by the largest singular value of [Re a, Im a] (|x| where the mode is widest): the
    measured one is that size of each sample, the fitted one exp(growth_rate k) times it.
    For a real mode both are plain |x_k|."""
    samples, fitted = np.asarray(samples), np.asarray(fitted)
    if frequency == 0:
        return np.linalg.norm(samples, axis=1), np.linalg.norm(fitted, axis=1)
    k = np.arange(len(fitted))
    grow = np.exp(growth_rate * k)
    basis = np.column_stack([grow * np.cos(frequency * k), -grow * np.sin(frequency * k)])
    plane = np.linalg.lstsq(basis, fitted, rcond=None)[0]   # rows: Re a, +-Im a
    widest = np.linalg.svd(plane, compute_uv=False)[0]
    coordinates = np.linalg.lstsq(plane.T, samples.T, rcond=None)[0]
    return widest * np.hypot(*coordinates), widest * grow


def validation_figure(report: dict) -> Figure:
    """Once-per-wingbeat deviation of the perturbed flight from the orbit, log scale: the
    measured |dx| (which dips where an oscillatory mode turns), its envelope (its size in the
    mode's plane, :func:`mode_envelopes`), the fitted growth, and each theory's predicted
    growth from the same start: a theory that agrees runs through the envelope."""
    val = report["validation"]
    fig = Figure(figsize=(6.4, 2.6 * len(val) + 0.9), layout="constrained")
    axes = np.atleast_1d(fig.subplots(len(val), 1))
    handles: dict[str, object] = {}
    for ax, (mode, v) in zip(axes, val.items(), strict=True):
        s = np.asarray(v["samples"])
        k = np.arange(len(s))
        measured, fitted = mode_envelopes(s, v["fitted"], v["growth_rate_fit"],
                                          v["frequency_fit"])
        lines = [
            ax.semilogy(k, fitted, "-", lw=4, color="C2", alpha=0.4,
                        label="fitted growth")[0],
            ax.semilogy(k, np.linalg.norm(s, axis=1), ".", ms=3, color="0.6",
                        label="nonlinear flight |dx| (dips as the mode turns)")[0],
            ax.semilogy(k, measured, "o", ms=3, color="k", mfc="none",
                        label="nonlinear flight, envelope (size in the mode's plane)")[0],
        ]
        for label, rho, style, color in (("Floquet", v["floquet_exponent"], "--", "C0"),
                                          ("averaged", v["averaged_exponent"], ":", "C1")):
            predicted = fitted[0] * np.exp(complex_value(rho).real * k)
            lines.append(ax.semilogy(k, predicted, style, color=color,
                                     label=f"{label} prediction")[0])
        handles.update({line.get_label(): line for line in lines})
        ax.set_title(f"{mode.replace('_', ' ')}: growth rate per wingbeat fitted "
                     f"{v['growth_rate_fit']:+.4f}, Floquet "
                     f"{complex_value(v['floquet_exponent']).real:+.4f}, averaged "
                     f"{complex_value(v['averaged_exponent']).real:+.4f}", fontsize=8)
        ax.set_xlabel("time (wingbeats)")
        ax.set_ylabel("deviation |dx| (non-dim.)", fontsize=8)
    _legend_below(fig, list(handles.values()), ncols=2)
    fig.suptitle(f"{report['insect']}: nonlinear flight against the linear theories")
    return fig


#: the panels of a flight's time history: (y label, [(column, legend, factor), ...]); the
#: columns of :class:`mjhover.analysis.flight.SimulationResult` (ms, m/s, rad/s, rad, mm)
FLIGHT_PANELS = (
    ("velocity (m/s)", (("u_m_s", "u, forward", 1.0), ("w_m_s", "w, down", 1.0),
                        ("v_m_s", "v, right", 1.0))),
    ("angular rate (rad/s)", (("q_rad_s", "q, nose up", 1.0), ("p_rad_s", "p, roll", 1.0),
                              ("r_rad_s", "r, yaw", 1.0))),
    ("attitude (deg)", (("theta_rad", "theta, nose up", 180 / np.pi),
                        ("phi_rad", "phi, roll", 180 / np.pi),
                        ("psi_rad", "psi, heading", 180 / np.pi))),
    ("position (mm)", (("x_mm", "x, forward", 1.0), ("z_mm", "z, up", 1.0),
                       ("y_mm", "y, left", 1.0))),
)


def flight_figure(columns: dict[str, np.ndarray], period_ms: float, title: str) -> Figure:
    """A recorded flight's time history against wingbeats: the body's velocity (u, w; v),
    angular rate (q; p, r), attitude (theta; phi, psi) and position (x, z; y), in Sun's body
    state convention (positions in the world: x forward, z up, y left)."""
    fig = Figure(figsize=(7.2, 8.0), layout="constrained")
    axes = fig.subplots(len(FLIGHT_PANELS), 1, sharex=True)
    t = np.asarray(columns["t_ms"]) / period_ms
    for ax, (ylabel, series) in zip(axes, FLIGHT_PANELS, strict=True):
        for (name, label, factor), color in zip(series, ("C0", "C1", "C2"), strict=True):
            if name in columns:
                ax.plot(t, np.asarray(columns[name]) * factor, color=color, lw=1.0,
                        label=label)
        ax.set_ylabel(ylabel, fontsize=8)
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False)
    axes[-1].set_xlabel("time (wingbeats)")
    fig.suptitle(title)
    return fig


def flight_history(columns: dict[str, np.ndarray], period_ms: float, title: str,
                   path: Path) -> Path:
    """Write :func:`flight_figure` as PNG."""
    return _save(flight_figure(columns, period_ms, title), path)


def exponent_plane(report: dict, path: Path) -> Path:
    """Write :func:`exponent_plane_figure` as PNG."""
    return _save(exponent_plane_figure(report), path)


def orbit_period(report: dict, samples: np.ndarray, names: tuple[str, ...], path: Path) -> Path:
    """Write :func:`orbit_figure` as PNG."""
    return _save(orbit_figure(report, samples, names), path)


def validation_history(report: dict, path: Path) -> Path:
    """Write :func:`validation_figure` as PNG."""
    return _save(validation_figure(report), path)


STUDY_SERIES = (("floquet", "exponents", FLOQUET_LABEL, "o", "C0"),
                ("averaged", "eigenvalues", AVERAGED_LABEL, "s", "C1"),
                ("averaged_along_orbit", "eigenvalues", ALONG_ORBIT_LABEL, "^", "C2"),
                ("lateral", "exponents", "mjhover Floquet, lateral (QS)", "D", "C3"))
#: the line style of each theory where colour stands for a second key
STUDY_LINES = {"floquet": "-", "averaged": "--", "averaged_along_orbit": ":", "lateral": "-."}
#: Sun's averaged model beyond a turning point of a branch: built on the body-fixed trim,
#: which does not know which orbit the insect flies, it retraces the first stretch
RETRACED_LABEL = "averaged (body-fixed trim: same on both branches)"
RETRACED_COLOR = "0.55"


def growth_rate(record: dict, theory: str) -> float:
    """The largest growth rate per wingbeat, ln max |mu| (nan where the point failed)."""
    entry = record.get(theory)
    return float(np.log(entry["max_abs_multiplier"])) if entry else np.nan


def _mark_events(top, bottom, events: list[dict] | None, key: str) -> None:
    """Each event as a dashed line across both panels, named above the top one."""
    events = events or []
    for ax in (top, bottom):
        for event in events:
            ax.axvline(event["params"][key], color="0.4", lw=0.8, ls="--")
    if events:
        names = top.secondary_xaxis("top")
        names.set_xticks([e["params"][key] for e in events],
                         [f"{e['type'].replace('_', ' ')} ({e['theory']})" for e in events],
                         rotation=90, fontsize=7, color="0.3")


def _draw_path(top, bottom, good: list[dict], key: str) -> list:
    """Every theory against ``key`` in the records' order; Sun's averaged model beyond a
    turning point (a record's ``turns`` > 0) grey and dashed: it retraces the first stretch."""
    x = np.array([r["params"][key] for r in good])
    later = np.array([r.get("turns", 0) > 0 for r in good], dtype=bool)
    handles = []
    for theory, values_key, label, marker, color in STUDY_SERIES:
        if not good or theory not in good[0]:
            continue
        values = np.array([complex_values(r[theory][values_key]) for r in good])
        growth = np.array([growth_rate(r, theory) for r in good])
        first = ~later if theory == "averaged" else np.ones(len(good), dtype=bool)
        top.plot(x[first], growth[first], "-", color=color, label=label,
                 lw=1.6, ms=3)
        for j in range(values.shape[1]):
            bottom.plot(x[first], values[first, j].real, marker, color=color, ms=2.5,
                        alpha=0.6, linestyle="none")
        handles.append(Line2D([], [], color=color, ls="-", lw=1.6,
                              marker=marker, ms=3, label=label))
        if theory == "averaged" and later.any():
            joined = later.copy()
            joined[max(np.argmax(later) - 1, 0)] = True   # from the turn's last point on
            top.plot(x[joined], growth[joined], "--", lw=1.6, ms=3,
                     color=RETRACED_COLOR, label=RETRACED_LABEL)
            for j in range(values.shape[1]):
                bottom.plot(x[later], values[later, j].real, marker, ms=2.5,
                            color=RETRACED_COLOR, mfc="none", linestyle="none")
            handles.append(Line2D([], [], color=RETRACED_COLOR, ls="--",
                                  lw=1.6, marker=marker, mfc="none", ms=3,
                                  label=RETRACED_LABEL))
    return handles


def _draw_by(fig: Figure, top, bottom, good: list[dict], key: str, by: str) -> list:
    """A grid in two keys: one line per value of the second key ``by``, coloured by it, each
    theory in its line style; a colour bar for ``by``."""
    levels = sorted({r["params"][by] for r in good})
    norm = Normalize(min(levels), max(levels) if len(levels) > 1 else min(levels) + 1)
    cmap = colormaps["viridis"]
    handles = []
    for theory, values_key, label, marker, _ in STUDY_SERIES:
        if not good or theory not in good[0]:
            continue
        style = STUDY_LINES[theory]
        for level in levels:
            row = sorted((r for r in good if r["params"][by] == level),
                         key=lambda r: r["params"][key])
            x = np.array([r["params"][key] for r in row])
            top.plot(x, [growth_rate(r, theory) for r in row], style, marker=marker,
                     color=cmap(norm(level)), lw=1.3, ms=3)
            values = np.array([complex_values(r[theory][values_key]) for r in row])
            for j in range(values.shape[1]):
                bottom.plot(x, values[:, j].real, marker, color=cmap(norm(level)), ms=2.5,
                            alpha=0.7, linestyle="none")
        handles.append(Line2D([], [], color="k", ls=style, marker=marker, ms=3, label=label))
    fig.colorbar(ScalarMappable(norm, cmap), ax=[top, bottom], label=by, shrink=0.9)
    return handles


def branch_figure(records: list[dict], key: str, events: list[dict] | None = None,
                  title: str = "", by: str | None = None) -> Figure:
    """Exponents against one parameter, in the records' order (a branch may fold back):
    every exponent's real part, the largest growth rate of each theory, and the events
    (named above the plot); ``by``, a second key of a grid, draws one line per
    value of it, coloured by it. Beyond a turning point (records with ``turns`` > 0) Sun's
    averaged model is drawn grey and dashed: built on the body-fixed trim, it is the same on
    both branches. The legend lies below the axes."""
    fig = Figure(figsize=(7.2, 7.0), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True)
    good = [r for r in records if r["converged"]]
    handles = (_draw_path(top, bottom, good, key) if by is None
               else _draw_by(fig, top, bottom, good, key, by))
    for ax in (top, bottom):
        ax.axhline(0, color="k", lw=0.8)
    _mark_events(top, bottom, events, key)
    top.set_ylabel("largest growth rate\nln max|mu| (1/wingbeat)")
    top.set_title(title or f"stability along {key} (above 0: unstable)")
    bottom.set_ylabel("Re rho, every exponent\n(1/wingbeat)")
    bottom.set_xlabel(key)
    _legend_below(fig, handles)
    return fig


def stability_map_figure(records: list[dict], keys: tuple[str, str], title: str = "") -> Figure:
    """A 2-D grid's Floquet growth rate as colour, with each theory's neutral curve (growth
    rate 0): Floquet solid, Sun's averaged model dashed, the along-orbit average dotted. The
    legend lies below the map."""
    xs = sorted({r["params"][keys[0]] for r in records})
    ys = sorted({r["params"][keys[1]] for r in records})
    grids = {t: np.full((len(ys), len(xs)), np.nan) for t, *_ in STUDY_SERIES}
    for r in records:
        i, j = ys.index(r["params"][keys[1]]), xs.index(r["params"][keys[0]])
        for theory in grids:
            grids[theory][i, j] = growth_rate(r, theory)
    fig = Figure(figsize=(7.2, 6.2), layout="constrained")
    ax = fig.subplots()
    floquet = grids["floquet"]
    limit = np.nanmax(np.abs(floquet)) if np.isfinite(floquet).any() else 1.0
    mesh = ax.pcolormesh(xs, ys, floquet, cmap="RdBu_r", vmin=-limit, vmax=limit,
                         shading="nearest")
    fig.colorbar(mesh, ax=ax, label="Floquet growth rate ln max|mu| (1/wingbeat)")
    handles = []
    for theory, style, label in (("floquet", "-", FLOQUET_LABEL),
                                 ("averaged", "--", AVERAGED_LABEL),
                                 ("averaged_along_orbit", ":", ALONG_ORBIT_LABEL)):
        grid = grids[theory]
        if not np.isfinite(grid).any():
            continue
        if len(xs) > 1 and len(ys) > 1 and np.nanmin(grid) < 0 < np.nanmax(grid):
            ax.contour(xs, ys, grid, levels=[0.0], colors="k", linestyles=style)
            handles.append(ax.plot([], [], "k" + style, label=f"{label}: neutral")[0])
        else:   # no neutral curve on the map: say which side the whole map is on
            where = "unstable" if np.nanmin(grid) > 0 else "stable"
            handles.append(ax.plot([], [], "k" + style, alpha=0.3,
                                   label=f"{label}: {where} everywhere here")[0])
    failed = [r for r in records if not r["converged"]]
    if failed:
        ax.plot([r["params"][keys[0]] for r in failed], [r["params"][keys[1]] for r in failed],
                "kx", ms=5, label="no hover orbit")
        handles.append(ax.get_lines()[-1])
    _legend_below(fig, handles, ncols=1)
    ax.set_xlabel(keys[0])
    ax.set_ylabel(keys[1])
    ax.set_title(title or "hover stability map (red: unstable, blue: stable)")
    return fig


def branch_plot(records: list[dict], key: str, path: Path, events: list[dict] | None = None,
                title: str = "", by: str | None = None) -> Path:
    """Write :func:`branch_figure` as PNG."""
    return _save(branch_figure(records, key, events, title, by), path)


def stability_map(records: list[dict], keys: tuple[str, str], path: Path,
                  title: str = "") -> Path:
    """Write :func:`stability_map_figure` as PNG."""
    return _save(stability_map_figure(records, keys, title), path)


def _full_grid(records: list[dict], keys: tuple[str, ...]) -> bool:
    """Whether the records are every combination of their values in two keys."""
    xs = {r["params"][keys[0]] for r in records}
    ys = {r["params"][keys[1]] for r in records}
    pairs = {(r["params"][keys[0]], r["params"][keys[1]]) for r in records}
    return len(xs) > 1 and len(ys) > 1 and len(pairs) == len(xs) * len(ys) == len(records)


#: the files :func:`sweep_plots` may write into a sweep's folder
SWEEP_PLOTS = ("exponents.png", "stability_map.png")


def sweep_figures(records: list[dict], keys: tuple[str, ...]) -> dict[str, Figure]:
    """A sweep's pictures by file name: ``exponents.png``, the exponents against the first
    key (for a full grid in two keys, one line per value of the second, coloured by it), and
    for a full grid in two keys ``stability_map.png``, with each theory's neutral curve.
    Points of CSV rows that change keys jointly are drawn against the first key, in their
    order."""
    grid = len(keys) == 2 and _full_grid(records, keys)
    exponents, stability = SWEEP_PLOTS
    figures = {exponents: branch_figure(records, keys[0],
                                              by=keys[1] if grid else None)}
    if grid:
        figures[stability] = stability_map_figure(records, (keys[0], keys[1]))
    return figures


def sweep_plots(records: list[dict], keys: tuple[str, ...], folder: Path) -> list[Path]:
    """Write :func:`sweep_figures` into ``folder`` as PNG files."""
    folder = Path(folder)
    return [_save(fig, folder / name) for name, fig in sweep_figures(records, keys).items()]
