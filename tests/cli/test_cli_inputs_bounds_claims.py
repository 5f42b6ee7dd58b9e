"""The command line: no input is ever an output, every count has a range, a folder is held by
one run, and the help and messages speak of flags (issue 20, defects 2, 4, 5; items 16, 21)."""

from __future__ import annotations

import fcntl
import math
import os
import shutil

import pytest

import mjhover.studies.continuation as continuation
from mjhover.cli import build_parser, main
from mjhover.spec import BUILTIN_INSECTS, builtin_spec, resolve_insect


def one_line_error(capsys, argv, *needles, code=2):
    """``main(argv)`` exits ``code`` (argparse's errors included) with one stderr line."""
    try:
        got = main(argv)
    except SystemExit as exc:
        got = exc.code
    assert got == code
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mjhover: error: "), err
    for needle in needles:
        assert needle in lines[0], err
    return lines[0]


# (command line, the spec's file name inside tmp_path, the flag): the spec is copied to a
# file the command would write
OVERWRITES = {
    "simulate --out": (["simulate", "{spec}", "--cycles", "1", "--out", "h.csv"],
                       "h.csv", "--out"),
    "render --out": (["render", "{spec}", "--cycles", "1", "--out", "h.gif"], "h.gif",
                     "--out"),
    "view --screenshot": (["view", "{spec}", "--screenshot", "h.png"], "h.png",
                          "--screenshot"),
    "stability --plot": (["stability", "{spec}", "--skip-checks", "--no-lateral",
                          "--plot", "."], "hawkmoth_orbit.png", "--plot"),
    "continue --out": (["continue", "{spec}", "--param", "kinematics.frequency_hz=26:27",
                        "--out", "d"], "d/continuation.json", "--out"),
    "sweep --out (a plot)": (["sweep", "{spec}", "--param",
                              "kinematics.frequency_hz=26:27:1", "--out", "d"],
                             "d/exponents.png", "--out"),
}


@pytest.mark.parametrize("case", list(OVERWRITES))
def test_no_command_overwrites_its_spec_whatever_its_name(case, tmp_path, monkeypatch,
                                                          capsys):
    argv, name, flag = OVERWRITES[case]
    monkeypatch.chdir(tmp_path)
    spec = tmp_path / name
    spec.parent.mkdir(exist_ok=True)
    shutil.copy(resolve_insect("hawkmoth"), spec)
    before = spec.read_bytes()
    one_line_error(capsys, [a.replace("{spec}", name) for a in argv], flag,
                   "would overwrite its input")
    assert spec.read_bytes() == before


def test_a_hard_link_to_the_spec_is_not_an_output(tmp_path, capsys):
    spec = tmp_path / "h.toml"
    shutil.copy(resolve_insect("hawkmoth"), spec)
    os.link(spec, tmp_path / "same.csv")
    one_line_error(capsys, ["simulate", str(spec), "--cycles", "1", "--out",
                            str(tmp_path / "same.csv")], "--out", "would overwrite")


def test_a_sweep_never_overwrites_its_points_file(tmp_path, capsys):
    out = tmp_path / "d"
    out.mkdir()
    (out / "exponents.png").write_text("kinematics.frequency_hz\n26\n")
    one_line_error(capsys, ["sweep", "hawkmoth", "--points", str(out / "exponents.png"),
                            "--out", str(out)], "--out", "would overwrite its input")


