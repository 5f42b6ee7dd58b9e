"""Hover stability of an insect: Floquet, the averaged models, and their checks.

:func:`analyse` runs the whole chain on the planar (longitudinal) model: body-fixed trim ->
periodic orbit -> monodromy by finite differences of the period map -> Floquet exponents and
modes; the monodromy again as the product of one-step Jacobians; an eps sweep and a
timestep-halved rerun; Sun's averaged model and the cycle average of A(t); optionally the
6-DoF orbit for the lateral exponents and the nonlinear validation. Exponents are per wingbeat
(t+ = t/T) unless a key says ``per_s``.

The timestep-halved rerun (``diagnostics.timestep_halving``: per exponent the absolute and
relative change and whether the growth rate's sign is resolved, :func:`halving_changes`)
covers the longitudinal exponents only: the lateral ones would need a second 6-DoF orbit at
twice the steps, the dearest stage of the analysis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import optimize
from tqdm import tqdm

from mjhover.analysis.averaged import (
    along_orbit_matrix,
    derivative_budget,
    inertial_derivatives,
    inflow_derivatives,
    reference_scales,
    sun_derivatives,
    system_matrix,
)
from mjhover.analysis.monodromy import finite_difference_monodromy, product_monodromy
from mjhover.analysis.orbit import OrbitGuess, OrbitResult, find_orbit, orbit_unknowns
from mjhover.analysis.reference import identify, reference_for
from mjhover.analysis.trim import TrimResult, body_fixed_trim
from mjhover.analysis.validation import fit_mode, fly_perturbed
from mjhover.core.errors import require_positive
from mjhover.core.io import to_jsonable
from mjhover.insect.bodystate import LATERAL, LONGITUDINAL, REDUCED
from mjhover.numerics.floquet import (
    FloquetResult,
    display_names,
    display_order,
    exponents,
    mode_labels,
    mode_shape,
    sort_order,
    split_modes,
)
from mjhover.physics.simulator import Simulator
from mjhover.spec import InsectSpec

EPS = 1e-6
EPS_SWEEP = (1e-4, 1e-5, 1e-6, 1e-7)
#: a growth rate's sign counts as resolved when |Re rho| > SIGN_SAFETY * |Re change under
#: timestep halving| (:func:`halving_changes` argues the factor)
SIGN_SAFETY = 2.0


@dataclass(frozen=True)
class Options:
    validate: bool = False
    checks: bool = True        # eps sweep and timestep halving
    lateral: bool = True       # 6-DoF orbit and lateral exponents
    budget: bool = True        # the averaged derivatives split by ingredient
    cross_check: bool = True   # the monodromy again, as the product of one-step Jacobians
    eps: float = EPS
    backend: str = "auto"      # aerodynamics backend: auto, c or numpy

    def __post_init__(self) -> None:
        require_positive("eps", self.eps)   # the monodromy's finite-difference step


def sorted_values(values: np.ndarray) -> np.ndarray:
    values = np.asarray(values, dtype=complex)
    return values[sort_order(values)]


def match(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Indices into b of the values nearest a, one to one (so sorting can never mismatch)."""
    a, b = np.asarray(a, dtype=complex), np.asarray(b, dtype=complex)
    rows, cols = optimize.linear_sum_assignment(np.abs(a[:, None] - b[None, :]))
    return cols[np.argsort(rows)]


def _rel_change(a: np.ndarray, b: np.ndarray) -> float:
    """Largest |a_j - b_j| / |a_j| over one-to-one matched exponents."""
    a, b = np.asarray(a, dtype=complex), np.asarray(b, dtype=complex)
    b = b[match(a, b)]
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(a), 1e-12)))


