"""Text output: plain monospace tables and the stability report as text (presentation)."""

from __future__ import annotations

from mjhover.core.io import complex_value, complex_values
from mjhover.numerics.floquet import display_order
from mjhover.spec import air_load_label


def table(rows: list[list[str]], header: list[str]) -> str:
    """A plain monospace table."""
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    line = lambda r: "  ".join(str(c).ljust(w) for c, w in zip(r, widths, strict=True))  # noqa: E731
    return "\n".join([line(header), line(["-" * w for w in widths]), *map(line, rows)])


def _c(z: complex | dict) -> str:
    z = complex_value(z)
    if abs(z.imag) < 1e-12:
        return f"{z.real:+.4f}"
    return f"{z.real:+.4f} {'+' if z.imag >= 0 else '-'} {abs(z.imag):.4f}i"


def format_stability(report: dict) -> str:
    """The human-readable stability table of a
    :class:`~mjhover.analysis.stability.StabilityReport`'s ``to_dict()``."""
    name = report["insect"]
    aero = report.get("aero_model") or {"inflow": "none", "states": []}
    inflow = aero["inflow"] != "none"
    lag = aero.get("circulation", "quasi_steady") != "quasi_steady"
    model = _model_label(report)
    extras = [what for on, what in ((inflow, "a momentum inflow state"),
                                    (lag, "a Wagner lag of the circulation")) if on]
    lines = [f"{name}: hover stability, longitudinal, exponents per wingbeat (t+ = t/T, "
             f"T = {report['period_ms']:.3f} ms); quasi-steady aerodynamics"
             + (" with " + " and ".join(extras) if extras else "") + " (not CFD)", ""]
    rows = []

    def row(label: str, values) -> None:
        v = display_order(complex_values(values))
        rows.append([label, _c(v[0]).replace("+ ", "± ").replace("- ", "± "), _c(v[2]),
                     _c(v[3])])

    row(f"mjhover Floquet ({model})", report["floquet"]["exponents"])
    row(f"mjhover averaged, Sun's procedure ({model})", report["averaged"]["eigenvalues"])
    row(f"mjhover averaged, mean A(t) on the orbit ({model})",
        report["averaged_along_orbit"]["eigenvalues"])
    ref = report.get("reference")
    wu_sun = ref is not None and ref["kind"] == "wu_sun_2012"
    if wu_sun:
        row("Wu & Sun 2012 Floquet (CFD)", ref["floquet"])
        row("Wu & Sun 2012 averaged (CFD)", ref["averaged"])
    lines.append(table(rows, ["theory", "rho_1,2", "rho_3 (fast)", "rho_4 (slow)"]))
    note = (report.get("identity") or {}).get("note")
    if note:
        lines += ["", f"Spec: {note}."]
    if wu_sun:
        r = report["ratios_to_reference"]["floquet"]
        lines += ["", "mjhover Floquet / Wu & Sun Floquet: "
                  + ", ".join(f"{k} {v:.2f}" for k, v in r.items())]
        if report["identity"]["builtin"] == "hawkmoth" and not report["identity"]["model_changes"]:
            lines.append("  (for the bumblebee, whose CFD derivatives are published, "
                         "quasi-steady gives 0.44 of CFD's M_u and 1.9 times its Z_w: expect a "
                         "smaller growth rate and a faster slow mode; nothing is tuned to "
                         "match)")
        lines.append(f"  source: {ref['source']}")
    elif ref is not None:
        lines += ["", *_sun_xiong_block(report)]
    lines += ["", "Floquet modes (dimensional):"]
    mode_rows = []
    for m in report["floquet"]["modes"]:
        if complex_value(m["exponent"]).imag < -1e-12:
            continue
        times = []
        if "doubling_time_s" in m:
            times.append(f"doubles in {m['doubling_time_s']:.3f} s")
        if "half_life_s" in m:
            times.append(f"halves in {m['half_life_s']:.3f} s")
        if "period_s" in m:
            times.append(f"period {m['period_s']:.3f} s")
        shape = " ".join(f"{k}:{v['magnitude']:.2f}@{round(v['phase_deg']) + 0:d}"
                         for k, v in m["shape"].items())
        mode_rows.append([m["label"], _c(m["exponent"]), ", ".join(times), shape])
    lines.append(table(mode_rows, ["mode", "rho", "time scales", "shape |.|@phase (deg)"]))
    if aero["states"]:
        lines += ["", f"Air-load states in the monodromy: {', '.join(aero['states'])} "
                  "(docs/stateful-aero.md); their modes:"]
        for m in report["floquet"].get("aero_modes", []):
            relax = m["time_constant_wingbeats"]
            lines.append(f"  rho {_c(m['exponent'])}, multiplier {_c(m['multiplier'])}"
                         + (f", relaxes in {relax:.3f} wingbeats" if relax else ""))
    lat = report.get("lateral")
    if lat:
        # Wu & Sun 2012 studied only the longitudinal motion of their insects; nobody
        # published lateral exponents for the others
        where = "not given by Wu & Sun" if wu_sun else "no published lateral reference"
        lines += ["", f"Lateral exponents (6-DoF model; {where}): "
                  + ", ".join(_c(x) for x in lat["exponents"])]
        if lat.get("aero_modes"):
            lines.append("  and the lateral air-load states' modes: "
                         + ", ".join(_c(m["exponent"]) for m in lat["aero_modes"]))
    o = report["orbit"]
    a = o["amplitudes"]
    lines += ["", f"Orbit: residual {o['residual']:.2e} after {o['iterations']} Newton "
              f"iterations; oscillation u {a['u_over_U']:.4f} U, w {a['w_over_U']:.4f} U, "
              f"q {a['q_times_T']:.4f}/T, theta {a['theta_deg']:.3f} deg, "
              f"x {a['x_mm']:.3f} mm, z {a['z_mm']:.3f} mm",
              "  free-flight trim alpha_d/alpha_u/phi_bar = "
              + "/".join(f"{v:.2f}" for v in o["trim"]["free_flight"].values())
              + " deg; body-fixed " + "/".join(f"{v:.2f}" for v in
                                                o["trim"]["fixed_body"].values()) + " deg"]
    if "budget" in report["averaged"]:
        lines += ["", "Averaged derivatives by ingredient (Sun's non-dimensional units):",
                  _budget_table(report["averaged"], {"inflow": inflow, "lag": lag})]
    d = report["diagnostics"]
    lines += ["", "Diagnostics:",
              f"  orbit residual {d['orbit_residual']:.2e}",
              "  symmetry multipliers (x, z) "
              + ", ".join(_c(x) for x in d["symmetry_multipliers"])]
    if "monodromy_methods_rel_diff" in d:
        lines.append(f"  monodromy: FD of period map vs product of one-step Jacobians, rel. "
                     f"diff {d['monodromy_methods_rel_diff']:.2e}")
    if "eps_sweep_max_rel_spread" in d:
        lines += [f"  eps sweep {', '.join(d['eps_sweep'])}: max rel. spread "
                  f"{d['eps_sweep_max_rel_spread']:.2e}",
                  f"  timestep halved: max rel. change {d['timestep_halving_max_rel_change']:.2e}"
                  + (f", max abs. change {d['timestep_halving_max_abs_change']:.2e}"
                     if "timestep_halving_max_abs_change" in d else "")]
        if "timestep_halving" in d:
            lines += _halving_block(d["timestep_halving"], report["steps_per_wingbeat"],
                                    d["timestep_halving_sign_safety"])
    val = report.get("validation")
    if val:
        lines += ["", "Nonlinear validation (fit of once-per-wingbeat samples):"]
        vrows = []
        for mode, v in val.items():
            vrows.append([mode.replace("_", " "), f"{v['growth_rate_fit']:+.4f}",
                          f"{v['frequency_fit']:.4f}", f"{v['rel_error_floquet']:.2%}",
                          f"{v.get('rel_error_frequency', 0.0):.2%}",
                          f"{v['rel_error_averaged']:.2%}", str(v["wingbeats"])])
        lines.append(table(vrows, ["mode", "growth fit", "freq fit", "err vs Floquet",
                                   "freq err", "err vs averaged", "wingbeats"]))
    return "\n".join(lines)