# every count or duration the CLI turns into steps, frames, points or processes
BOUNDS = [
    (["simulate", "hawkmoth", "--cycles", "{v}"], "--cycles", ["1e308", "inf", "0", "1e6"]),
    (["simulate", "hawkmoth", "--cycles", "1", "--samples-per-wingbeat", "{v}"],
     "--samples-per-wingbeat", ["0", "10" * 12, "1e3"]),
    (["render", "hawkmoth", "--out", "x.gif", "--cycles", "{v}"], "--cycles", ["1e308"]),
    (["render", "hawkmoth", "--out", "x.gif", "--cycles", "1", "--frames-per-wingbeat",
      "{v}"], "--frames-per-wingbeat", ["10" * 12, "0"]),
    (["render", "hawkmoth", "--out", "x.gif", "--cycles", "1", "--fps", "{v}"], "--fps",
     ["10" * 12, "0"]),
    (["continue", "hawkmoth", "--param", "kinematics.frequency_hz=26:27", "--out", "d",
      "--max-points", "{v}"], "--max-points", ["10" * 12, "0"]),
    (["continue", "hawkmoth", "--param", "kinematics.frequency_hz=26:27", "--out", "d",
      "--jobs", "{v}"], "--jobs", ["10" * 12]),
    (["sweep", "hawkmoth", "--param", "kinematics.frequency_hz=26:27:2", "--out", "d",
      "--jobs", "{v}"], "--jobs", ["10" * 12]),
    (["sweep", "hawkmoth", "--param", "kinematics.frequency_hz=26:27:2", "--out", "d",
      "--ray", "--ray-timeout", "{v}"], "--ray-timeout", ["1e308", "0", "nan"]),
    (["view", "hawkmoth", "--max-seconds", "{v}"], "--max-seconds", ["1e308"]),
    (["view", "hawkmoth", "--slowdown", "{v}"], "--slowdown", ["1e308"]),
    (["simulate", "hawkmoth", "--cycles", "1", "--max-attitude-deg", "{v}"],
     "--max-attitude-deg", ["0", "nan", "x"]),
    (["continue", "hawkmoth", "--param", "kinematics.frequency_hz=26:27", "--out", "d",
      "--step", "{v}"], "--step", ["-1", "inf"]),
    (["stability", "hawkmoth", "--steps-per-wingbeat", "{v}"], "--steps-per-wingbeat",
     ["19", "100001", "1e3", "nan"]),
]


@pytest.mark.parametrize(("argv", "flag", "value"), [
    pytest.param(argv, flag, v, id=f"{argv[0]} {flag} {v[:8]}")
    for argv, flag, values in BOUNDS for v in values])