def halving_changes(coarse: np.ndarray, fine: np.ndarray,
                    safety: float = SIGN_SAFETY) -> dict[str, dict]:
    """Per exponent, what halving the timestep changed: ``coarse`` the exponents at N steps
    per wingbeat, ``fine`` at 2N (per wingbeat, any order).

    Keyed ``rho_1``, ``rho_2``, ... in :func:`~mjhover.numerics.floquet.display_order` (the
    tables' names, :func:`~mjhover.numerics.floquet.display_names`); each fine value is
    matched one to one to a coarse one (:func:`match`), so a conjugate pair gives two entries
    with the same changes. Each entry: ``exponent`` (at N), ``halved`` (at 2N),
    ``abs_change`` = |halved - exponent|, ``re_abs_change`` = |Re halved - Re exponent|,
    ``rel_change`` = ``abs_change`` / |exponent| and ``sign_resolved``: whether the numerics
    tell the growth rate's sign (growing or decaying), |Re exponent| > ``safety`` *
    ``re_abs_change``.

    Why a factor 2: if halving the timestep at least halves the error, |e(2N)| <= |e(N)| / 2
    (any method of order p >= 1 in its asymptotic range: e(2N) = 2^-p e(N)), the change
    d = |e(N) - e(2N)| >= |e(N)| / 2, so the error left at N is at most 2 d. A growth rate
    farther than 2 d from zero therefore has the converged value's sign; one within 2 d may
    have either. The premise needs the asymptotic range: where a step does not resolve a sign
    switch (the hawkmoth's rotational force at 200 to 400 uniform steps, docs/checks.md 2.7) the
    error need not fall at every halving (there Re rho_1,2 moved away from its converged
    value from 200 to 400 steps), a halving can understate it, and only a much finer grid
    shows it. A relative change cannot say this: near a stability boundary Re rho is near 0,
    and the largest relative change is set by the large exponents.
    """
    a = display_order(np.asarray(coarse, dtype=complex))
    fine = np.asarray(fine, dtype=complex)
    b = fine[match(a, fine)]
    out: dict[str, dict] = {}
    for name, x, y in zip(display_names(a.size), a, b, strict=True):
        d_re = abs(x.real - y.real)
        out[name] = {"exponent": complex(x), "halved": complex(y),
                     "abs_change": float(abs(x - y)), "re_abs_change": float(d_re),
                     "rel_change": float(abs(x - y) / max(abs(x), 1e-12)),
                     "sign_resolved": bool(abs(x.real) > safety * d_re)}
    return out


def mode_table(rho: np.ndarray, vectors: np.ndarray, names: tuple[str, ...],
               period_s: float) -> list[dict]:
    """Labels, exponents per wingbeat and per second, dimensional times and mode shapes."""
    labels = mode_labels(rho)
    rows = []
    for r, label, vec in zip(rho, labels, vectors.T, strict=True):
        per_s = r / period_s
        row = {"label": label, "exponent": r, "exponent_per_s": per_s,
               "shape": mode_shape(vec, names)}
        if per_s.real > 0:
            row["doubling_time_s"] = float(np.log(2) / per_s.real)
        elif per_s.real < 0:
            row["half_life_s"] = float(np.log(2) / -per_s.real)
        if abs(per_s.imag) > 0:
            row["period_s"] = float(2 * np.pi / abs(per_s.imag))
        rows.append(row)
    return rows


def _floquet_of(orbit: OrbitResult, eps: float) -> tuple[np.ndarray, object, object]:
    """The monodromy (:func:`~mjhover.analysis.periods.coordinates`), the body's modes and the
    air-load states' modes (none with quasi-steady air loads): of the dynamic block (reduced
    state and air-load states), the modes that lie most in the air-load states are theirs."""
    M = finite_difference_monodromy(orbit, eps)
    n_body = len(REDUCED[orbit.sim.body])
    n = n_body + len(orbit.sim.aero_states)
    body, aero = split_modes(exponents(M[:n, :n]), list(range(n_body, n)), n - n_body)
    return M, body, aero


