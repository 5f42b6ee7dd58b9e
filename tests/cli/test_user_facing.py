"""What a user reads: failure guidance, labels, the mean force of a flight, help and info."""

from __future__ import annotations

import numpy as np
import pytest

from mjhover.analysis.flight import simulate
from mjhover.analysis.trim import body_fixed_trim
from mjhover.cli import build_parser, main
from mjhover.physics.simulator import Simulator
from mjhover.spec import load_spec, resolve_insect
from mjhover.viz.text import format_stability


def heavy_hawkmoth(tmp_path, mass_mg: float):
    path = tmp_path / "heavy.toml"
    path.write_text(resolve_insect("hawkmoth").read_text().replace(
        "mass_mg = { value = 1648.0", f"mass_mg = {{ value = {mass_mg}"))
    return load_spec(path)


def test_a_lift_deficit_says_how_short_and_what_to_change(tmp_path):
    result = body_fixed_trim(heavy_hawkmoth(tmp_path, 6000.0), raise_on_failure=False)
    assert not result.success
    short = -result.residual["vertical_force_over_weight"]
    assert 0.3 < short < 1.0        # at most 1648 mg of lift for 6000 mg of weight
    assert f"{short:.0%} short of the weight" in result.message
    assert "raise the stroke amplitude" in result.message


def test_the_mean_force_of_a_flight_on_the_limit_cycle_is_the_weight(specs):
    """Over whole wingbeats of the periodic orbit the momentum comes back: the mean
    aerodynamic force equals the weight (the old sampled mean read 0.993)."""
    flight = simulate(Simulator(specs["dronefly"]), 4)
    fx, fz = flight.mean_aero_force_over_weight
    assert abs(fz - 1.0) < 1e-6 and abs(fx) < 1e-6


def test_the_momentum_balance_agrees_with_the_recorded_force(specs):
    """Two routes to the mean aerodynamic force of a perturbed flight: the momentum balance,
    and the trapezoidal mean of the force recorded at every step."""
    sim = Simulator(specs["dronefly"])
    flight = simulate(sim, 3, perturb={"q": 0.05}, samples_per_wingbeat=200)
    t, fz = flight.columns["t_ms"], flight.columns["aero_fz_world_mN"]
    recorded = np.sum(0.5 * (fz[1:] + fz[:-1]) * np.diff(t)) / (t[-1] - t[0]) / sim.weight
    assert abs(recorded - flight.mean_aero_force_over_weight[1]) < 3e-3


def test_the_stability_text_has_no_minus_zero_and_notes_only_what_applies(specs):
    from mjhover.analysis.stability import Options, analyse

    text = format_stability(analyse(specs["dronefly"], Options(checks=False,
                                                               lateral=False)).to_dict())
    assert "@-0 " not in text and not text.rstrip().endswith("@-0")
    assert "M_u" not in text               # the quasi-steady-vs-CFD note is the hawkmoth's
    assert "Sun's procedure" in text


@pytest.mark.parametrize("option", ["--samples-per-wingbeat", "--frames-per-wingbeat", "--fps",
                                    "--max-attitude-deg"])
def test_every_option_has_help_with_its_default(option):
    parser = build_parser()
    actions = [a for sub in parser._subparsers._group_actions for p in sub.choices.values()
               for a in p._actions if option in a.option_strings]
    assert actions
    for action in actions:
        assert action.help and "default" in action.help


def test_info_names_the_dependencies_and_the_build(capsys):
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    for name in ("mujoco", "dm-control", "gymnasium", "numpy", "scipy", "matplotlib", "Python",
                 "aerodynamics backend", "MJHOVER_BACKEND", "OpenGL backend"):
        assert name in out


def test_stability_flies_the_grid_asked_for_and_halves_it(capsys):
    """``--steps-per-wingbeat`` is the grid the report says it used, and the timestep-halving
    check reruns at twice it (the warning's advice is something the CLI can do)."""
    assert load_spec("dronefly").simulation.steps_per_wingbeat != 60
    assert main(["stability", "dronefly", "--steps-per-wingbeat", "60", "--no-lateral"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "at 60 steps at 120" in text
