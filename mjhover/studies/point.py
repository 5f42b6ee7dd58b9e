"""One point of a parameter study: the stability of an insect with some spec values changed.

:func:`analyse_point` runs :func:`mjhover.analysis.stability.analyse` on
``spec.with_values(params)``
(:data:`STUDY_OPTIONS`: without the checks, which change no number it keeps; with the 6-DoF
lateral exponents when ``body="free"``) and keeps what a study tabulates, in the stability
JSON's format:

* ``params``: the dotted keys and their values; ``converged``; ``message``;
* ``orbit``: the hover orbit's ``trim`` (``free_flight`` and ``fixed_body``: alpha_down_deg,
  alpha_up_deg, mean_stroke_angle_deg) and its body oscillation ``amplitudes`` (half peak to
  peak over the wingbeat: u_over_U, w_over_U, q_times_T, theta_deg, x_mm, z_mm, x_over_chord,
  z_over_chord), as the stability JSON's ``orbit`` has them;
* ``floquet``, ``averaged``, ``averaged_along_orbit`` and, with ``body="free"``, ``lateral``:
  each with its ``exponents`` (Floquet, lateral) or ``eigenvalues`` (the averaged models), per
  wingbeat, sorted as in the stability JSON (real part descending), ``max_abs_multiplier``
  (the largest |mu|, with mu = exp(exponent) for the averaged models), ``stable`` (every
  |mu| < 1) and ``modes`` (:func:`named_modes`: the same values named ``rho_1`` ... as the
  tables name them, each with its ``label`` and, but for the along-orbit average, its
  ``doubling_time_s`` or ``half_life_s`` and ``period_s`` from the stability report). The
  symmetry multipliers (positions, yaw), 1 by construction, are not among them.

A point whose trim or orbit fails is recorded with ``converged: false`` and the message; it
never raises an mjhover error (bad input, a :class:`~mjhover.core.errors.SpecError`, still does).
:func:`flat_record` flattens a record into one CSV row (:mod:`mjhover.studies.store` writes
the points files).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from mjhover.analysis.stability import Options, StabilityReport, analyse, match
from mjhover.core.errors import ConvergenceError, DivergenceError
from mjhover.core.io import complex_values, to_jsonable
from mjhover.insect.model import check_body
from mjhover.numerics.floquet import display_names, display_order, mode_labels
from mjhover.spec import InsectSpec

#: What a study point computes: no eps sweep, no timestep-halving rerun, no derivative budget
#: and no product-of-Jacobians cross-check (none of them changes a number it reports).
STUDY_OPTIONS = Options(checks=False, lateral=False, budget=False, cross_check=False)
STUDY_OPTIONS_FREE = Options(checks=False, lateral=True, budget=False, cross_check=False)
#: (theory, the key of its values in the stability JSON)
THEORIES = (("floquet", "exponents"), ("averaged", "eigenvalues"),
            ("averaged_along_orbit", "eigenvalues"), ("lateral", "exponents"))
#: what a record keeps of each mode of the stability report's mode tables, beside its label
#: and exponent (the shape is left out)
MODE_TIMES = ("doubling_time_s", "half_life_s", "period_s")
#: the theory whose report section has no mode table (its modes have labels only)
UNTIMED = "averaged_along_orbit"
#: what a record keeps of the stability JSON's ``orbit``
ORBIT_KEYS = ("trim", "amplitudes")


def named_modes(values: np.ndarray, rows: list[dict] | None = None) -> dict[str, dict]:
    """The modes of one theory named as the tables name them: ``rho_1``, ``rho_2``, ... in
    :func:`~mjhover.numerics.floquet.display_order` (complex pairs first, the positive
    imaginary part first, then the real exponents from the most negative up: in a hover
    spectrum rho_1,2 the oscillatory pair, rho_3 the fast and rho_4 the slow subsidence).

    Each is ``{"label", "exponent"}`` plus, where ``rows`` (the stability report's mode
    table, in the order of ``values``) are given, its ``doubling_time_s`` or ``half_life_s``
    and ``period_s``; without rows the label is :func:`~mjhover.numerics.floquet.mode_labels`'s,
    the function the mode tables use."""
    values = np.asarray(values, dtype=complex)
    labels = mode_labels(values) if rows is None else [row["label"] for row in rows]
    out: dict[str, dict] = {}
    order = match(display_order(values), values)
    for name, i in zip(display_names(order.size), order, strict=True):
        entry: dict[str, Any] = {"label": labels[i], "exponent": values[i]}
        if rows is not None:
            entry.update({k: rows[i][k] for k in MODE_TIMES if k in rows[i]})
        out[name] = entry
    return out


def theory_summary(values: np.ndarray, key: str, extra: dict | None = None,
                   modes: list[dict] | None = None) -> dict:
    """The values of one theory with their largest |mu| = |exp(value)|, stability and named
    modes (:func:`named_modes`, with the report's mode table ``modes`` where it has one)."""
    values = np.asarray(values, dtype=complex)
    largest = float(np.max(np.exp(values.real))) if values.size else math.nan
    return {key: values, **(extra or {}), "max_abs_multiplier": largest,
            "stable": bool(largest < 1.0), "modes": named_modes(values, modes)}


def record_of(report: StabilityReport, params: dict[str, Any]) -> dict:
    """The study record of a stability report (see the module docstring)."""
    out: dict[str, Any] = {"params": dict(params), "converged": True, "message": "converged"}
    orbit = report.orbit.to_dict()
    out["orbit"] = {key: orbit[key] for key in ORBIT_KEYS}
    out["floquet"] = theory_summary(report.floquet["exponents"], "exponents",
                                    {"multipliers": report.floquet["multipliers"]},
                                    report.floquet["modes"])
    out["averaged"] = theory_summary(report.averaged["eigenvalues"], "eigenvalues",
                                     modes=report.averaged["modes"])
    out["averaged_along_orbit"] = theory_summary(report.averaged_along_orbit["eigenvalues"],
                                                 "eigenvalues")
    if report.lateral is not None:
        out["lateral"] = theory_summary(report.lateral["exponents"], "exponents",
                                        {"multipliers": report.lateral["multipliers"]},
                                        report.lateral["modes"])
    return out


def failed_record(params: dict[str, Any], message: str) -> dict:
    """The record of a point whose trim or orbit failed."""
    return {"params": dict(params), "converged": False, "message": message}


def analyse_point(spec: InsectSpec, params: dict[str, Any], body: str = "planar") -> dict:
    """The study record of ``spec`` with ``params`` (dotted keys) changed."""
    check_body(body)
    modified = spec.with_values(params)
    try:
        report = analyse(modified, STUDY_OPTIONS if body == "planar" else STUDY_OPTIONS_FREE)
    except (ConvergenceError, DivergenceError) as exc:
        return failed_record(params, str(exc))
    try:
        return record_of(report, params)
    finally:
        report.orbit.sim.close()   # its slot in the compiled backend's table, now


def _flattened(prefix: str, value: Any) -> dict[str, Any]:
    """A nested dict as dotted columns (``orbit.trim.free_flight.alpha_down_deg``)."""
    if not isinstance(value, dict):
        return {prefix: value}
    return {k: v for key, item in value.items()
            for k, v in _flattened(f"{prefix}.{key}", item).items()}


def flat_record(record: dict) -> dict[str, Any]:
    """One CSV row (plain JSON types): ``index``, ``mode`` and ``turns`` where the record has
    them, ``params.KEY``, ``converged``, ``message``; per theory ``THEORY.max_abs_multiplier``,
    ``THEORY.stable`` and for each mode rho_J in the tables' order (:func:`named_modes`)
    ``THEORY.rho_J.label``, ``.re``, ``.im`` and, but for the along-orbit average,
    ``.doubling_time_s``, ``.half_life_s``, ``.period_s`` (empty where the mode has none);
    then ``orbit.trim.*`` and ``orbit.amplitudes.*``. A failed point has no theory or orbit
    columns. A record written before records named their modes (and kept their times)
    gets its labels from its values, and no time columns."""
    record = to_jsonable(record)
    row: dict[str, Any] = {k: record[k] for k in ("index", "mode", "turns") if k in record}
    row.update({f"params.{k}": v for k, v in record["params"].items()})
    row["converged"] = record["converged"]
    row["message"] = record["message"]
    for theory, key in THEORIES:
        entry = record.get(theory)
        if entry is None:
            continue
        row[f"{theory}.max_abs_multiplier"] = entry["max_abs_multiplier"]
        row[f"{theory}.stable"] = entry["stable"]
        timed = "modes" in entry and theory != UNTIMED
        modes = entry.get("modes") or to_jsonable(named_modes(complex_values(entry[key])))
        for name, mode in modes.items():
            column = f"{theory}.{name}"
            row[f"{column}.label"] = mode["label"]
            row[f"{column}.re"] = mode["exponent"]["re"]
            row[f"{column}.im"] = mode["exponent"]["im"]
            if timed:
                row.update({f"{column}.{k}": mode.get(k) for k in MODE_TIMES})
    for key in ORBIT_KEYS:
        if key in record.get("orbit", {}):
            row.update(_flattened(f"orbit.{key}", record["orbit"][key]))
    return row