def _aero_modes(aero, names: tuple[str, ...], period_s: float,
                body: tuple[str, ...] = LONGITUDINAL) -> list[dict]:
    """The air-load states' modes: exponent and multiplier per wingbeat, e-folding time, and
    ``share``, the part of the eigenvector's squared norm in the air-load states (those of
    ``names`` not in ``body``; what picked it: near 1 for a mode of the air alone)."""
    rows = [i for i, name in enumerate(names) if name not in body]
    out = []
    for rho, mu, vec in zip(aero.exponents, aero.multipliers, aero.vectors.T, strict=True):
        weight = np.abs(vec) ** 2
        out.append({"exponent": rho, "multiplier": mu, "exponent_per_s": rho / period_s,
                    "time_constant_wingbeats": float(-1 / rho.real) if rho.real < 0 else None,
                    "share": float(weight[rows].sum() / weight.sum()),
                    "shape": mode_shape(vec, names)})
    return out


@dataclass
class StabilityReport:
    """The stability analysis of one insect (:func:`analyse`).

    ``trim`` and ``orbit`` are the body-fixed trim and the planar hover orbit as result
    objects; the other sections are dicts keyed as the README's table says, holding numpy
    values (complex exponents, arrays). :meth:`to_dict` is the stability JSON in plain JSON
    types (``json.dumps`` takes it; ``mjhover stability --json`` prints exactly it).
    Exponents are per wingbeat (t+ = t/T) unless a key says ``per_s``.
    """

    insect: str
    period_ms: float
    steps_per_wingbeat: int
    trim: TrimResult
    orbit: OrbitResult
    floquet: dict
    averaged: dict
    averaged_along_orbit: dict
    diagnostics: dict
    identity: dict | None = None
    lateral: dict | None = None
    reference: dict | None = None
    ratios_to_reference: dict | None = None
    validation: dict | None = None

    def aero_model(self) -> dict:
        """The air-load model: ``inflow`` (``aero.inflow``), ``circulation``
        (``aero.circulation``) and ``states``, the air-load states the monodromy holds beside
        the body's (docs/stateful-aero.md)."""
        sim = self.orbit.sim
        return {"inflow": sim.spec.aero.inflow, "circulation": sim.spec.aero.circulation,
                "states": list(sim.aero_states)}

    def to_dict(self) -> dict:
        """The stability JSON: plain dicts, lists, str, int, float, bool and None (complex
        numbers as ``{"re": .., "im": ..}``, non-finite numbers as None;
        :func:`mjhover.core.io.to_jsonable`)."""
        out = {"insect": self.insect, "period_ms": self.period_ms,
               "steps_per_wingbeat": self.steps_per_wingbeat,
               "state_order": list(LONGITUDINAL), "aero_model": self.aero_model(),
               "trim": self.trim.to_dict(),
               "orbit": self.orbit.to_dict(), "floquet": self.floquet,
               "averaged": self.averaged, "averaged_along_orbit": self.averaged_along_orbit,
               "diagnostics": self.diagnostics}
        for key in ("identity", "lateral", "reference", "ratios_to_reference", "validation"):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        return to_jsonable(out)


def analyse(spec: InsectSpec, options: Options | None = None,
            progress: bool | None = False, guess: OrbitGuess | None = None
            ) -> StabilityReport:
    """The stability analysis of one insect (see the module docstring and the README).

    ``progress`` shows a bar of the analysis' stages on stderr (None: only on a terminal).
    ``guess`` starts the shooting of the planar orbit there (a continuation's prediction:
    :class:`mjhover.analysis.orbit.OrbitGuess`); the orbit found is the same, to the shooting
    tolerance.
    """
    options = options or Options()
    stages = 6 + 2 * options.checks + options.lateral + options.validate
    with tqdm(total=stages, desc=f"{spec.name} stability", unit="stage", leave=False,
              disable=None if progress is None else not progress) as bar:
        return _analyse(spec, options, bar, guess)


def _analyse(spec: InsectSpec, options: Options, bar: tqdm,
             guess: OrbitGuess | None) -> StabilityReport:
    sim = Simulator(spec, "planar", backend=options.backend)
    try:
        return _analyse_on(sim, spec, options, bar, guess)
    except BaseException:
        sim.close()   # a failed analysis frees its table slot now; a report keeps its sim
        raise


