"""The ``mjhover`` command line.

Exit codes: 0 success; 1 a solver or simulation failed (the message gives the residual, or
the time and state of a divergence); 2 bad input (unknown insect, missing or malformed spec
file, invalid field value, bad option value), reported as one line on stderr.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path

import mujoco
import numpy as np

from mjhover import __version__, native, plots
from mjhover.bodystate import state_scales
from mjhover.errors import MjhoverError, SpecError
from mjhover.flight import make_simulator, simulate
from mjhover.io import dumps
from mjhover.model import write_assets
from mjhover.render import render_flight
from mjhover.spec import BUILTIN_INSECTS, load_spec
from mjhover.stability import Options, analyse
from mjhover.text import format_stability, table
from mjhover.trim import resolve_stroke_amplitude, trim


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit code 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"mjhover: error: {message}\n")


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (np.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text!r} must be a positive finite number")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 1")
    return value


def parse_assignments(text: str) -> dict[str, float]:
    """``"u=0.01,theta=0.02"`` -> ``{"u": 0.01, "theta": 0.02}``."""
    out: dict[str, float] = {}
    for item in filter(None, (p.strip() for p in text.split(","))):
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise argparse.ArgumentTypeError(f"{item!r} is not of the form name=value")
        try:
            out[key.strip()] = float(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{item!r}: {value!r} is not a number") from None
    return out


def _cmd_trim(args: argparse.Namespace) -> int:

    spec = load_spec(args.insect)
    if args.resolve_stroke_amplitude:
        amplitude = resolve_stroke_amplitude(spec)
        print(f"{spec.name}: smallest stroke amplitude >= 107 deg with max alpha <= 40 deg: "
              f"{amplitude:.3f} deg")
        return 0
    result = trim(spec, raise_on_failure=False)
    if args.json:
        sys.stdout.write(dumps({"insect": spec.name, **result.to_dict()}))
    else:
        k = result.to_dict()["kinematics"]
        rows = [[name, f"{value:.6g}"] for name, value in k.items()]
        rows += [[name, f"{value:.3e}"] for name, value in result.residual.items()]
        print(f"{spec.name}: body-fixed hover trim "
              f"({'converged' if result.success else 'NOT converged'}, "
              f"{result.nfev} evaluations)")
        print(table(rows, ["quantity", "value"]))
    if not result.success:
        print(f"mjhover: error: {result.message} (residual {result.max_residual:.3e})",
              file=sys.stderr)
        return 1
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    sim = make_simulator(args.insect, args.body)
    if args.out is not None and not args.out.endswith((".npz", ".csv")):
        raise SpecError(f"--out: {args.out!r} must end in .npz or .csv")
    result = simulate(sim, args.cycles, perturb=args.perturb,
                      samples_per_wingbeat=args.samples_per_wingbeat,
                      max_attitude_deg=args.max_attitude_deg, start=args.start,
                      progress=None if args.cycles >= 5 else False)
    print(result.summary(sim))
    if args.out:
        path = result.save(args.out)
        print(f"  wrote {path}")
    return 0


def _cmd_stability(args: argparse.Namespace) -> int:
    spec = load_spec(args.insect)
    options = Options(validate=args.validate, checks=not args.skip_checks,
                      lateral=not args.no_lateral)
    result = analyse(spec, options)
    report = result.to_dict()
    if args.json:
        sys.stdout.write(dumps(report))
    else:
        print(format_stability(report))
    if args.plot:
        folder = Path(args.plot)
        written = [plots.exponent_plane(report, folder / f"{spec.name}_exponents.png")]
        run = result.orbit.period_run
        written.append(plots.orbit_period(report, run.samples, run.names,
                                          folder / f"{spec.name}_orbit.png",
                                          state_scales(spec, run.names)))
        if "validation" in report:
            written.append(plots.validation_history(report, folder / f"{spec.name}_validation.png"))
        for path in written:
            print(f"wrote {path}", file=sys.stderr if args.json else sys.stdout)
    return 0


def _cmd_render(args: argparse.Namespace) -> int:
    if not args.out.endswith((".mp4", ".gif")):
        raise SpecError(f"--out: {args.out!r} must end in .mp4 or .gif")
    path = render_flight(load_spec(args.insect), args.cycles, args.out, perturb=args.perturb,
                         frames_per_wingbeat=args.frames_per_wingbeat, fps=args.fps)
    print(f"wrote {path}")
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    print(f"mjhover {__version__}, MuJoCo {mujoco.__version__}")
    if native.library() is not None:
        print("aerodynamics backend: c (compiled mjcb_passive/mjcb_control, mjhover/_qsaero.c; "
              f"{native.instruction_set()})")
    else:
        print(f"aerodynamics backend: numpy (Python callbacks; compiled backend unavailable: "
              f"{native.unavailable_reason()})")
    print(f"built-in insects: {', '.join(BUILTIN_INSECTS)}")
    return 0


def _cmd_build_assets(args: argparse.Namespace) -> int:
    for path in write_assets():
        print(f"wrote {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The ``mjhover`` argument parser, one subcommand per job."""
    parser = _Parser(prog="mjhover",
                     description="Flight dynamics of hovering insects in MuJoCo: hover trim, "
                                 "limit cycle, Floquet and averaged-model stability, flight "
                                 "simulation and video. Exit codes: 0 success, 1 a solver or "
                                 "simulation failed, 2 bad input.")
    parser.add_argument("--version", action="version", version=f"mjhover {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("trim", help="body-fixed hover trim (alpha_d, alpha_u, phi_bar)")
    p.add_argument("insect", help="built-in insect (dronefly, hawkmoth) or a spec .toml path")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--resolve-stroke-amplitude", action="store_true",
                   help="find the smallest stroke amplitude >= 107 deg that trims with "
                        "alpha <= 40 deg (the dronefly rule)")
    p.set_defaults(func=_cmd_trim)

    p = sub.add_parser("simulate", help="headless free flight from the hover limit cycle")
    p.add_argument("insect", help="built-in insect (dronefly, hawkmoth) or a spec .toml path")
    p.add_argument("--cycles", type=_positive_float, required=True, help="wingbeats to fly")
    p.add_argument("--perturb", type=parse_assignments, default={},
                   help="initial perturbation, e.g. u=0.01,theta=0.02 (velocities in U, "
                        "rates in 1/T, angles in rad)")
    p.add_argument("--body", choices=("planar", "free"), default="planar",
                   help="planar sagittal joints or a 6-DoF free body (default planar)")
    p.add_argument("--out", help="write the recording to FILE.npz or FILE.csv")
    p.add_argument("--start", choices=("orbit", "trim"), default="orbit",
                   help="start on the hover limit cycle (default) or at rest with the "
                        "body-fixed trim")
    p.add_argument("--samples-per-wingbeat", type=_positive_int, default=50)
    p.add_argument("--max-attitude-deg", type=_positive_float, default=90.0,
                   help="stop as diverged when |pitch| or |roll| exceeds this (default 90)")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("stability", help="hover limit cycle, Floquet and averaged-model "
                       "stability beside Wu & Sun 2012")
    p.add_argument("insect", help="built-in insect (dronefly, hawkmoth) or a spec .toml path")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--validate", action="store_true",
                   help="also fly the perturbed orbit and fit growth rates (slower)")
    p.add_argument("--plot", metavar="DIR", help="write PNG plots into DIR")
    p.add_argument("--skip-checks", action="store_true",
                   help="skip the eps sweep and the timestep-halving rerun")
    p.add_argument("--no-lateral", action="store_true",
                   help="skip the 6-DoF orbit and the lateral exponents")
    p.set_defaults(func=_cmd_stability)

    p = sub.add_parser("render", help="video of the hover limit cycle (tracking camera)")
    p.add_argument("insect", help="built-in insect (dronefly, hawkmoth) or a spec .toml path")
    p.add_argument("--cycles", type=_positive_float, required=True, help="wingbeats to film")
    p.add_argument("--out", required=True, help="FILE.mp4 or FILE.gif")
    p.add_argument("--perturb", type=parse_assignments, default={},
                   help="initial perturbation, e.g. q=0.05 (Sun's non-dimensional units)")
    p.add_argument("--frames-per-wingbeat", type=_positive_int, default=10)
    p.add_argument("--fps", type=_positive_int, default=25)
    p.set_defaults(func=_cmd_render)

    p = sub.add_parser("info", help="versions and the aerodynamics backend")
    p.set_defaults(func=_cmd_info)

    p = sub.add_parser("build-assets", help="regenerate assets/*.xml from the spec files")
    p.set_defaults(func=_cmd_build_assets)
    return parser


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    print(f"mjhover: warning: {message}", file=sys.stderr if file is None else file)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (the warning state is left as found)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    with warnings.catch_warnings():   # restores showwarning and the filters on exit
        warnings.showwarning = _one_line_warning
        try:
            return int(args.func(args))
        except MjhoverError as exc:
            print(f"mjhover: error: {exc}", file=sys.stderr)
            return exc.exit_code
        except KeyboardInterrupt:
            print("mjhover: interrupted", file=sys.stderr)
            return 130


if __name__ == "__main__":
    sys.exit(main())
