"""The README's stability studies (section "Stability maps and parameter studies"), from a
checkout: ``python docs/studies/run_studies.py`` (about two minutes on two cores).

Each study is an ``mjhover continue`` or ``mjhover sweep`` command; this script runs them
into ``docs/studies/<study>/`` (resuming a sweep already there) and draws the figure of study
(b), the averaged model's error against the time-scale separation, from their points. Every
number is mjhover's own, quasi-steady, not CFD.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from mjhover.viz.plots import growth_rate

HERE = Path(__file__).resolve().parent
BASE = {"hawkmoth": (26.3, 121.0), "dronefly": (164.0, 112.123)}   # n (Hz), Phi (deg)
#: n -> k n, Phi -> Phi / k; beyond k = 2.5 (Phi below 48 deg) the hawkmoth has no orbit
FACTORS = {"hawkmoth": (0.8, 0.9, 1.0, 1.12, 1.25, 1.4, 1.6, 1.8, 2.0, 2.25, 2.5),
           "dronefly": (0.8, 0.9, 1.0, 1.25, 1.6, 2.0, 2.5, 3.2, 4.0)}


def mjhover(*args: str) -> None:
    print("$ mjhover", " ".join(args), flush=True)
    code = subprocess.run([sys.executable, "-m", "mjhover.cli", *args]).returncode
    if code not in (0, 1):     # 1: a branch that folds, or a point without an orbit
        raise SystemExit(code)


def frequency_points(insect: str) -> Path:
    """The CSV of study (b): the wingbeat frequency up, the stroke amplitude down, n Phi and
    so the reference velocity U = 2 Phi n r2 fixed."""
    n, phi = BASE[insect]
    path = HERE / f"b_{insect}_frequency.csv"
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["kinematics.frequency_hz", "kinematics.stroke_amplitude_deg"])
        for k in FACTORS[insect]:
            writer.writerow([repr(n * k), repr(phi / k)])
    return path


def records(folder: Path) -> list[dict]:
    return [json.loads(line) for line in (folder / "points.jsonl").read_text().splitlines()]


def error_scaling_figure(results: dict[str, list[dict]], path: Path) -> dict:
    """The averaged models' relative error in the largest growth rate against the wingbeat
    frequency relative to the built-in's, log-log, with power laws fitted from the built-in's
    frequency up."""
    fig = Figure(figsize=(6.8, 4.8), layout="constrained")
    ax = fig.subplots()
    fits = {}
    for (insect, recs), color in zip(results.items(), ("C0", "C3"), strict=False):
        n0 = BASE[insect][0]
        good = [r for r in recs if r["converged"]]
        k = np.array([r["params"]["kinematics.frequency_hz"] / n0 for r in good])
        for theory, marker, style in (("averaged", "s", "-"), ("averaged_along_orbit", "^", ":")):
            err = np.array([abs(growth_rate(r, theory) - growth_rate(r, "floquet"))
                            / abs(growth_rate(r, "floquet")) for r in good])
            upper = k >= 1.0   # the built-in's frequency and above
            slope = np.polyfit(np.log(k[upper]), np.log(err[upper]), 1)[0]
            fits[f"{insect}.{theory}"] = {"slope": float(slope), "k": k.tolist(),
                                          "rel_error": err.tolist()}
            label = (f"{insect}, {'Sun' if theory == 'averaged' else 'mean A(t)'}: "
                     f"error ~ n^{slope:.2f} (fit from 1x)")
            ax.loglog(k, err, marker + style, color=color, label=label)
    ax.set_xlabel("wingbeat frequency / the built-in's (n Phi fixed)")
    ax.set_ylabel("|averaged - Floquet| / |Floquet|, largest growth rate")
    ax.set_title("the averaged model's error against time-scale separation (QS)")
    ax.legend(fontsize=7)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    return fits


def main() -> None:
    # (a) the hawkmoth's wing roots moved through the centre of mass to behind it
    mjhover("continue", "hawkmoth", "--param", "body.wing_root_offset_body_lengths=0.2:-0.2",
            "--out", str(HERE / "a_hawkmoth_l1"))
    # (b) time-scale separation: n up, Phi down, n Phi fixed, both insects
    results = {}
    for insect in BASE:
        folder = HERE / f"b_{insect}_frequency"
        mjhover("sweep", insect, "--points", str(frequency_points(insect)), "--out", str(folder))
        results[insect] = records(folder)
    fits = error_scaling_figure(results, HERE / "b_error_scaling.png")
    (HERE / "b_error_scaling.json").write_text(json.dumps(fits, indent=2) + "\n")
    # (c) the body angle and the wing-mass ratio, both insects
    mjhover("sweep", "hawkmoth", "--param", "kinematics.body_angle_deg=25:55:7", "--out",
            str(HERE / "c_hawkmoth_body_angle"))
    mjhover("sweep", "dronefly", "--param", "kinematics.body_angle_deg=40:65:6", "--out",
            str(HERE / "c_dronefly_body_angle"))
    mjhover("sweep", "hawkmoth", "--param", "wing.mass_mg=5:95:7", "--out",
            str(HERE / "c_hawkmoth_wing_mass"))
    # beyond about 1.3 mg a wing (0.9 % of m) the dronefly's free orbit cannot lift it
    mjhover("sweep", "dronefly", "--param", "wing.mass_mg=0.05:1.25:7", "--out",
            str(HERE / "c_dronefly_wing_mass"))
    # (d) a 2-D stability map of the hawkmoth: wing-root offset and body angle
    mjhover("sweep", "hawkmoth", "--param", "body.wing_root_offset_body_lengths=-0.15:0.25:11",
            "--param", "kinematics.body_angle_deg=30:50:9", "--out",
            str(HERE / "d_hawkmoth_map"))


if __name__ == "__main__":
    main()