def _analyse_on(sim: Simulator, spec: InsectSpec, options: Options, bar: tqdm,
                guess: OrbitGuess | None) -> StabilityReport:
    def stage(name: str) -> None:
        bar.set_postfix_str(name, refresh=False)
        bar.update()

    period_s = sim.period * 1e-3
    fixed = body_fixed_trim(sim)
    stage("trim")
    orbit = find_orbit(sim, fixed, guess=guess)
    stage("limit cycle")
    M, fl, aero_fl = _floquet_of(orbit, options.eps)
    states = LONGITUDINAL + sim.aero_states   # the monodromy's dynamic coordinates
    n = len(states)
    symmetry = sorted_values(np.linalg.eigvals(M[n:, n:]))
    stage("monodromy")
    # the product of one-step Jacobians covers the body state, not the air-load states
    product = product_monodromy(orbit) if options.cross_check and not sim.aero_states else None
    stage("one-step Jacobians")

    floquet = {
        "exponents": fl.exponents,
        "multipliers": fl.multipliers,
        "exponents_per_s": fl.exponents / period_s,
        "modes": mode_table(fl.exponents, fl.vectors, states, period_s),
        "monodromy": M[:n, :n],
        "states": list(states),
        "aero_modes": _aero_modes(aero_fl, states, period_s),
    }
    scales = reference_scales(sim, fixed.kinematics)
    inertia = inertial_derivatives(sim, fixed.kinematics, scales)   # shared with the budget
    inflow = inflow_derivatives(sim, fixed.kinematics, scales)        # and so is this
    derivatives = sun_derivatives(sim, fixed.kinematics, scales, inertia=inertia, inflow=inflow)
    A = system_matrix(derivatives, scales.m_plus, scales.Iy_plus, scales.g_plus)
    eig, vec = np.linalg.eig(A)
    order = sort_order(eig)
    averaged = {
        "eigenvalues": eig[order],
        "derivatives": derivatives,
        **({"budget": derivative_budget(sim, fixed.kinematics, scales, inertia=inertia,
                                        inflow=inflow)}
           if options.budget else {}),
        "m_plus": scales.m_plus, "Iy_plus": scales.Iy_plus, "g_plus": scales.g_plus,
        "Iy_body_mg_mm2": scales.Iy_body, "Iy_insect_mg_mm2": scales.Iy_insect,
        "reference_velocity_m_s": scales.U,
        "matrix": A,
        "modes": mode_table(eig[order], vec[:, order], LONGITUDINAL, period_s),
    }
    stage("averaged model")
    A_orbit = along_orbit_matrix(orbit)
    stage("A(t) along the orbit")
    along_orbit = {"eigenvalues": sorted_values(np.linalg.eigvals(A_orbit)), "matrix": A_orbit}
    if sim.aero_states:   # the air-load states' eigenvalues apart, as the Floquet modes
        eig_t, vec_t = np.linalg.eig(A_orbit)
        body_t, aero_t = split_modes(FloquetResult(np.exp(eig_t), eig_t, vec_t),
                                     list(range(len(LONGITUDINAL), n)), len(sim.aero_states))
        along_orbit.update(eigenvalues=sorted_values(body_t.exponents),
                           aero_eigenvalues=sorted_values(aero_t.exponents))
    diagnostics = {
        "orbit_residual": orbit.residual,
        "symmetry_multipliers": symmetry,
        "symmetry_coupling": float(np.max(np.abs(M[:n, n:]))),
    }
    if product is not None:
        diagnostics["monodromy_methods_rel_diff"] = float(np.linalg.norm(product - M)
                                                          / np.linalg.norm(M))
    if options.checks:
        sweep = {}
        for eps in EPS_SWEEP:
            sweep[f"{eps:g}"] = (fl if eps == options.eps else _floquet_of(orbit, eps)[1]
                                 ).exponents
        diagnostics["eps_sweep"] = sweep
        diagnostics["eps_sweep_max_rel_spread"] = max(
            _rel_change(fl.exponents, v) for v in sweep.values())
        stage("eps sweep")
        fine_spec = spec.with_values(
            {"simulation.steps_per_wingbeat": 2 * spec.simulation.steps_per_wingbeat})
        fine = Simulator(fine_spec, "planar", backend=options.backend)
        try:
            fine_orbit = find_orbit(fine, body_fixed_trim(fine),
                                    guess=OrbitGuess(orbit_unknowns(orbit)))
            fine_rho = _floquet_of(fine_orbit, options.eps)[1].exponents
        finally:
            fine.close()   # its slot in the compiled backend's table
        diagnostics["timestep_halved_exponents"] = fine_rho
        changes = halving_changes(fl.exponents, fine_rho)
        diagnostics["timestep_halving_max_rel_change"] = max(
            c["rel_change"] for c in changes.values())   # _rel_change, from the same match
        diagnostics["timestep_halving_max_abs_change"] = max(
            c["abs_change"] for c in changes.values())
        diagnostics["timestep_halving"] = changes
        diagnostics["timestep_halving_sign_safety"] = SIGN_SAFETY
        stage("timestep halved")
    report = StabilityReport(insect=spec.name, period_ms=sim.period,
                             steps_per_wingbeat=sim.steps_per_wingbeat, trim=fixed, orbit=orbit,
                             floquet=floquet, averaged=averaged,
                             averaged_along_orbit=along_orbit, diagnostics=diagnostics)
    if options.lateral:
        report.lateral = _lateral(spec, orbit, fl.exponents, options, period_s)
        stage("6-DoF lateral")
    report.identity = identify(spec).to_dict()
    ref = reference_for(spec)
    if ref is not None:
        report.reference = ref
        report.ratios_to_reference = _ratios(fl.exponents, eig[order], derivatives, scales,
                                             period_s, ref)
    if options.validate:
        report.validation = _validate(orbit, fl, eig[order])
        stage("nonlinear validation")
    return report


