"""The bumblebee and the fruit fly, the derivative budget, published references by identity,
and the calibration experiment (docs/insects.md, docs/equations.md#35-the-derivative-budget,
docs/checks.md#4-calibration-against-cfd)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mjhover.analysis.averaged import (
    BUDGET_INGREDIENTS,
    DERIVATIVE_NAMES,
    derivative_budget,
    reference_scales,
    sun_derivatives,
    system_matrix,
)
from mjhover.analysis.reference import SUN_XIONG_2005, identify, reference_for
from mjhover.analysis.stability import Options, analyse
from mjhover.cli import main
from mjhover.core.io import complex_values
from mjhover.numerics.floquet import display_order
from mjhover.physics.simulator import Simulator
from mjhover.spec import BUILTIN_INSECTS, correction_set, load_spec, resolve_insect
from mjhover.studies.calibration import SHIPPED, SHIPPED_SET, VARIANTS, fit, residuals

NEW_INSECTS = ("bumblebee", "fruitfly")


@pytest.fixture(scope="module")
def new_reports(specs):
    return {name: analyse(specs[name], Options(lateral=False)).to_dict() for name in NEW_INSECTS}


@pytest.fixture(scope="module")
def budgets(specs, trims):
    out = {}
    for name in BUILTIN_INSECTS:
        sim = Simulator(specs[name])
        kin = trims[name].kinematics
        scales = reference_scales(sim, kin)
        out[name] = (sun_derivatives(sim, kin, scales), derivative_budget(sim, kin, scales))
        sim.close()
    return out


@pytest.mark.parametrize("name", NEW_INSECTS)
def test_new_insects_hover_with_checked_numerics(new_reports, name):
    r = new_reports[name]
    d = r["diagnostics"]
    assert d["orbit_residual"] < 1e-10
    assert np.all(np.abs(complex_values(d["symmetry_multipliers"]) - 1) < 1e-6)
    assert d["monodromy_methods_rel_diff"] < 1e-6
    assert all(c["sign_resolved"] for c in d["timestep_halving"].values())   # far from 0
    # light wings (0.26 % and 0.12 % of the mass per wing): Floquet and averaged agree
    fl = display_order(complex_values(r["floquet"]["exponents"]))
    av = display_order(complex_values(r["averaged"]["eigenvalues"]))
    assert np.max(np.abs(fl - av) / np.abs(av)) < 0.05


@pytest.mark.parametrize("name", BUILTIN_INSECTS)
def test_budget_closes_on_every_derivative(budgets, name):
    derivatives, budget = budgets[name]
    assert set(budget) == set(BUDGET_INGREDIENTS)
    for key in DERIVATIVE_NAMES:
        assert abs(sum(part[key] for part in budget.values()) - derivatives[key]) < 1e-10


@pytest.mark.parametrize("name", BUILTIN_INSECTS)
def test_budget_ingredients_that_physics_zeroes_vanish(budgets, name):
    """The body-fixed added mass does not see the body's velocity; the wings' inertia and
    weight have no cycle-mean derivative (Galilean invariance, and for q a mean of a time
    derivative), up to the N-phase quadrature of that mean."""
    derivatives, budget = budgets[name]
    for key in DERIVATIVE_NAMES:
        assert budget["added_mass"][key] == 0.0
        assert abs(budget["wing_inertia_and_gravity"][key]) < 1e-7
    # the translational force carries the heave and surge damping
    assert budget["translational"]["Zw"] == pytest.approx(derivatives["Zw"], rel=1e-2)
    assert budget["translational"]["Xu"] < 0


@pytest.mark.parametrize("name", BUILTIN_INSECTS)
def test_derivative_signs_have_their_physical_reasons(budgets, name):
    derivatives, budget = budgets[name]
    assert derivatives["Xu"] < 0     # forward speed meets drag
    assert derivatives["Zw"] < 0     # heave is damped
    assert derivatives["Mq"] < 0     # pitch rate is damped
    # roots above the centre of mass: the backward force from u pitches the nose up
    assert derivatives["Mu"] > 0 and budget["translational"]["Mu"] > 0
    # the wing speeds up on the half-stroke that meets the gust: the rotational force adds
    assert budget["rotational"]["Mu"] > 0


def test_published_bumblebee_derivatives_reproduce_the_published_mode_times():
    """Sun & Xiong's derivatives with m+, Iy+, g+ in Sun's matrix give their four published
    mode times: a check of our matrix form and of the sign of -g+. Not independent of the
    data: the three parameters are the ones with which those derivatives were found to
    reproduce the published eigenvalues (docs/insects.md#4-bumblebee), so four times from
    three parameters and the matrix form is what is checked."""
    ref = SUN_XIONG_2005
    A = system_matrix(ref["derivatives"], ref["m_plus"], ref["Iy_plus"], ref["g_plus"])
    pair, _, fast, slow = display_order(np.linalg.eigvals(A)) / 6.4e-3   # per s, T = 6.4 ms
    times = ref["mode_times_s"]
    assert math.log(2) / pair.real == pytest.approx(times["oscillatory_doubling_time_s"],
                                                    rel=0.05)
    assert 2 * math.pi / pair.imag == pytest.approx(times["oscillatory_period_s"], rel=0.03)
    assert math.log(2) / -fast.real == pytest.approx(times["fast_subsidence_half_life_s"],
                                                     rel=0.03)
    assert math.log(2) / -slow.real == pytest.approx(times["slow_subsidence_half_life_s"],
                                                     rel=0.05)


def test_bumblebee_json_carries_the_cfd_reference_with_our_ratios(new_reports):
    r = json.loads(json.dumps(new_reports["bumblebee"], default=str))
    ours = new_reports["bumblebee"]["averaged"]["derivatives"]
    ref, ratios = r["reference"], r["ratios_to_reference"]
    assert ref["derivatives"] == SUN_XIONG_2005["derivatives"]
    for key, theirs in ref["derivatives"].items():
        assert ratios["derivatives"][key] * theirs == pytest.approx(ours[key], rel=1e-12)
    for theory in ("floquet", "averaged"):
        for key, theirs in ref["mode_times_s"].items():
            mine = ratios[f"{theory}_mode_times_s"][key]
            assert ratios[f"{theory}_mode_times"][key] == pytest.approx(mine / theirs)
    assert "reference" not in new_reports["fruitfly"]     # nothing published to compare


def copied(tmp_path, name: str, edit) -> str:
    text = edit(resolve_insect(name).read_text())
    path = tmp_path / f"{name}_copy.toml"
    path.write_text(text)
    return str(path)


def test_an_edited_copy_is_a_different_insect(tmp_path):
    path = copied(tmp_path, "hawkmoth", lambda t: t.replace(
        "frequency_hz = { value = 26.3", "frequency_hz = { value = 30.0"))
    spec = load_spec(path)
    identity = identify(spec)
    assert identity.builtin == "hawkmoth" and identity.modified == ("kinematics.frequency_hz",)
    assert reference_for(spec) is None
    # the literature tag stays with the built-in's value
    assert spec.sources["kinematics.frequency_hz"].tag == "U"
    assert "26.3" in spec.sources["kinematics.frequency_hz"].source
    assert spec.sources["body.mass_mg"].tag == "V"        # untouched values keep theirs
    report = analyse(spec, Options(checks=False, lateral=False)).to_dict()
    assert "reference" not in report and "ratios_to_reference" not in report
    assert "modified from the built-in hawkmoth" in report["identity"]["note"]
    assert "kinematics.frequency_hz" in report["identity"]["note"]


def test_the_same_insect_keeps_its_reference(tmp_path, specs):
    renamed = load_spec(copied(tmp_path, "dronefly", lambda t: t.replace(
        'name = "dronefly"', 'name = "my_fly"')))
    assert identify(renamed).is_builtin_insect
    assert reference_for(renamed)["kind"] == "wu_sun_2012"
    other_model = specs["hawkmoth"].with_values({"aero.rotational_force": False,
                                                 "simulation.steps_per_wingbeat": 800})
    identity = identify(other_model)
    assert identity.is_builtin_insect
    assert identity.model_changes == ("aero.rotational_force", "simulation.steps_per_wingbeat")
    assert reference_for(other_model) is not None
    assert other_model.sources["aero.rotational_force"].tag == "U"   # set by the user
    other_grid = specs["dronefly"].with_values({"simulation.flip_substeps": 4,
                                               "simulation.flip_window_wingbeats": 0.05})
    assert identify(other_grid).model_changes == ("simulation.flip_substeps",
                                                  "simulation.flip_window_wingbeats")
    assert reference_for(other_grid)["kind"] == "wu_sun_2012"   # a step grid is no new insect


def test_with_values_marks_edited_values_as_the_users(specs):
    spec = specs["hawkmoth"].with_values({"wing.mass_mg": 40.0, "body.mass_mg": 1648.0})
    assert spec.sources["wing.mass_mg"].tag == "U"
    assert "47" in spec.sources["wing.mass_mg"].source
    assert spec.sources["body.mass_mg"].tag == "V"    # set to the value it had
    assert "wing.mass_mg" in spec.assumptions()


def test_the_shipped_correction_set_fits_the_bumblebee_better(specs):
    values, sources = correction_set(SHIPPED_SET)
    assert all(s.tag == "calibrated" for s in sources.values())
    corrected = specs["bumblebee"].with_corrections(SHIPPED_SET)
    assert all(corrected.sources[k].tag == "calibrated" for k in values)
    assert np.linalg.norm(residuals(corrected)) < 0.8 * np.linalg.norm(
        residuals(specs["bumblebee"]))
    # the default never applies it
    assert load_spec("bumblebee").aero.rotational_scale == 1.0


@pytest.mark.slow
def test_the_shipped_correction_set_is_the_fit_it_says(specs):
    variant = next(v for v in VARIANTS if v.name == SHIPPED)
    result = fit(variant, specs["bumblebee"])
    assert result.success
    values, _ = correction_set(SHIPPED_SET)
    for key, value in values.items():
        assert result.spec_values[key] == pytest.approx(value, rel=1e-4)


def test_cli_runs_the_new_insects(capsys):
    for name in NEW_INSECTS:
        assert main(["stability", name, "--json", "--skip-checks", "--no-lateral"]) == 0
        report = json.loads(capsys.readouterr().out)
        assert report["insect"] == name and "budget" in report["averaged"]
    with pytest.raises(SystemExit) as exit_:
        main(["stability", "hawkmoth", "--corrections", "nonsense"])
    assert exit_.value.code == 2
    assert "--corrections" in capsys.readouterr().err


def test_calibrate_writes_no_correction_set_from_a_failed_fit(tmp_path, monkeypatch, capsys):
    import mjhover.studies.calibration as calibration
    from mjhover.core.errors import ConvergenceError

    def fails(variant, base=None):
        raise ConvergenceError("bumblebee: body-fixed trim did not converge", 0.1)

    monkeypatch.setattr(calibration, "fit", fails)
    monkeypatch.setattr(calibration, "held_out",
                        lambda values, inflow="none", circulation="quasi_steady": {})
    assert main(["calibrate", "--out", str(tmp_path)]) == 1
    assert (tmp_path / "calibration.json").is_file()
    assert not list(tmp_path.glob("corrections_*.toml"))
    assert "did not converge" in capsys.readouterr().err


@pytest.mark.parametrize("name", NEW_INSECTS)
def test_lateral_text_names_no_study_that_never_looked(specs, name):
    """Issue 20, item 21: Wu & Sun never studied the bumblebee or the fruit fly; their
    lateral exponents have no published reference, and the text says so."""
    from mjhover.viz.text import format_stability

    report = analyse(specs[name], Options(checks=False, budget=False, cross_check=False))
    report.orbit.sim.close()
    data = report.to_dict()
    assert data.get("reference", {}).get("kind") != "wu_sun_2012"
    line = next(x for x in format_stability(data).splitlines()
                if x.startswith("Lateral exponents"))
    assert "no published lateral reference" in line and "Wu & Sun" not in line