def _pairs(changes: dict) -> list[tuple[str, dict]]:
    """The entries of ``diagnostics.timestep_halving``, a conjugate pair once
    (``rho_1,2``)."""
    items, out, j = list(changes.items()), [], 0
    while j < len(items):
        name, c = items[j]
        z = complex_value(c["exponent"])
        if (z.imag > 1e-12 and j + 1 < len(items)
                and abs(complex_value(items[j + 1][1]["exponent"]) - z.conjugate()) < 1e-12):
            out.append((f"{name},{items[j + 1][0].removeprefix('rho_')}", c))
            j += 2
        else:
            out.append((name, c))
            j += 1
    return out


def _halving_block(changes: dict, steps: int, safety: float) -> list[str]:
    """Per exponent, the change under timestep halving, and a warning for each growth rate
    whose sign the grid does not resolve (:func:`mjhover.analysis.stability.halving_changes`)."""
    rows, warnings = [], []
    for name, c in _pairs(changes):
        resolved = c["sign_resolved"]
        pm = (lambda z: _c(z).replace("+ ", "± ").replace("- ", "± ")) if "," in name else _c
        rows.append([name, pm(c["exponent"]), pm(c["halved"]), f"{c['abs_change']:.1e}",
                     f"{c['re_abs_change']:.1e}", f"{c['rel_change']:.1e}",
                     "resolved" if resolved else "NOT resolved"])
        if not resolved:
            re = complex_value(c["exponent"]).real
            warnings.append(
                f"  WARNING: the growth rate of {name} (Re {re:+.2e} per wingbeat) is within "
                f"{safety:g} x its change under timestep halving ({c['re_abs_change']:.1e}):")
            warnings.append("    its sign is not resolved (the numerics cannot tell whether the "
                            "mode grows or decays); raise simulation.steps_per_wingbeat")
    header = ["exponent", f"at {steps} steps", f"at {2 * steps}", "abs change", "Re change",
              "rel change", "sign of Re"]
    return ([f"  per exponent (the sign of Re is resolved where |Re| > {safety:g} x its "
             "change):"]
            + ["    " + x.rstrip() for x in table(rows, header).splitlines()] + warnings)