def _lateral(spec: InsectSpec, planar: OrbitResult, longitudinal: np.ndarray,
             options: Options, period_s: float) -> dict:
    """The 6-DoF orbit (shot from the planar one) and its lateral exponents."""
    sim = Simulator(spec, "free", backend=options.backend)
    try:
        orbit = find_orbit(sim, planar.fixed_body_trim,
                           guess=OrbitGuess(orbit_unknowns(planar)))
        M = _floquet_of(orbit, options.eps)[0]
        aero = sim.aero_states
        symmetric = sim.symmetric_air_states
    finally:
        sim.close()
    names = REDUCED["free"] + aero
    antisymmetric = tuple(x for x in aero if x not in symmetric)
    # the symmetric air-load states are longitudinal, the lag's antisymmetric ones lateral
    lon = [names.index(x) for x in LONGITUDINAL + symmetric]
    lat = [names.index(x) for x in LATERAL + antisymmetric]
    lat_result, lat_aero = split_modes(exponents(M[np.ix_(lat, lat)]),
                                       list(range(len(LATERAL), len(lat))), len(antisymmetric))
    lon_rho = split_modes(exponents(M[np.ix_(lon, lon)]),
                          list(range(len(LONGITUDINAL), len(lon))), len(symmetric))[0].exponents
    k = len(names)
    return {
        "exponents": lat_result.exponents,
        "multipliers": lat_result.multipliers,
        "modes": mode_table(lat_result.exponents, lat_result.vectors, LATERAL + antisymmetric,
                            period_s),
        "state_order": list(LATERAL + antisymmetric),
        **({"aero_modes": _aero_modes(lat_aero, LATERAL + antisymmetric, period_s,
                                      LATERAL)} if antisymmetric else {}),
        "orbit_residual": orbit.residual,
        "symmetry_multipliers": sorted_values(np.linalg.eigvals(M[k:, k:])),
        "longitudinal_lateral_coupling": float(max(np.max(np.abs(M[np.ix_(lon, lat)])),
                                                   np.max(np.abs(M[np.ix_(lat, lon)])))),
        "longitudinal_rel_diff_vs_planar": _rel_change(longitudinal, lon_rho),
    }


