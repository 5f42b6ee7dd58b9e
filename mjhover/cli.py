"""The ``mjhover`` command line.

Exit codes, each failure reported as one line on stderr:

* 0 success;
* 1 a solver did not converge (the message gives the residual), a simulation diverged (the
  time and the state), or an output could not be written (a full disk, a closed pipe);
* 2 bad input: unknown insect, missing or malformed spec file, invalid field value, bad
  option value, or an output path that cannot be written, found before any work starts;
* 130 interrupted (SIGINT); 128 + N terminated by signal N (SIGTERM, SIGHUP).

Outputs are written atomically (:mod:`mjhover.core.io`): an interrupted or terminated run leaves
no partial file and no temporary one.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import signal
import sys
import threading
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from mjhover import __version__
from mjhover.core.cpus import RAY_TIMEOUT_S
from mjhover.core.errors import (
    ClusterError,
    MjhoverError,
    OutputPathError,
    ParameterError,
    SpecError,
    int_range,
    real_range,
    require_in_range,
    require_int,
)
from mjhover.core.io import (
    check_output_file,
    check_output_folder,
    claimed_folder,
    dumps,
    safe_file_stem,
    write_json_atomic,
    write_text_atomic,
)
from mjhover.spec import (
    BUILTIN_INSECTS,
    CIRCULATION_MODELS,
    CORRECTION_SETS,
    INFLOW_MODELS,
    InsectSpec,
    builtin_spec,
    correction_path,
    field_metadata,
    load_spec,
)

INSECT_HELP = f"built-in insect ({', '.join(BUILTIN_INSECTS)}) or a spec .toml path"

# Each command imports the layers it needs when it runs, so that `mjhover --help` and
# `mjhover info` start without MuJoCo's simulation stack, SciPy, matplotlib or imageio.


class FlagParser(argparse.ArgumentParser):
    """argparse that knows which flag stands for which library parameter: ``flags`` maps
    each option's dest to its long flag (``{"out": "--out", "samples_per_wingbeat":
    "--samples-per-wingbeat"}``), filled as options are added; :meth:`alias` adds the
    library's own name for a parameter whose option has another dest. Subcommands' parsers
    are of the same class (argparse's default), each with its own ``flags``."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.flags: dict[str, str] = {}
        self.commands: dict[str, FlagParser] = {}   # filled by :func:`build_parser`
        super().__init__(*args, **kwargs)

    def add_argument(self, *args: Any, **kwargs: Any) -> argparse.Action:
        action = super().add_argument(*args, **kwargs)
        return self.record(action) if action.option_strings and action.dest != "help" \
            else action

    def record(self, action: argparse.Action) -> argparse.Action:
        """Add the flag of an option added through a group of this parser."""
        self.flags[action.dest] = max(action.option_strings, key=len)
        return action

    def alias(self, **names: str) -> None:
        """``alias(wingbeats="cycles")``: the library's ``wingbeats`` is this ``--cycles``."""
        self.flags.update({name: self.flags[dest] for name, dest in names.items()})


class _Parser(FlagParser):
    """argparse with one-line errors (exit code 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"mjhover: error: {message}\n")


#: the ranges of the counts and durations the CLI turns into timesteps, frames, points or
#: processes (each flag's help and error name its range)
MAX_WINGBEATS = 100_000                # --cycles
MAX_PER_WINGBEAT = 10_000              # --samples-per-wingbeat, --frames-per-wingbeat
MAX_FPS = 1_000                        # --fps
MAX_BRANCH_POINTS = 100_000            # continue --max-points
MAX_JOBS = 1_024                       # --jobs
MAX_SECONDS = 1e6                      # view --slowdown, --max-seconds; --ray-timeout


def bounded(kind: type, low: float, high: float | None, *, low_open: bool = False
            ) -> Callable[[str], Any]:
    """An argparse type: a number of ``kind`` (int or float) in [low, high], or (low, high]
    with ``low_open`` (``high`` None: no upper bound), checked by
    :func:`~mjhover.core.errors.require_int` or :func:`~mjhover.core.errors.require_in_range`
    and stating its range as they do (``[1, 10000], integer``, ``(0, 1e+06]``); otherwise
    argparse's one-line error names the flag and the allowed range. No count the CLI turns
    into steps can then overflow."""
    top = math.inf if high is None else high
    allowed = (int_range(int(low), None if high is None else int(high)) if kind is int
               else real_range(low, top, lo_open=low_open))

    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            what = "an integer" if kind is int else "a number"
            raise argparse.ArgumentTypeError(f"{text!r} is not {what}; allowed {allowed}"
                                             ) from None
        try:
            if kind is int:
                return require_int("value", value, int(low), None if high is None else int(high))
            return require_in_range("value", value, low, top, lo_open=low_open)
        except ParameterError as exc:
            raise argparse.ArgumentTypeError(str(exc).removeprefix("value: ")) from None

    parse.allowed = allowed   # type: ignore[attr-defined]  (for help texts)
    return parse


WINGBEATS = bounded(float, 0, MAX_WINGBEATS, low_open=True)
PER_WINGBEAT = bounded(int, 1, MAX_PER_WINGBEAT)
FPS = bounded(int, 1, MAX_FPS)
JOBS = bounded(int, 1, MAX_JOBS)
SECONDS = bounded(float, 0, MAX_SECONDS, low_open=True)
POSITIVE = bounded(float, 0, None, low_open=True)   # any positive finite number
BRANCH_POINTS = bounded(int, 1, MAX_BRANCH_POINTS)
#: ``simulation.steps_per_wingbeat``, in the spec field's own range
_STEPS_FIELD = field_metadata("simulation.steps_per_wingbeat")
STEPS_PER_WINGBEAT = bounded(int, _STEPS_FIELD["lo"], _STEPS_FIELD["hi"])


def _steps_help() -> str:
    """The built-ins' timesteps per wingbeat, from their specs: "200 for the built-ins", or
    "400 for the hawkmoth, 200 for the others"."""
    steps = {name: builtin_spec(name).simulation.steps_per_wingbeat for name in BUILTIN_INSECTS}
    by_count: dict[int, list[str]] = {}
    for name, n in steps.items():
        by_count.setdefault(n, []).append(name)
    if len(by_count) == 1:
        return f"{next(iter(by_count))} for the built-ins"
    common = max(by_count, key=lambda n: len(by_count[n]))
    rare = [f"{n} for the {' and '.join(names)}" for n, names in by_count.items()
            if n != common]
    return ", ".join(rare) + f", {common} for the others"


# a message that names a parameter first: "out: ...", or "param KEY: ..."
_NAMED_FIRST = re.compile(r"(?P<name>[A-Za-z_]\w*)(?=:| [^\s:]+:)")


def in_flags(error: Exception | str, flags: Mapping[str, str],
             mentioned: Iterable[str] = ()) -> str:
    """A library error's message in a command line's words: the parameter it names first
    (``out: ...``) becomes the flag the user typed (``--out: ...``). The library speaks of
    parameters (:mod:`mjhover.core.errors`), the CLI of flags. Only an error about an argument
    names one first (a :class:`ParameterError`, an :class:`OutputPathError`, a
    :class:`ClusterError`); a :class:`SpecError` speaks of the spec (``body: missing
    section``, ``jobs: unknown key`` for a ``--param jobs=...``) and a solver's error of the
    insect, which no flag stands for: unchanged, as is a message that names no parameter of
    the command.

    ``mentioned`` are parameters the message (an error's, or a result's message given as
    text) names further on, as the library says so (a continuation's ``parameters``:
    ``follow_folds``): each, as a whole word, becomes its flag too (``--follow-folds``)."""
    message = str(error)
    for name in mentioned:
        if name in flags:
            message = re.sub(rf"(?<![\w-]){re.escape(name)}(?![\w-])",
                             lambda _, flag=flags[name]: flag, message)
    if isinstance(error, str):
        return message
    about_an_argument = isinstance(error, OutputPathError | ClusterError) or (
        isinstance(error, ParameterError) and not isinstance(error, SpecError))
    match = _NAMED_FIRST.match(message) if about_an_argument else None
    if match is None or match["name"] not in flags:
        return message
    return flags[match["name"]] + message[match.end("name"):]


TERMINATING_SIGNALS = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGHUP")
                            if hasattr(signal, name))


def parse_assignments(text: str) -> dict[str, float]:
    """``"u=0.01,theta=0.02"`` -> ``{"u": 0.01, "theta": 0.02}``."""
    out: dict[str, float] = {}
    for item in filter(None, (p.strip() for p in text.split(","))):
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise argparse.ArgumentTypeError(f"{item!r} is not of the form name=value")
        key = key.strip()
        if key in out:
            raise argparse.ArgumentTypeError(f"{key!r} is given twice")
        try:
            out[key] = float(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{item!r}: {value!r} is not a number") from None
    return out


def _interval(text: str) -> tuple[str, float, float]:
    """``--param KEY=START:STOP`` (:func:`mjhover.studies.grid.parse_interval`)."""
    from mjhover.studies.grid import parse_interval

    try:
        return parse_interval(text)
    except MjhoverError as exc:   # argparse names the flag itself: drop the parameter's name
        message = str(exc)
        raise argparse.ArgumentTypeError(message.removeprefix("interval").lstrip(": ")
                                         or message) from None


#: the files ``mjhover continue`` writes into its folder beside the points files
EVENTS, CONTINUATION, BRANCH_PLOT = "events.json", "continuation.json", "exponents.png"


def _cmd_continue(args: argparse.Namespace) -> int:
    from mjhover.studies.store import RECORDS, TABLE

    spec = _load(args)
    folder = check_output_folder("out", args.out, _inputs(args, spec),
                                 (RECORDS, TABLE, EVENTS, CONTINUATION, BRANCH_PLOT))
    with claimed_folder("out", folder):   # before any work: one run per folder
        return _continue_into(args, spec, folder)


def _continue_into(args: argparse.Namespace, spec: InsectSpec, folder: Path) -> int:
    """``mjhover continue`` in the output folder it holds."""
    from mjhover.core.cpus import cores_limited
    from mjhover.studies.continuation import continue_orbit
    from mjhover.studies.store import write_points
    from mjhover.viz import plots

    key, start, stop = args.param
    with cores_limited(args.jobs):
        result = continue_orbit(spec, key, start, stop, args.step, args.body,
                                max_points=args.max_points, follow_folds=args.follow_folds,
                                progress=None)
    message = in_flags(result.message, args.flags, result.parameters)
    written = write_points(folder, result.records)
    written.append(write_text_atomic(folder / EVENTS, dumps(result.events)))
    written.append(write_text_atomic(folder / CONTINUATION, dumps(result.to_dict())))
    if result.records:
        written.append(plots.branch_plot(result.records, key, folder / BRANCH_PLOT,
                                         result.events, f"{spec.name}: hover stability "
                                         f"along {key} (quasi-steady)"))
    print(f"{spec.name}: {len(result.records)} points along {key} from {start:g}; "
          f"{message}")
    for event in result.events:
        print(f"  {event['type']} ({event['theory']}, {event['family']}) at {key} = "
              f"{event['params'][key]:.7g}")
    for path in written:
        print(f"  wrote {path}")
    if result.interrupted:
        print("mjhover: interrupted", file=sys.stderr)
        return 130
    if not result.success:
        print(f"mjhover: error: the branch did not reach {key} = {stop:g}: {message}",
              file=sys.stderr)
        return 1
    return 0


def _inputs(args: argparse.Namespace, *specs: InsectSpec) -> tuple[Path, ...]:
    """The files a command reads, whatever their names, which no output may overwrite: the
    spec files, the correction set (``--corrections``), the points file (``--points``)."""
    files = [spec.path for spec in specs if spec.path is not None]
    if getattr(args, "corrections", None) is not None:
        files.append(correction_path(args.corrections))
    if getattr(args, "points", None) is not None:
        files.append(Path(args.points))
    return tuple(files)


def _load(args: argparse.Namespace) -> InsectSpec:
    """The command's insect, with ``--corrections``, ``--inflow`` and ``--circulation``
    applied where the command has them."""
    spec = load_spec(args.insect)
    corrections = getattr(args, "corrections", None)
    spec = spec if corrections is None else spec.with_corrections(corrections)
    models = {key: getattr(args, flag, None)
              for key, flag in (("aero.inflow", "inflow"), ("aero.circulation", "circulation"))}
    models = {key: value for key, value in models.items() if value is not None}
    return spec.with_values(models) if models else spec


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from mjhover.studies.calibration import (
        FIT_INSECT,
        HELD_OUT,
        SHIPPED,
        SHIPPED_SET,
        correction_toml,
        experiment,
    )
    from mjhover.viz.text import format_calibration

    table = f"corrections_{SHIPPED_SET}.toml"
    inputs = _inputs(args, *(builtin_spec(name) for name in (FIT_INSECT, *HELD_OUT)))
    folder = None if args.out is None else check_output_folder(
        "out", args.out, inputs, ("calibration.json", table))
    result = experiment(progress=None)
    if args.json:
        sys.stdout.write(dumps(result))
    else:
        print(format_calibration(result))
    shipped = result["variants"][SHIPPED]
    fitted = shipped["success"]
    if folder is not None:
        written = [write_text_atomic(folder / "calibration.json", dumps(result))]
        if fitted:   # a correction set only from a converged fit
            written.append(write_text_atomic(folder / table, correction_toml(shipped)))
        for path in written:
            print(f"wrote {path}", file=sys.stderr if args.json else sys.stdout)
    failed = [name for name, v in result["variants"].items() if not v["success"]]
    if failed:
        print(f"mjhover: error: the fit of {', '.join(failed)} did not converge"
              + ("" if fitted else "; no correction set written"), file=sys.stderr)
        return 1
    return 0


def _cmd_trim(args: argparse.Namespace) -> int:
    from mjhover.analysis.trim import (
        body_fixed_trim,
        resolve_stroke_amplitude,
        stroke_amplitude_rule,
    )
    from mjhover.viz.text import table

    spec = _load(args)
    if args.resolve_stroke_amplitude:
        rule = stroke_amplitude_rule(spec, args.min_stroke_amplitude_deg, args.max_alpha_deg)
        amplitude = resolve_stroke_amplitude(spec, rule.min_stroke_amplitude_deg,
                                             rule.max_alpha_deg)
        print(f"{spec.name}: smallest stroke amplitude >= {rule.min_stroke_amplitude_deg:g} "
              f"deg with max alpha <= {rule.max_alpha_deg:g} deg: {amplitude:.3f} deg"
              + (" (the minimum itself: its trim already keeps alpha within the rule)"
                 if amplitude == rule.min_stroke_amplitude_deg else "")
              + f"; rule: {rule.reason}")
        return 0
    if args.min_stroke_amplitude_deg is not None or args.max_alpha_deg is not None:
        raise ParameterError("--min-stroke-amplitude-deg, --max-alpha-deg: allowed only with "
                             "--resolve-stroke-amplitude")
    result = body_fixed_trim(spec, raise_on_failure=False)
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
    from mjhover.analysis.flight import simulate
    from mjhover.physics.simulator import Simulator

    spec = _load(args)
    if args.out is not None:
        check_output_file("out", args.out, (".npz", ".csv"), _inputs(args, spec))
    picture = None if args.plot is None else check_output_file(
        "plot", check_output_folder("plot", args.plot) / f"{safe_file_stem(spec.name)}_flight.png",
        (".png",), _inputs(args, spec))
    sim = Simulator(spec, args.body)
    result = simulate(sim, args.cycles, perturb=args.perturb,
                      samples_per_wingbeat=args.samples_per_wingbeat,
                      max_attitude_deg=args.max_attitude_deg, start=args.start,
                      progress=None if args.cycles >= 5 else False)
    print(result.summary(sim))
    if args.out:
        path = result.save(args.out)
        print(f"  wrote {path}")
    if picture is not None:
        from mjhover.viz import plots

        start = {"orbit": "from the hover limit cycle", "trim": "from rest, body-fixed trim"}
        nudged = ", ".join(f"{name}={value:g}" for name, value in args.perturb.items())
        title = (f"{spec.name} ({args.body} body): {result.wingbeats:g} wingbeats "
                 f"{start[args.start]}" + (f", perturbed {nudged}" if nudged else ""))
        path = plots.flight_history(result.columns, sim.period, title, picture)
        print(f"  wrote {path}")
    return 0


def _cmd_stability(args: argparse.Namespace) -> int:
    from mjhover.analysis.stability import Options, analyse
    from mjhover.viz.text import format_stability

    spec = _load(args)
    if args.steps_per_wingbeat is not None:
        spec = spec.with_values({"simulation.steps_per_wingbeat": args.steps_per_wingbeat})
    stem = safe_file_stem(spec.name)
    plot_files = {kind: f"{stem}_{kind}.png" for kind in ("exponents", "orbit", "validation")}
    folder = None if args.plot is None else check_output_folder(
        "plot", args.plot, _inputs(args, spec), plot_files.values())
    options = Options(validate=args.validate, checks=not args.skip_checks,
                      lateral=not args.no_lateral)
    result = analyse(spec, options, progress=None)
    report = result.to_dict()
    if args.json:
        sys.stdout.write(dumps(report))
    else:
        print(format_stability(report))
    if folder is not None:
        from mjhover.viz import plots

        written = [plots.exponent_plane(report, folder / plot_files["exponents"])]
        run = result.orbit.period_run
        written.append(plots.orbit_period(report, run.samples, run.names,
                                          folder / plot_files["orbit"]))
        if "validation" in report:
            written.append(plots.validation_history(report,
                                                    folder / plot_files["validation"]))
        for path in written:
            print(f"wrote {path}", file=sys.stderr if args.json else sys.stdout)
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    import time

    from mjhover.studies.grid import grid, read_points
    from mjhover.studies.store import MANIFEST, RECORDS, TABLE
    from mjhover.studies.sweep import SweepResult, plural, run_sweep
    from mjhover.viz import plots

    spec = load_spec(args.insect)
    if args.points is not None:
        keys, points = read_points(spec, args.points)
    else:
        keys, points = grid(spec, args.param)
    t0 = time.perf_counter()
    inputs = _inputs(args, spec)
    check_output_folder("out", args.out, inputs, plots.SWEEP_PLOTS)   # run_sweep: the rest
    pictures: list[Path] = []

    def draw(result: SweepResult) -> None:   # in the folder the sweep still holds
        if any(r["converged"] for r in result.records):
            pictures.extend(plots.sweep_plots(result.records, result.keys, result.folder))

    result = run_sweep(spec, keys, points, args.out, body=args.body, jobs=args.jobs,
                       ray=args.ray is not None, ray_address=args.ray or None, progress=None,
                       inputs=inputs, ray_timeout_s=args.ray_timeout, finish=draw)
    wall = time.perf_counter() - t0
    folder = result.folder
    written = [folder / MANIFEST, folder / RECORDS, folder / TABLE, *pictures]
    skipped = f", {result.nskipped} already done" if result.nskipped else ""
    print(f"{spec.name} sweep ({args.body}) over {', '.join(keys)}: {plural(len(points))}"
          f"{skipped}; {result.message} ({wall:.1f} s)")
    for path in written:
        print(f"wrote {path}")
    if not result.success:
        print(f"mjhover: error: {result.message}; the records are in {folder / RECORDS} and "
              f"{folder / TABLE}", file=sys.stderr)
        return 1
    return 0


def _cmd_render(args: argparse.Namespace) -> int:
    from mjhover.viz.render import (
        check_rendering,
        describe_slow_motion,
        flight_slow_motion,
        render_flight,
    )

    spec = load_spec(args.insect)
    check_output_file("out", args.out, (".mp4", ".gif"), _inputs(args, spec))
    check_rendering()   # no usable OpenGL backend: one line, exit 2, before the flight
    path = render_flight(spec, args.cycles, args.out, perturb=args.perturb,
                         frames_per_wingbeat=args.frames_per_wingbeat, fps=args.fps,
                         body=args.body)
    factor = flight_slow_motion(spec, args.frames_per_wingbeat, args.fps)
    print(f"wrote {path} ({args.cycles:g} wingbeats at {args.fps} frames/s, "
          f"{describe_slow_motion(factor)})")
    return 0


GALLERY_PLOT_INSECT = "hawkmoth"
GALLERY_RECORD = "gallery.json"
GALLERY_NOTE = ("what the pictures show, independent of the GL that drew them: a test compares "
                "it with a fresh run, so a stale picture is found on any machine")


def _cmd_gallery(args: argparse.Namespace) -> int:
    from mjhover.analysis.stability import Options, analyse
    from mjhover.viz import plots
    from mjhover.viz.render import check_rendering, render_still, still_record

    spec = load_spec(GALLERY_PLOT_INSECT)
    stills = {name: f"{name}.png" for name in BUILTIN_INSECTS}
    exponents = f"{spec.name}_exponents.png"
    folder = check_output_folder("out", args.out,
                                 _inputs(args, *map(builtin_spec, BUILTIN_INSECTS)),
                                 (*stills.values(), exponents, GALLERY_RECORD))
    check_rendering()   # no usable OpenGL backend: one line, exit 2, before any orbit
    written = [render_still(load_spec(name), folder / still) for name, still in stills.items()]
    report = analyse(spec, Options(checks=False, lateral=False)).to_dict()
    written.append(plots.exponent_plane(report, folder / exponents))
    record = {"note": GALLERY_NOTE,
              "stills": {name: still_record(load_spec(name)) for name in BUILTIN_INSECTS},
              "exponents": {"insect": spec.name, "floquet": report["floquet"]["exponents"],
                            "averaged": report["averaged"]["eigenvalues"]}}
    written.append(write_json_atomic(folder / GALLERY_RECORD, record))
    for path in written:
        print(f"wrote {path}")
    return 0


def _cmd_view(args: argparse.Namespace) -> int:
    from mjhover.viz.viewer import check_view_options, run_viewer

    spec = load_spec(args.insect)
    if args.screenshot is not None:
        check_output_file("screenshot", args.screenshot, (".png",), _inputs(args, spec))
    check_view_options(args.screenshot)   # no display: one line, exit 2, GLFW never tried
    path = run_viewer(spec, args.body, slowdown=args.slowdown, max_seconds=args.max_seconds,
                      screenshot=args.screenshot, arrows=not args.no_arrows)
    if path is not None:
        print(f"wrote {path}")
    return 0


INFO_PACKAGES = ("mujoco", "dm-control", "gymnasium", "numpy", "scipy", "matplotlib",
                 "imageio", "imageio-ffmpeg", "tqdm", "stable-baselines3", "torch", "ray")


def _cmd_info(args: argparse.Namespace) -> int:
    import platform
    from importlib import metadata

    import mujoco

    from mjhover.core.gl import gl_backend
    from mjhover.physics import native

    print(f"mjhover {__version__}, MuJoCo {mujoco.__version__}")
    if native.library() is not None:
        print("aerodynamics backend: c (compiled mjcb_passive/mjcb_control, "
              "mjhover/physics/_qsaero.c; "
              f"{native.instruction_set()}; interface {native.INTERFACE_VERSION})")
    else:
        print(f"aerodynamics backend: numpy (Python callbacks; compiled backend unavailable: "
              f"{native.unavailable_reason()})")
    chosen = os.environ.get(native.BACKEND_ENV)
    print(f"  {native.BACKEND_ENV}={chosen!r}" if chosen else
          f"  ({native.BACKEND_ENV}=numpy would force the numpy backend)")
    print(f"built-in insects: {', '.join(BUILTIN_INSECTS)}")
    print(f"Python {platform.python_version()} on {platform.platform()} ({platform.machine()})")
    print(f"OpenGL backend for offscreen rendering: {gl_backend()}")
    versions = []
    for name in INFO_PACKAGES:
        try:
            versions.append(f"{name} {metadata.version(name)}")
        except metadata.PackageNotFoundError:
            versions.append(f"{name} (not installed)")
    print("packages: " + ", ".join(versions))
    return 0


def _cmd_build_assets(args: argparse.Namespace) -> int:
    from mjhover.insect.model import write_assets

    for path in write_assets():
        print(f"wrote {path}")
    return 0


def _air_load_flags(p: argparse.ArgumentParser) -> None:
    """``--inflow`` and ``--circulation``: the air-load models of a command that loads its
    insect with :func:`_load`."""
    p.add_argument("--inflow", choices=INFLOW_MODELS, default=None,
                   help="the induced-inflow model, aero.inflow (default: the spec's, none "
                        "for the built-ins): momentum adds a Pitt-Peters inflow state "
                        "(docs/stateful-aero.md)")
    p.add_argument("--circulation", choices=CIRCULATION_MODELS, default=None,
                   help="the bound circulation's model, aero.circulation (default: the "
                        "spec's, quasi_steady for the built-ins): wagner adds Jones' two-state "
                        "Wagner lag per wing (docs/stateful-aero.md)")


def build_parser() -> argparse.ArgumentParser:
    """The ``mjhover`` argument parser, one subcommand per job."""
    parser = _Parser(prog="mjhover",
                     description="Flight dynamics of hovering insects in MuJoCo: hover trim, "
                                 "limit cycle, Floquet and averaged-model stability, flight "
                                 "simulation and video. Exit codes: 0 success, 1 a solver or "
                                 "simulation failed, 2 bad input.")
    parser.add_argument("--version", action="version", version=f"mjhover {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def command(name: str, **kwargs: Any) -> FlagParser:
        """A subcommand's parser; its ``flags``, filled as its options are added, reach
        :func:`main` as ``args.flags``."""
        p = parser.commands[name] = sub.add_parser(name, **kwargs)
        p.set_defaults(flags=p.flags)
        return p

    p = command("trim", help="body-fixed hover trim (alpha_d, alpha_u, phi_bar)")
    p.add_argument("insect", help=INSECT_HELP)
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--resolve-stroke-amplitude", action="store_true",
                   help="find the smallest stroke amplitude >= MIN deg that trims with "
                        "alpha <= MAX deg (the insect's rule: only the dronefly has one, "
                        "107 and 40 deg; docs/reference-model.md section 8)")
    p.add_argument("--min-stroke-amplitude-deg", type=float, default=None, metavar="MIN",
                   help="the rule's least stroke amplitude, deg (default: the insect's rule)")
    p.add_argument("--max-alpha-deg", type=float, default=None, metavar="MAX",
                   help="the rule's largest angle of attack, deg (default: the insect's "
                        "rule)")
    p.add_argument("--corrections", choices=CORRECTION_SETS, default=None,
                   help="apply a named set of quasi-steady corrections fitted to CFD "
                        "(mjhover calibrate; never the default)")
    _air_load_flags(p)
    p.set_defaults(func=_cmd_trim)

    p = command("simulate", help="headless free flight from the hover limit cycle")
    p.add_argument("insect", help=INSECT_HELP)
    p.add_argument("--cycles", type=WINGBEATS, required=True,
                   help=f"wingbeats to fly, {WINGBEATS.allowed}")
    p.add_argument("--perturb", type=parse_assignments, default={},
                   help="initial perturbation, e.g. u=0.01,theta=0.02 (velocities in U, "
                        "rates in 1/T, angles in rad; with air-load states also inflow, in U, "
                        "and lag_slow, lag_fast, in c_bar U)")
    p.add_argument("--body", choices=("planar", "free"), default="planar",
                   help="planar sagittal joints or a 6-DoF free body (default planar)")
    p.add_argument("--out", help="write the recording to FILE.npz or FILE.csv")
    p.add_argument("--plot", metavar="DIR",
                   help="write the time history (velocity, angular rate, attitude, position) "
                        "as DIR/INSECT_flight.png")
    p.add_argument("--start", choices=("orbit", "trim"), default="orbit",
                   help="start on the hover limit cycle (default) or at rest with the "
                        "body-fixed trim")
    p.add_argument("--samples-per-wingbeat", type=PER_WINGBEAT, default=50,
                   help=f"recorded samples per wingbeat, {PER_WINGBEAT.allowed} (default 50; "
                        f"at most one a timestep: the spec's simulation.steps_per_wingbeat, "
                        f"{_steps_help()})")
    p.add_argument("--max-attitude-deg", type=POSITIVE, default=90.0,
                   help="stop as diverged when |pitch| or |roll| exceeds this (default 90)")
    p.alias(wingbeats="cycles", path="out")
    _air_load_flags(p)
    p.set_defaults(func=_cmd_simulate)

    p = command("stability", help="hover limit cycle, Floquet and averaged-model "
                                  "stability beside Wu & Sun 2012")
    p.add_argument("insect", help=INSECT_HELP)
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--validate", action="store_true",
                   help="also fly the perturbed orbit and fit growth rates (slower)")
    p.add_argument("--plot", metavar="DIR", help="write PNG plots into DIR")
    p.add_argument("--skip-checks", action="store_true",
                   help="skip the eps sweep and the timestep-halving rerun")
    p.add_argument("--no-lateral", action="store_true",
                   help="skip the 6-DoF orbit and the lateral exponents")
    p.add_argument("--steps-per-wingbeat", type=STEPS_PER_WINGBEAT, default=None,
                   help=f"timesteps per wingbeat, {STEPS_PER_WINGBEAT.allowed} "
                        f"(default: the spec's simulation.steps_per_wingbeat, {_steps_help()}; "
                        "a spec's refined flip steps stay refined, in its "
                        "simulation.flip_substeps); raise it where the report says a growth "
                        "rate's sign is not resolved")
    p.add_argument("--corrections", choices=CORRECTION_SETS, default=None,
                   help="apply a named set of quasi-steady corrections fitted to CFD "
                        "(mjhover calibrate; never the default)")
    _air_load_flags(p)
    p.set_defaults(func=_cmd_stability)

    p = command("continue", help="follow the hover orbit as one spec value changes, "
                                 "with Floquet and averaged stability and their changes located")
    p.add_argument("insect", help=INSECT_HELP)
    p.add_argument("--param", type=_interval, required=True, metavar="KEY=START:STOP",
                   help="the dotted spec key and its range, e.g. "
                        "body.wing_root_offset_body_lengths=0.2:-0.2")
    p.add_argument("--step", type=POSITIVE, default=None,
                   help="first step in the parameter (default: 1/50 of the range; it adapts)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="write points.jsonl, points.csv, events.json, continuation.json and "
                        "exponents.png into DIR")
    p.add_argument("--body", choices=("planar", "free"), default="planar",
                   help="planar (longitudinal) or free (adds the lateral exponents)")
    p.add_argument("--max-points", type=BRANCH_POINTS, default=300,
                   help=f"stop after this many points, {BRANCH_POINTS.allowed} (default 300)")
    p.add_argument("--follow-folds", action="store_true",
                   help="past a turning point, follow the branch back onto the other orbit")
    p.add_argument("--jobs", type=JOBS, default=None,
                   help=f"cores for the batched rollouts, {JOBS.allowed} (default: all); the "
                        "points of a branch follow each other")
    p.alias(interval="param", start="param", stop="param")
    _air_load_flags(p)
    p.set_defaults(func=_cmd_continue)

    p = command("sweep", help="a parameter sweep: the stability of each point of a grid or "
                              "of a CSV file's rows, each a full analysis, on a process pool "
                              "or Ray")
    p.add_argument("insect", help=INSECT_HELP)
    points = p.add_mutually_exclusive_group(required=True)
    p.record(points.add_argument(
        "--param", action="append", metavar="KEY=START:STOP:NUM",
        help="a numeric spec key and NUM values from START to STOP (linspace); twice for the "
             "full 2-D grid, the first key outer"))
    p.record(points.add_argument(
        "--points", metavar="FILE.csv", help="one point per row, the dotted keys as the header"))
    p.add_argument("--out", metavar="DIR", required=True,
                   help="folder of sweep.json, points.jsonl and points.csv; a folder holding "
                        "this sweep's first points resumes it")
    p.add_argument("--body", choices=("planar", "free"), default="planar",
                   help="planar (default), or free: with the 6-DoF lateral exponents")
    p.add_argument("--jobs", type=JOBS, default=None,
                   help=f"local worker processes, {JOBS.allowed} (default: the cores), "
                        "sharing the cores")
    p.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                   help="run the points on Ray: the cluster at ADDRESS, or a local one "
                        "(needs pip install -e \".[ray]\")")
    p.add_argument("--ray-timeout", type=SECONDS, default=RAY_TIMEOUT_S, metavar="SECONDS",
                   help=f"seconds a --ray ADDRESS with a port has to accept a connection "
                        f"before the sweep gives up, {SECONDS.allowed} (default "
                        f"{RAY_TIMEOUT_S:g})")
    p.alias(ranges="param", path="points", ray_address="ray", ray_timeout_s="ray_timeout")
    p.set_defaults(func=_cmd_sweep)

    p = command("calibrate", help="fit quasi-steady corrections to the bumblebee's "
                                  "CFD derivatives and test them on the dronefly and hawkmoth")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--out", metavar="DIR",
                   help="write calibration.json and the shipped variant's correction-set "
                        "file into DIR")
    p.set_defaults(func=_cmd_calibrate)

    p = command("render", help="video of the hover limit cycle (tracking camera)")
    p.add_argument("insect", help=INSECT_HELP)
    p.add_argument("--cycles", type=WINGBEATS, required=True,
                   help=f"wingbeats to film, {WINGBEATS.allowed}; a video holds at most "
                        "100000 frames (.mp4), 5000 (.gif)")
    p.add_argument("--out", required=True, help="FILE.mp4 or FILE.gif")
    p.add_argument("--perturb", type=parse_assignments, default={},
                   help="initial perturbation, e.g. q=0.05 (Sun's non-dimensional units)")
    p.add_argument("--frames-per-wingbeat", type=PER_WINGBEAT, default=10,
                   help=f"video frames per wingbeat, {PER_WINGBEAT.allowed} (default 10): "
                        "with --fps, sets the slow-motion factor")
    p.add_argument("--fps", type=FPS, default=25,
                   help=f"video frames per second of playback, {FPS.allowed} (default 25)")
    p.add_argument("--body", choices=("free", "planar"), default="free",
                   help="a 6-DoF free body (default) or planar sagittal joints")
    p.alias(wingbeats="cycles")
    p.set_defaults(func=_cmd_render)

    p = command("view", help="MuJoCo's interactive viewer on the hover limit cycle, "
                             "in slow motion (needs a display)")
    p.add_argument("insect", help=INSECT_HELP)
    p.add_argument("--body", choices=("free", "planar"), default="free",
                   help="a 6-DoF free body (default) or planar sagittal joints")
    p.add_argument("--slowdown", type=SECONDS, default=None,
                   help=f"wall time over simulated time, {SECONDS.allowed} (default: the "
                        "wingbeat frequency in Hz, one wingbeat per second)")
    p.add_argument("--no-arrows", action="store_true",
                   help="do not draw the wings' aerodynamic forces")
    p.add_argument("--max-seconds", type=SECONDS, default=None,
                   help=f"close the viewer after this many seconds of wall time, "
                        f"{SECONDS.allowed}")
    p.add_argument("--screenshot", metavar="FILE.png",
                   help="at the end, write the viewer's window as a PNG (X11 displays, "
                        "such as Xvfb's)")
    p.set_defaults(func=_cmd_view)

    p = command("gallery", help="a still of each built-in insect and the hawkmoth's "
                                "exponent plot, as PNG files (the README's pictures)")
    p.add_argument("--out", default="docs/gallery",
                   help="folder to write into (default docs/gallery)")
    p.set_defaults(func=_cmd_gallery)

    p = command("info", help="versions and the aerodynamics backend")
    p.set_defaults(func=_cmd_info)

    p = command("build-assets", help="regenerate assets/*.xml from the spec files")
    p.set_defaults(func=_cmd_build_assets)
    return parser


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    print(f"mjhover: warning: {message}", file=sys.stderr if file is None else file)


class Terminated(BaseException):
    """SIGTERM or SIGHUP arrived: unwind (removing temporary files) and exit 128 + signal."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _terminate(signum: int, frame: object) -> None:
    raise Terminated(signum)


@contextmanager
def _termination_unwinds() -> Iterator[None]:
    """SIGTERM and SIGHUP raise :class:`Terminated` for the block (main thread only); the
    previous handlers come back afterwards. A signal the process was started ignoring stays
    ignored: ``nohup mjhover ...`` keeps running when its terminal closes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.signal(sig, _terminate) for sig in TERMINATING_SIGNALS
                if signal.getsignal(sig) is not signal.SIG_IGN}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (see the module docstring).

    The warning state and the signal handlers are left as they were found.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        import mujoco  # noqa: F401  (MuJoCo reads MUJOCO_GL when imported, and may refuse it)
    except RuntimeError as exc:
        if "MUJOCO_GL" not in str(exc):
            raise
        print(f"mjhover: error: MUJOCO_GL: {os.environ.get('MUJOCO_GL', '')!r} is not an "
              "OpenGL backend MuJoCo knows; allowed egl, osmesa, glfw (Linux), cgl (macOS), "
              "wgl (Windows), or unset", file=sys.stderr)
        return 2
    with warnings.catch_warnings(), _termination_unwinds():
        warnings.showwarning = _one_line_warning   # catch_warnings restores it
        try:
            code = int(args.func(args))
            sys.stdout.flush()
            return code
        except MjhoverError as exc:   # in the words of the command line: flags
            print(f"mjhover: error: {in_flags(exc, args.flags)}", file=sys.stderr)
            return exc.exit_code
        except KeyboardInterrupt:
            print("mjhover: interrupted", file=sys.stderr)
            return 130
        except Terminated as exc:
            print(f"mjhover: terminated by {signal.Signals(exc.signum).name}", file=sys.stderr)
            return 128 + exc.signum
        except OSError as exc:   # an output could not be written: a full disk, a closed pipe
            _silence_stdout()
            where = f" ({exc.filename})" if exc.filename else ""
            print(f"mjhover: error: cannot write the output{where}: "
                  f"{exc.strerror or exc}", file=sys.stderr)
            return 1


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's final flush of what could not be
    written raises nothing more."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


if __name__ == "__main__":
    sys.exit(main())
