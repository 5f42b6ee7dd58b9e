"""The command line: results, and every bad-input case as exit code 2 with one stderr line."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from mjhover.cli import build_parser, in_flags, main
from mjhover.core.errors import (
    ClusterError,
    ConvergenceError,
    OutputPathError,
    ParameterError,
    SpecError,
)
from mjhover.spec import resolve_insect


def run(*args):
    """The real console entry point in a subprocess (exit code, stdout, stderr)."""
    proc = subprocess.run([sys.executable, "-m", "mjhover.cli", *args], capture_output=True,
                          text=True, timeout=300)
    return proc.returncode, proc.stdout, proc.stderr


def assert_one_line_error(capsys, argv, code=2, *needles):
    with pytest.raises(SystemExit) as exc:
        sys.exit(main(argv))
    assert exc.value.code == code
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[0]


def test_trim_json_in_a_subprocess():
    code, out, err = run("trim", "hawkmoth", "--json")
    assert code == 0, err
    data = json.loads(out)
    assert data["converged"] is True and data["iterations"] > 0
    assert set(data["kinematics"]) >= {"stroke_amplitude_deg", "mean_stroke_angle_deg",
                                       "alpha_down_deg", "alpha_up_deg", "frequency_hz"}
    assert all(abs(v) < 1e-6 for v in data["residual"].values())
    assert set(data["residual"]) == {"vertical_force_over_weight",
                                     "horizontal_force_over_weight",
                                     "pitch_moment_over_weight_chord"}


def test_unknown_insect_in_a_subprocess():
    code, out, err = run("trim", "bumblefly")
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "unknown insect 'bumblefly'" in err


@pytest.fixture
def bad_spec(tmp_path):
    text = resolve_insect("hawkmoth").read_text()
    path = tmp_path / "moth.toml"
    path.write_text(text.replace("stroke_amplitude_deg = { value = 121.0",
                                 "stroke_amplitude_deg = { value = 200.0"))
    return path


def test_bad_inputs(capsys, tmp_path, bad_spec):
    malformed = tmp_path / "broken.toml"
    malformed.write_text("[body\n")
    cases = [
        (["trim", "bumblefly"], "unknown insect"),
        (["trim", str(tmp_path / "nope.toml")], "spec file not found"),
        (["trim", str(malformed)], "malformed TOML"),
        (["trim", str(bad_spec)], "kinematics.stroke_amplitude_deg"),
        (["simulate", "hawkmoth", "--cycles", "-1"], "--cycles"),
        (["simulate", "hawkmoth", "--cycles", "many"], "--cycles"),
        (["simulate", "hawkmoth", "--cycles", "1", "--body", "wobbly"], "--body"),
        (["simulate", "hawkmoth", "--cycles", "1", "--perturb", "u"], "--perturb"),
        (["simulate", "hawkmoth", "--cycles", "1", "--perturb", "u=fast"], "--perturb"),
        (["simulate", "hawkmoth", "--cycles", "1", "--perturb", "yaw=1"], "--perturb: "),
        (["simulate", "hawkmoth", "--cycles", "1", "--out", "run.txt"], "--out"),
        (["simulate", "hawkmoth"], "--cycles"),
        (["fly", "hawkmoth"], "invalid choice"),
    ]
    for argv, needle in cases:
        assert_one_line_error(capsys, argv, 2, needle)


def test_solver_failure_exits_1_with_its_residual(capsys, tmp_path):
    heavy = tmp_path / "heavy.toml"
    heavy.write_text(resolve_insect("hawkmoth").read_text().replace(
        "mass_mg = { value = 1648.0", "mass_mg = { value = 6000.0"))
    assert main(["trim", str(heavy)]) == 1
    captured = capsys.readouterr()
    assert "NOT converged" in captured.out
    assert "residual" in captured.err and len(captured.err.strip().splitlines()) == 1


def test_divergence_exits_1_with_time_and_state(capsys):
    assert main(["simulate", "hawkmoth", "--cycles", "20", "--perturb", "q=0.3",
                 "--max-attitude-deg", "20"]) == 1
    err = capsys.readouterr().err
    assert "diverged at t =" in err and "theta=" in err and len(err.strip().splitlines()) == 1


def test_simulate_writes_csv(capsys, tmp_path):
    out = tmp_path / "flight.csv"
    assert main(["simulate", "dronefly", "--cycles", "1", "--out", str(out),
                 "--samples-per-wingbeat", "10"]) == 0
    header = out.read_text().splitlines()[0].split(",")
    assert header[:5] == ["t_ms", "u_m_s", "w_m_s", "q_rad_s", "theta_rad"]
    assert len(out.read_text().splitlines()) == 12
    assert "mean aerodynamic force / weight over the flight: vertical 1.0000" in (
        capsys.readouterr().out)   # one whole wingbeat of the limit cycle


def simulate_flags():
    return build_parser().commands["simulate"].flags


def test_the_flags_of_a_command_stand_for_the_library_parameters():
    flags = simulate_flags()
    assert flags["out"] == "--out" and flags["body"] == "--body"
    assert flags["samples_per_wingbeat"] == "--samples-per-wingbeat"
    assert flags["wingbeats"] == "--cycles"   # simulate(sim, wingbeats) under --cycles
    assert "insect" not in flags and "help" not in flags   # a positional has no flag
    sweep = build_parser().commands["sweep"].flags
    assert sweep["ray_address"] == sweep["ray"] == "--ray"


@pytest.mark.parametrize(("error", "shown"), [
    (ParameterError("body: 'x' is not one of planar, free"),
     "--body: 'x' is not one of planar, free"),
    (OutputPathError("out: 'a.txt' must end in .npz or .csv"),
     "--out: 'a.txt' must end in .npz or .csv"),
    (ParameterError("samples_per_wingbeat: must be >= 1, got 0"),
     "--samples-per-wingbeat: must be >= 1, got 0"),
    (ParameterError("wingbeats: must be a positive number, got 0"),
     "--cycles: must be a positive number, got 0"),
    (ParameterError("perturb yaw: unknown"), "--perturb yaw: unknown"),
    (ClusterError("ray: cannot reach"), "ray: cannot reach"),   # no --ray in simulate
    # a spec names fields and sections, which no flag stands for
    (SpecError("body: missing section in moth.toml"), "body: missing section in moth.toml"),
    # ...a spec key given as an argument's value, and a spec named like an option, too
    (SpecError("out: unknown key; a key is SECTION.FIELD"),
     "out: unknown key; a key is SECTION.FIELD"),
    (ConvergenceError("body: no hover limit cycle", 1.0),
     "body: no hover limit cycle (residual 1.000e+00)"),
    # ...but a bad row of an argument's file names the argument
    (ParameterError("path: p.csv, line 3: wing.mass_mg: -1 is outside"),
     "--out: p.csv, line 3: wing.mass_mg: -1 is outside"),
    (SpecError("body.mass_mg: -1 is outside"), "body.mass_mg: -1 is outside"),
    (ParameterError("body.x: y"), "body.x: y"),
    (ParameterError("the body diverged: out"), "the body diverged: out"),
    (ConvergenceError("out of luck", 1.0), "out of luck (residual 1.000e+00)"),
])
def test_the_cli_says_a_library_parameter_as_its_flag(error, shown):
    assert in_flags(error, simulate_flags()) == shown


def test_a_library_error_is_shown_with_the_flag_typed(capsys, tmp_path):
    assert_one_line_error(capsys, ["simulate", "dronefly", "--cycles", "1e-9"], 2,
                          "mjhover: error: --cycles: ")
    assert_one_line_error(capsys, ["render", "dronefly", "--cycles", "1", "--out",
                                   str(tmp_path / "x.txt")], 2, "mjhover: error: --out: ")
