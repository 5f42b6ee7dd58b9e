"""Ours over CFD for every reference insect and air-load model: docs/stateful-aero.md
sections 3 and 9.

For the dronefly and the hawkmoth (Wu & Sun 2012, Table 1: the Floquet and the averaged
exponents per wingbeat) and the bumblebee (Sun & Xiong 2005: nine derivatives and four mode
times), with each air-load model (quasi-steady, the momentum inflow, the Wagner lag, both),
the stability analysis' ratios to the published values, the air-load modes' exponents, and a
distance to CFD: the mean over the insect's ratios of |ln r|, with 1 added for a ratio of the
wrong sign (so a sign error weighs as much as a factor e). Run from the repository root
(about 20 s with the C backend):

    python docs/stateful_aero.py                 # prints the tables (markdown)
    python docs/stateful_aero.py --json          # the same numbers as JSON
    python docs/stateful_aero.py --calibration   # section 3.1: mjhover calibrate's
                                                 # experiment with the inflow (about a minute)
    python docs/stateful_aero.py --calibration --circulation wagner [--inflow none]
                                                 # section 9.1: the same on the lag
"""

from __future__ import annotations

import json
import math
import sys

from mjhover import load_spec
from mjhover.analysis.stability import Options, analyse
from mjhover.core.io import to_jsonable
from mjhover.spec import air_load_label

INSECTS = ("dronefly", "hawkmoth", "bumblebee")
#: the air-load models compared: (aero.inflow, aero.circulation)
MODELS = (("none", "quasi_steady"), ("momentum", "quasi_steady"), ("none", "wagner"),
          ("momentum", "wagner"))
TABLE1 = ("re_rho_1_2", "im_rho_1_2", "rho_3_fast", "rho_4_slow")
TIMES = ("oscillatory_doubling_time_s", "oscillatory_period_s", "fast_subsidence_half_life_s",
         "slow_subsidence_half_life_s")
#: what a ratio of the wrong sign adds to its |ln r| in the distance
WRONG_SIGN = 1.0


def distance(ratios: list[float]) -> float:
    """Mean |ln r| over the ratios, plus WRONG_SIGN for each negative one."""
    return sum(abs(math.log(abs(r))) + (WRONG_SIGN if r < 0 else 0.0) for r in ratios) / len(
        ratios)


def ratios_of(report) -> dict[str, float]:
    """The report's ratios to its CFD reference, flat: ``floquet.re_rho_1_2`` ..."""
    r = report.ratios_to_reference
    if report.reference["kind"] == "wu_sun_2012":
        return {f"{theory}.{k}": r[theory][k] for theory in ("floquet", "averaged")
                for k in TABLE1}
    out = {f"derivatives.{k}": v for k, v in r["derivatives"].items()}
    for theory in ("floquet", "averaged"):
        out.update({f"{theory}.{k}": r[f"{theory}_mode_times"][k] for k in TIMES})
    return out


def run() -> dict:
    options = Options(checks=False, lateral=False)
    out: dict = {}
    for name in INSECTS:
        for inflow, circulation in MODELS:
            spec = load_spec(name).with_values({"aero.inflow": inflow,
                                                "aero.circulation": circulation})
            report = analyse(spec, options)
            try:
                ratios = ratios_of(report)
                aero = [m["exponent"] for m in report.floquet["aero_modes"]]
                out.setdefault(name, {})[air_load_label(inflow, circulation)] = {
                    "ratios": ratios, "distance": distance(list(ratios.values())),
                    "aero_exponents": aero}
            finally:
                report.orbit.sim.close()
    return out


def markdown(result: dict) -> str:
    lines = ["Wu & Sun 2012 (ours over CFD, per wingbeat):", "",
             "| insect | model | theory | Re rho_1,2 | Im rho_1,2 | rho_3 fast | rho_4 slow |",
             "|---|---|---|---|---|---|---|"]
    for name in ("dronefly", "hawkmoth"):
        for inflow, entry in result[name].items():
            for theory in ("floquet", "averaged"):
                values = " | ".join(f"{entry['ratios'][f'{theory}.{k}']:.2f}" for k in TABLE1)
                lines.append(f"| {name} | {inflow} | {theory} | {values} |")
    lines += ["", "Sun & Xiong 2005, bumblebee (ours over CFD):", "",
              "| model | Xu | Xw | Xq | Zu | Zw | Zq | Mu | Mw | Mq |", "|---|" + "---|" * 9]
    for inflow, entry in result["bumblebee"].items():
        values = " | ".join(f"{v:.2f}" for k, v in entry["ratios"].items()
                            if k.startswith("derivatives."))
        lines.append(f"| {inflow} | {values} |")
    lines += ["", "| model | theory | doubling time | period | fast half-life | "
              "slow half-life |", "|---|---|---|---|---|---|"]
    for inflow, entry in result["bumblebee"].items():
        for theory in ("floquet", "averaged"):
            values = " | ".join(f"{entry['ratios'][f'{theory}.{k}']:.2f}" for k in TIMES)
            lines.append(f"| {inflow} | {theory} | {values} |")
    lines += ["", "Distance to CFD (mean |ln ratio|, +1 per wrong sign) and the air-load modes:",
              "", "| insect | model | distance | air-load exponents per wingbeat |",
              "|---|---|---|---|"]
    for name in INSECTS:
        for inflow, entry in result[name].items():
            aero = ", ".join(f"{complex(z).real:.3f}" for z in entry["aero_exponents"]) or "-"
            lines.append(f"| {name} | {inflow} | {entry['distance']:.3f} | {aero} |")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    if "--calibration" in argv:
        from mjhover.studies.calibration import experiment
        from mjhover.viz.text import format_calibration

        def flag(name: str, default: str) -> str:
            return argv[argv.index(name) + 1] if name in argv else default

        circulation = flag("--circulation", "quasi_steady")
        result = experiment(progress=None, circulation=circulation,
                            inflow=flag("--inflow", "momentum" if circulation == "quasi_steady"
                                        else "none"))
        print(json.dumps(to_jsonable(result), indent=1) if "--json" in argv
              else format_calibration(result))
        return 0
    result = run()
    print(json.dumps(to_jsonable(result), indent=1) if "--json" in argv else markdown(result))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