def _format_number(x: float | None, digits: int = 3) -> str:
    """``x`` to ``digits`` significant digits; ``-`` for a missing value."""
    return "-" if x is None else f"{x:.{digits}g}"


def _model_label(report: dict) -> str:
    """The report's air-load model, as :func:`~mjhover.spec.air_load_label` names it (a
    report without ``aero_model``, from before it existed, is quasi-steady)."""
    aero = report.get("aero_model") or {}
    return air_load_label(aero.get("inflow", "none"), aero.get("circulation", "quasi_steady"))


def _sun_xiong_block(report: dict) -> list[str]:
    """The bumblebee's comparison with Sun & Xiong 2005: derivatives and mode times."""
    ref, ratios = report["reference"], report["ratios_to_reference"]
    ours = report["averaged"]["derivatives"]
    names = list(ref["derivatives"])
    rows = [[f"mjhover ({_model_label(report)})", *(f"{ours[k]:+.3f}" for k in names)],
            [f"Sun & Xiong 2005 (CFD) [{ref['derivatives_tag']}]",
             *(f"{ref['derivatives'][k]:+.3f}" for k in names)],
            ["ratio", *(f"{ratios['derivatives'][k]:.2f}" for k in names)]]
    time_rows = []
    for label, key in (("oscillation doubles in", "oscillatory_doubling_time_s"),
                       ("oscillation period", "oscillatory_period_s"),
                       ("fast subsidence halves in", "fast_subsidence_half_life_s"),
                       ("slow subsidence halves in", "slow_subsidence_half_life_s")):
        time_rows.append([label, _format_number(ratios["floquet_mode_times_s"][key]),
                          _format_number(ratios["averaged_mode_times_s"][key]),
                          _format_number(ref["mode_times_s"][key]),
                          _format_number(ratios["averaged_mode_times"][key], 2)])
    return ["Averaged derivatives beside the published CFD ones:",
            table(rows, ["", *names]), "",
            "Mode times (s):",
            table(time_rows, ["", "mjhover Floquet", "mjhover averaged", "Sun & Xiong (CFD)",
                              "averaged / CFD"]),
            f"  source: {ref['source']}; derivatives {ref['derivatives_note']}"]


def _budget_table(averaged: dict, states: dict[str, bool] | None = None) -> str:
    """The derivative budget's table; the rows of the air-load states (``inflow``, ``lag``:
    0 without them) only where ``states`` says the model has them."""
    names = list(averaged["derivatives"])
    states = states or {}
    rows = [[part.replace("_", " "), *(f"{v[k]:+.4f}" for k in names)]
            for part, v in averaged["budget"].items() if states.get(part, part not in
                                                                     ("inflow", "lag"))]
    rows.append(["total", *(f"{averaged['derivatives'][k]:+.4f}" for k in names)])
    return table(rows, ["ingredient", *names])


def format_calibration(result: dict) -> str:
    """The calibration experiment (:func:`mjhover.studies.calibration.experiment`) as tables: each
    variant's fit to the bumblebee, then the held-out errors against Wu & Sun 2012."""
    lines = [f"Calibration: quasi-steady corrections fitted to {result['fitted_to']},",
             f"tested out of sample against {result['held_out_against']}.", ""]
    fits = [["uncorrected", "-", f"{result['uncorrected']['residual_norm']:.3f}"]]
    for name, v in result["variants"].items():
        if "params" not in v:
            fits.append([name, f"failed: {v['message']}", "-"])
            continue
        params = ", ".join(f"{k} {x:.3f}" for k, x in v["params"].items())
        fits.append([name, params, f"{v['residual_norm']:.3f}"])
    lines += ["Fit to the bumblebee's nine CFD derivatives (residual norm, Sun's units):",
              table(fits, ["variant", "fitted corrections", "residual"]), "",
              "Held out: relative error against Wu & Sun 2012 (Re rho_1,2 / Im rho_1,2 / "
              "rho_3 / rho_4):"]
    rows = []
    cases = [("uncorrected", result["uncorrected"]["held_out"])]
    cases += [(name, v["held_out"]) for name, v in result["variants"].items()
              if "held_out" in v]
    for name, held in cases:
        for insect, entry in held.items():
            if not entry["hovers"]:
                rows.append([name, insect, "does not hover", ""])
                continue
            rows.append([name, insect] + [
                " / ".join(f"{x:.2f}" for x in entry[theory]["rel_errors"].values())
                for theory in ("floquet", "averaged")])
    lines.append(table(rows, ["variant", "insect", "Floquet", "averaged"]))
    failed = [f"  {name}, {insect}: {entry['message']}" for name, held in cases
              for insect, entry in held.items() if not entry["hovers"]]
    if failed:
        lines += ["", "Why an insect does not hover with a variant's corrections:", *failed]
    lines += ["", f"Shipped as the correction set {result['shipped_set']!r}: variant "
              f"{result['shipped']!r} (never applied by default)."]
    return "\n".join(lines)