def mode_components(values: np.ndarray) -> dict[str, float]:
    """The four numbers a comparison with Table 1 takes from a longitudinal spectrum: the
    oscillatory pair's real and imaginary parts, the fast and the slow subsidence."""
    v = display_order(np.asarray(values))
    return {"re_rho_1_2": float(v[0].real), "im_rho_1_2": float(v[0].imag),
            "rho_3_fast": float(v[2].real), "rho_4_slow": float(v[3].real)}


def _exponent_ratios(ours: np.ndarray, theirs: np.ndarray) -> dict[str, float]:
    """Ours over theirs, mode by mode (:func:`mode_components`)."""
    ref = mode_components(theirs)
    return {k: v / ref[k] for k, v in mode_components(ours).items()}


def mode_times(exponents_per_s: np.ndarray) -> dict[str, float | None]:
    """The oscillatory mode's doubling time (None when it decays) and period, and the
    subsidences' half-lives (None when they grow), in s."""
    pair, _, fast, slow = display_order(np.asarray(exponents_per_s, dtype=complex))
    return {"oscillatory_doubling_time_s": float(np.log(2) / pair.real) if pair.real > 0
            else None,
            "oscillatory_period_s": float(2 * np.pi / abs(pair.imag)) if pair.imag else None,
            "fast_subsidence_half_life_s": float(np.log(2) / -fast.real) if fast.real < 0
            else None,
            "slow_subsidence_half_life_s": float(np.log(2) / -slow.real) if slow.real < 0
            else None}


def _ratios(floquet: np.ndarray, averaged: np.ndarray, derivatives: dict[str, float],
            scales, period_s: float, ref: dict) -> dict:
    """Ours over the published values, for the kind of reference ``ref`` is."""
    if ref["kind"] == "wu_sun_2012":
        return {theory: _exponent_ratios(ours, ref[theory])
                for theory, ours in (("floquet", floquet), ("averaged", averaged))}
    out: dict = {"derivatives": {k: derivatives[k] / v for k, v in ref["derivatives"].items()},
                 "m_plus": scales.m_plus / ref["m_plus"],
                 "Iy_plus": scales.Iy_plus / ref["Iy_plus"],
                 "g_plus": scales.g_plus / ref["g_plus"]}
    for theory, ours in (("floquet", floquet), ("averaged", averaged)):
        per_s = np.asarray(ours) / period_s
        times = mode_times(per_s)
        out[f"{theory}_per_s"] = _exponent_ratios(per_s, ref["averaged_exponents_per_s"])
        out[f"{theory}_mode_times_s"] = times
        out[f"{theory}_mode_times"] = {
            k: (None if v is None else v / ref["mode_times_s"][k]) for k, v in times.items()}
    return out


def _validate(orbit: OrbitResult, fl, averaged: np.ndarray) -> dict:
    out = {}
    labels = mode_labels(fl.exponents)
    partner = np.asarray(averaged, dtype=complex)[match(fl.exponents, averaged)]
    for j, rho in enumerate(fl.exponents):
        if rho.imag < -1e-12:
            continue   # the conjugate of a pair already flown
        samples = fly_perturbed(orbit, fl.vectors[:, j])
        fit = fit_mode(samples, complex(rho))
        avg = partner[j]
        entry = {
            "floquet_exponent": rho,
            "averaged_exponent": avg,
            "growth_rate_fit": fit.growth_rate,
            "frequency_fit": fit.frequency,
            "wingbeats": fit.wingbeats,
            "rel_error_floquet": abs(fit.growth_rate - rho.real) / abs(rho.real),
            "rel_error_averaged": abs(fit.growth_rate - avg.real) / abs(avg.real),
            "samples": samples,
            "fitted": fit.fitted,
        }
        if abs(rho.imag) > 1e-12:
            entry["rel_error_frequency"] = abs(fit.frequency - rho.imag) / abs(rho.imag)
            entry["rel_error_frequency_averaged"] = abs(fit.frequency - avg.imag) / abs(avg.imag)
        key = labels[j].replace(" ", "_")
        out[key if key not in out else f"{key}_{j}"] = entry
    return out