def test_every_count_has_a_range(argv, flag, value, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    line = one_line_error(capsys, [a.replace("{v}", value) for a in argv], flag, "allowed")
    assert any(c.isdigit() for c in line.split("allowed", 1)[1])   # the range, in numbers
    assert list(tmp_path.iterdir()) == []


def test_each_bounded_flag_states_its_range_in_its_help():
    parser = build_parser()
    for command, flag in [("simulate", "--cycles"), ("render", "--fps"),
                          ("continue", "--max-points"), ("sweep", "--ray-timeout"),
                          ("stability", "--steps-per-wingbeat")]:
        action = next(a for a in parser.commands[command]._actions if flag in a.option_strings)
        assert action.type.allowed in action.help


def test_simulate_help_gives_each_built_in_its_own_timesteps(capsys):
    with pytest.raises(SystemExit):
        main(["simulate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    steps = {name: builtin_spec(name).simulation.steps_per_wingbeat for name in BUILTIN_INSECTS}
    if len(set(steps.values())) > 1:
        assert f"{steps['hawkmoth']} for the hawkmoth" in text
        assert "for the built-ins" not in text
    else:
        assert f"{steps['hawkmoth']} for the built-ins" in text


def test_render_flies_the_planar_body_too(tmp_path, capsys):
    out = tmp_path / "planar.gif"
    assert main(["render", "dronefly", "--body", "planar", "--cycles", "0.5",
                 "--frames-per-wingbeat", "2", "--out", str(out)]) == 0
    assert out.stat().st_size > 1000
    assert build_parser().parse_args(["render", "dronefly", "--cycles", "1", "--out",
                                      "x.gif"]).body == "free"


def test_a_continuation_message_names_the_flag_not_the_keyword(tmp_path, monkeypatch,
                                                              capsys):
    """The library's message names its parameter follow_folds; the CLI says --follow-folds."""
    message = ("the branch folds near kinematics.frequency_hz = 26.5 (a turning point): no "
               "hover orbit beyond it; not followed (follow_folds follows it)")

    def folded(spec, key, start, stop, *args, **kwargs):
        return continuation.ContinuationResult(key, start, stop, "planar", False, message,
                                               parameters=("follow_folds",))

    monkeypatch.setattr(continuation, "continue_orbit", folded)
    out = tmp_path / "d"
    code = main(["continue", "hawkmoth", "--param", "kinematics.frequency_hz=26:27",
                 "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 1
    assert "(--follow-folds follows it)" in captured.err
    assert "follow_folds" not in captured.err + captured.out
    assert len(captured.err.strip().splitlines()) == 1


@pytest.mark.parametrize("command", [
    ["continue", "hawkmoth", "--param", "kinematics.frequency_hz=26:27"],
    ["sweep", "hawkmoth", "--param", "kinematics.frequency_hz=26:27:2"],
])
def test_a_folder_another_run_holds_is_refused_at_once(command, tmp_path, capsys):
    """Another run's claim (a flock on the folder, as mjhover.core.io.claimed_folder takes
    it) is held here: the command refuses the folder before any work."""
    out = tmp_path / "d"
    out.mkdir()
    fd = os.open(out, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        one_line_error(capsys, [*command, "--out", str(out)], "--out", "in use by another run")
    finally:
        os.close(fd)
    assert list(out.iterdir()) == []


def test_the_ray_address_where_nothing_listens_fails_fast_in_one_line(tmp_path, capsys):
    pytest.importorskip("ray")
    import socket
    import time

    with socket.socket() as s:   # a port that was free a moment ago: nothing listens there
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.perf_counter()
    one_line_error(capsys, ["sweep", "dronefly", "--param", "kinematics.frequency_hz=164:184:2",
                            "--ray", f"127.0.0.1:{port}", "--out", str(tmp_path / "x")],
                   "--ray:", f"127.0.0.1:{port}")
    assert time.perf_counter() - t0 < 30
    assert not (tmp_path / "x").exists()


def test_a_flag_and_the_library_state_a_range_alike():
    """The CLI's number types check as the library's require_int / require_in_range do and
    give the range in the same words: the flag's message is the library's, less its name."""
    import argparse

    from mjhover.cli import bounded
    from mjhover.core.errors import ParameterError, require_in_range, require_int

    for kind, low, high, text, library in [
            (int, 1, 10_000, "20000", lambda: require_int("x", 20000, 1, 10_000)),
            (float, 0, 1e6, "0", lambda: require_in_range("x", 0.0, 0, 1e6, lo_open=True)),
            (float, 0, 1e6, "nan", lambda: require_in_range("x", math.nan, 0, 1e6,
                                                            lo_open=True))]:
        with pytest.raises(ParameterError) as want:
            library()
        with pytest.raises(argparse.ArgumentTypeError) as got:
            bounded(kind, low, high, low_open=kind is float)(text)
        assert str(got.value) == str(want.value).removeprefix("x: ")
        assert bounded(kind, low, high, low_open=kind is float).allowed in str(got.value)


@pytest.mark.parametrize("argv", [
    ["--cycles", "100000", "--frames-per-wingbeat", "10000", "--out", "x.gif"],   # 2e7 frames
    ["--cycles", "501", "--out", "x.gif"],          # 5010 frames, kept in memory by a GIF
    ["--cycles", "100000", "--out", "x.mp4"],       # a million frames, a day of rendering
])
def test_render_bounds_the_frames_before_flying(argv, tmp_path, monkeypatch, capsys):
    """--cycles and --frames-per-wingbeat are each bounded; their product, the video's frame
    count, is too (the first line ran until killed, and then took a minute to write the GIF
    it had collected): one line naming --cycles, exit 2, no file."""
    monkeypatch.chdir(tmp_path)
    one_line_error(capsys, ["render", "dronefly", *argv], "--cycles", "frames")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("value", ["bogus", "nunpy"])
def test_an_unknown_backend_in_the_environment_is_one_line(value):
    """MJHOVER_BACKEND=nunpy fell silently back to the compiled backend: now one line naming
    the variable and its values, exit 2 (unset, empty, numpy, c and auto still run)."""
    import subprocess
    import sys

    env = {**os.environ, "MJHOVER_BACKEND": value}
    proc = subprocess.run([sys.executable, "-m", "mjhover.cli", "trim", "dronefly"], env=env,
                          capture_output=True, text=True, timeout=300)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert lines[0].startswith("mjhover: error: MJHOVER_BACKEND: ") and "numpy" in lines[0]
