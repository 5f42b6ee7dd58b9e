"""Issue 21's acceptance figures: the hawkmoth's Neimark-Sacker boundary at default settings
against the same model on a 3200-step grid.

    python docs/boundary_convergence.py [--steps N] [--substeps K] [--window W]

Computes, on the spec's step grid (or ``N`` steps per wingbeat, ``K`` flip substeps within
``W`` wingbeats of each flip: :mod:`mjhover.physics.grid`) and on a uniform grid of 3200:

* the Floquet Neimark-Sacker crossing in the wing-root offset l1
  (``body.wing_root_offset_body_lengths``): at the default grid as ``mjhover continue hawkmoth
  --param body.wing_root_offset_body_lengths=0.2:-0.1`` locates it (its events), at 3200 steps
  by Brent's method on Re rho_1,2(l1) = 0 between -0.035 and -0.02, to 1e-7;
* Re rho_1,2 at l1 = 0.2, 0 and -0.03 on both grids.

It prints each figure beside the issue's tolerance (2e-4 in l1 for the crossing, 1e-4 for each
Re rho_1,2) and exits 1 when one is missed. The 3200-step runs take a few minutes.
"""

from __future__ import annotations

import argparse
import sys

from scipy import optimize

from mjhover.physics.grid import StepGrid
from mjhover.spec import builtin_spec
from mjhover.studies.continuation import continue_orbit
from mjhover.studies.point import analyse_point

KEY = "body.wing_root_offset_body_lengths"
REFERENCE_STEPS = 3200
CROSSING_TOLERANCE = 2e-4     # in l1 (body lengths)
GROWTH_RATE_TOLERANCE = 1e-4  # in Re rho_1,2 (per wingbeat)
OFFSETS = (0.2, 0.0, -0.03)


def growth_rate(spec, l1: float) -> float:
    """Re rho_1,2, the oscillatory pair's growth rate per wingbeat, at wing-root offset l1."""
    record = analyse_point(spec, {KEY: l1})
    if not record["converged"]:
        raise RuntimeError(f"{KEY} = {l1:g}: {record['message']}")
    return float(record["floquet"]["modes"]["rho_1"]["exponent"].real)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=None,
                        help="steps per wingbeat of the grid under test (default: the spec's)")
    parser.add_argument("--substeps", type=int, default=None,
                        help="simulation.flip_substeps of the grid under test")
    parser.add_argument("--window", type=float, default=None,
                        help="simulation.flip_window_wingbeats of the grid under test")
    args = parser.parse_args(argv)
    spec = builtin_spec("hawkmoth")
    given = {"simulation.steps_per_wingbeat": args.steps,
             "simulation.flip_substeps": args.substeps,
             "simulation.flip_window_wingbeats": args.window}
    spec = spec.with_values({key: value for key, value in given.items() if value is not None})
    grid = StepGrid.of(spec)
    steps = grid.mujoco_steps_per_wingbeat
    reference = spec.with_values({"simulation.steps_per_wingbeat": REFERENCE_STEPS,
                                  "simulation.flip_substeps": 1})

    branch = continue_orbit(spec, KEY, 0.2, -0.1)
    crossings = [e["params"][KEY] for e in branch.events
                 if e["type"] == "neimark_sacker" and e["theory"] == "floquet"]
    if len(crossings) != 1:
        print(f"expected one Floquet Neimark-Sacker crossing on the branch, found "
              f"{len(crossings)} ({branch.message})")
        return 1
    crossing = crossings[0]
    crossing_reference = optimize.brentq(lambda l1: growth_rate(reference, l1), -0.035, -0.02,
                                         xtol=1e-7)
    rows = [("Neimark-Sacker crossing, l1", crossing, crossing_reference, CROSSING_TOLERANCE)]
    for l1 in OFFSETS:
        rows.append((f"Re rho_1,2 at l1 = {l1:g}", growth_rate(spec, l1),
                     growth_rate(reference, l1), GROWTH_RATE_TOLERANCE))
    print(f"hawkmoth: {grid.steps} steps per wingbeat, {int(grid.refined.sum())} of them in "
          f"{grid.substeps} substeps ({steps} MuJoCo steps), against {REFERENCE_STEPS} uniform")
    print(f"{'figure':<30} {steps:>12} {REFERENCE_STEPS:>12} {'difference':>11} "
          f"{'tolerance':>10}  within")
    missed = 0
    for name, value, ref, tolerance in rows:
        within = abs(value - ref) <= tolerance
        missed += not within
        print(f"{name:<30} {value:+12.7f} {ref:+12.7f} {abs(value - ref):11.1e} "
              f"{tolerance:10.0e}  {'yes' if within else 'NO'}")
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
