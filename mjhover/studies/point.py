"""One point of a parameter study: the stability of an insect with some spec values changed.

:func:`analyse_point` runs :func:`mjhover.analysis.stability.analyse` on
``spec.with_values(params)``
(:data:`STUDY_OPTIONS`: without the checks, which change no number it keeps; with the 6-DoF
lateral exponents when ``body="free"``) and keeps what a study tabulates, in the stability
JSON's format:

* ``params``: the dotted keys and their values; ``converged``; ``message``;
* ``floquet``, ``averaged``, ``averaged_along_orbit`` and, with ``body="free"``, ``lateral``:
  each with its ``exponents`` (Floquet, lateral) or ``eigenvalues`` (the averaged models), per
  wingbeat, and ``max_abs_multiplier`` (the largest |mu|, with mu = exp(exponent) for the
  averaged models) and ``stable`` (every |mu| < 1). The symmetry multipliers (positions, yaw),
  1 by construction, are not among them.

A point whose trim or orbit fails is recorded with ``converged: false`` and the message; it
never raises an mjhover error (bad input, a :class:`~mjhover.core.errors.SpecError`, still does).
:func:`flat_record` flattens a record into one CSV row (:mod:`mjhover.studies.store` writes
the points files).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from mjhover.analysis.stability import Options, StabilityReport, analyse
from mjhover.core.errors import ConvergenceError, DivergenceError
from mjhover.core.io import to_jsonable
from mjhover.insect.model import check_body
from mjhover.spec import InsectSpec

#: What a study point computes: no eps sweep, no timestep-halving rerun, no derivative budget
#: and no product-of-Jacobians cross-check (none of them changes a number it reports).
STUDY_OPTIONS = Options(checks=False, lateral=False, budget=False, cross_check=False)
STUDY_OPTIONS_FREE = Options(checks=False, lateral=True, budget=False, cross_check=False)
#: (theory, the key of its values in the stability JSON)
THEORIES = (("floquet", "exponents"), ("averaged", "eigenvalues"),
            ("averaged_along_orbit", "eigenvalues"), ("lateral", "exponents"))


def theory_summary(values: np.ndarray, key: str, extra: dict | None = None) -> dict:
    """The values of one theory with their largest |mu| = |exp(value)| and stability."""
    values = np.asarray(values, dtype=complex)
    largest = float(np.max(np.exp(values.real))) if values.size else math.nan
    return {key: values, **(extra or {}), "max_abs_multiplier": largest,
            "stable": bool(largest < 1.0)}


def record_of(report: StabilityReport, params: dict[str, Any]) -> dict:
    """The study record of a stability report (see the module docstring)."""
    out: dict[str, Any] = {"params": dict(params), "converged": True, "message": "converged"}
    out["floquet"] = theory_summary(report.floquet["exponents"], "exponents",
                                    {"multipliers": report.floquet["multipliers"]})
    out["averaged"] = theory_summary(report.averaged["eigenvalues"], "eigenvalues")
    out["averaged_along_orbit"] = theory_summary(report.averaged_along_orbit["eigenvalues"],
                                                 "eigenvalues")
    if report.lateral is not None:
        out["lateral"] = theory_summary(report.lateral["exponents"], "exponents",
                                        {"multipliers": report.lateral["multipliers"]})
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


def flat_record(record: dict) -> dict[str, Any]:
    """One CSV row: ``index`` and ``mode`` where the record has them, ``params.KEY``,
    ``converged``, ``message``, and per theory
    ``THEORY.max_abs_multiplier``, ``THEORY.stable`` and ``THEORY.re_J``, ``THEORY.im_J``
    for each value J (plain JSON types; a failed point has no theory columns)."""
    row: dict[str, Any] = {"index": record["index"]} if "index" in record else {}
    row.update({"mode": record["mode"]} if "mode" in record else {})
    row.update({f"params.{k}": v for k, v in record["params"].items()})
    row["converged"] = record["converged"]
    row["message"] = record["message"]
    for theory, key in THEORIES:
        entry = record.get(theory)
        if entry is None:
            continue
        row[f"{theory}.max_abs_multiplier"] = entry["max_abs_multiplier"]
        row[f"{theory}.stable"] = entry["stable"]
        for j, value in enumerate(to_jsonable(list(entry[key]))):
            row[f"{theory}.re_{j + 1}"] = value["re"]
            row[f"{theory}.im_{j + 1}"] = value["im"]
    return row
