"""Findings 1-5 (docs/checks.md#12-findings-to-reproduce) and the numerical checks
(docs/checks.md#2-how-a-result-is-checked).

The full analysis of each built-in insect runs once per session (module fixture); every test
then asserts one physical or numerical property of it.
"""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from mjhover.analysis.averaged import along_orbit_matrix, system_matrix, vector_field
from mjhover.analysis.orbit import OrbitGuess, find_orbit, orbit_unknowns
from mjhover.analysis.stability import SIGN_SAFETY, Options, analyse, halving_changes
from mjhover.cli import main
from mjhover.core.errors import ConvergenceError
from mjhover.core.io import complex_values, dumps
from mjhover.insect.bodystate import LONGITUDINAL, state_scales
from mjhover.numerics.differences import central_quotient
from mjhover.numerics.floquet import display_order
from mjhover.physics.callbacks import REGISTRY
from mjhover.physics.simulator import Simulator
from mjhover.viz.text import format_stability

INSECTS = ("dronefly", "hawkmoth")


@pytest.fixture(scope="module")
def reports(specs):
    return {name: analyse(specs[name], Options(validate=True)).to_dict() for name in INSECTS}


def structure(values) -> tuple[int, int, int]:
    """(complex pairs with Re > 0, complex with Re < 0, negative real) counts."""
    v = complex_values(values)
    pairs_up = sum(1 for x in v if x.imag > 1e-12 and x.real > 0)
    pairs_down = sum(1 for x in v if x.imag > 1e-12 and x.real < 0)
    neg_real = sum(1 for x in v if abs(x.imag) <= 1e-12 and x.real < 0)
    return pairs_up, pairs_down, neg_real


@pytest.mark.parametrize("name", INSECTS)
def test_numerics(reports, name):
    d = reports[name]["diagnostics"]
    assert d["orbit_residual"] < 1e-10
    assert np.all(np.abs(complex_values(d["symmetry_multipliers"]) - 1) < 1e-6)
    assert d["symmetry_coupling"] < 1e-6
    assert d["monodromy_methods_rel_diff"] < 1e-6
    assert d["eps_sweep_max_rel_spread"] < 0.01
    assert d["timestep_halving_max_rel_change"] < 1e-3
    # far from a stability boundary, every growth rate's sign is resolved
    changes = d["timestep_halving"]
    assert all(c["sign_resolved"] for c in changes.values())
    assert "WARNING" not in format_stability(reports[name])
    lat = reports[name]["lateral"]
    assert np.all(np.abs(complex_values(lat["symmetry_multipliers"]) - 1) < 1e-6)
    assert lat["longitudinal_rel_diff_vs_planar"] < 1e-6   # 6 DoF reproduces the planar model
    assert lat["longitudinal_lateral_coupling"] < 1e-6     # symmetric flapping decouples them


@pytest.mark.parametrize("name", INSECTS)
@pytest.mark.parametrize("theory", ["floquet", "averaged", "averaged_along_orbit"])
def test_finding_1_and_2_one_unstable_oscillatory_and_two_subsidences(reports, name, theory):
    key = "exponents" if theory == "floquet" else "eigenvalues"
    assert structure(reports[name][theory][key]) == (1, 0, 2)


def test_finding_3_dronefly_theories_agree(reports):
    fl = display_order(complex_values(reports["dronefly"]["floquet"]["exponents"]))
    av = display_order(complex_values(reports["dronefly"]["averaged"]["eigenvalues"]))
    assert abs(av[0].real - fl[0].real) / fl[0].real <= 0.03
    assert np.allclose(fl, av, rtol=0.05)


def test_finding_4_hawkmoth_averaged_over_predicts_the_growth_rate(reports):
    fl = display_order(complex_values(reports["hawkmoth"]["floquet"]["exponents"]))
    av = display_order(complex_values(reports["hawkmoth"]["averaged"]["eigenvalues"]))
    assert av[0].real >= 1.10 * fl[0].real


@pytest.mark.parametrize("name", INSECTS)
def test_finding_5_nonlinear_flight_follows_floquet(reports, name):
    v = reports[name]["validation"]["unstable_oscillatory"]
    assert v["rel_error_floquet"] <= 0.03
    assert v["rel_error_frequency"] <= 0.03
    for mode in ("fast_subsidence", "slow_subsidence"):
        assert reports[name]["validation"][mode]["rel_error_floquet"] <= 0.03
    if name == "hawkmoth":
        assert v["rel_error_averaged"] > 0.10
    else:
        assert v["rel_error_averaged"] <= 0.03


def test_against_wu_and_sun(reports):
    drone = reports["dronefly"]["ratios_to_reference"]["floquet"]
    for key in ("re_rho_1_2", "im_rho_1_2", "rho_3_fast", "rho_4_slow"):
        assert 0.7 <= drone[key] <= 1.3, key
    hawk = reports["hawkmoth"]["ratios_to_reference"]["floquet"]
    for key in ("im_rho_1_2", "rho_3_fast"):
        assert 0.6 <= hawk[key] <= 1.4, key


@pytest.mark.parametrize("name", INSECTS)
def test_free_orbit_needs_more_lift_than_the_fixed_body_trim(reports, name):
    trims = reports[name]["orbit"]["trim"]
    free, fixed = trims["free_flight"], trims["fixed_body"]
    assert free["alpha_down_deg"] > fixed["alpha_down_deg"]
    assert free["alpha_up_deg"] > fixed["alpha_up_deg"]


@pytest.mark.parametrize("name", INSECTS)
def test_averaged_derivatives_have_the_physical_signs(reports, name):
    d = reports[name]["averaged"]["derivatives"]
    assert d["Xu"] < 0     # forward speed meets drag
    assert d["Zw"] < 0     # heave is damped
    assert d["Mu"] > 0     # forward speed pitches the nose up: the classic hover instability
    assert d["Mq"] < 0     # pitch rate is damped


def test_hawkmoth_body_oscillates_much_more_than_the_dronefly(reports):
    hawk = reports["hawkmoth"]["orbit"]["amplitudes"]
    drone = reports["dronefly"]["orbit"]["amplitudes"]
    assert hawk["theta_deg"] > 5 * drone["theta_deg"]
    assert hawk["u_over_U"] > 5 * drone["u_over_U"]


def test_system_matrix_takes_published_derivatives():
    derivatives = dict(Xu=-1.0, Xw=0.0, Xq=0.0, Zu=0.0, Zw=-2.0, Zq=0.0, Mu=0.0, Mw=0.0,
                       Mq=-3.0)
    A = system_matrix(derivatives, m_plus=2.0, Iy_plus=1.5, g_plus=0.0)
    assert np.allclose(sorted(np.linalg.eigvals(A).real), [-2.0, -1.0, -0.5, 0.0])
    with pytest.raises(ValueError, match="Mq"):
        system_matrix({k: v for k, v in derivatives.items() if k != "Mq"}, 1, 1, 0)


def test_json_is_complete_and_plain(reports):
    data = json.loads(dumps(reports["hawkmoth"]))
    for key in ("exponents", "multipliers", "modes"):
        assert key in data["floquet"]
    for key in ("eigenvalues", "derivatives", "m_plus", "Iy_plus", "g_plus"):
        assert key in data["averaged"]
    assert "eigenvalues" in data["averaged_along_orbit"]
    assert {"source", "floquet", "averaged"} <= set(data["reference"])
    assert {"orbit_residual", "symmetry_multipliers", "monodromy_methods_rel_diff"} <= set(
        data["diagnostics"])
    v = data["validation"]["unstable_oscillatory"]
    assert {"growth_rate_fit", "frequency_fit", "rel_error_floquet", "rel_error_frequency",
            "rel_error_averaged"} <= set(v)
    first = data["floquet"]["exponents"][0]
    assert set(first) == {"re", "im"} and first["im"] > 0
    re = [e["re"] for e in data["floquet"]["exponents"]]
    assert re == sorted(re, reverse=True)


@pytest.mark.slow
def test_no_orbit_at_a_small_stroke_amplitude(specs):
    """A fixed-body trim exists for a 110 deg hawkmoth, but no free orbit
    (docs/checks.md#3-what-an-independent-implementation-found)."""
    spec = specs["hawkmoth"].with_values({"kinematics.stroke_amplitude_deg": 110.0})
    sim = Simulator(spec)
    with pytest.raises(ConvergenceError, match="no hover limit cycle") as err:
        find_orbit(sim, max_iterations=12)
    assert err.value.residual > 1e-10
    failed = err.value.result   # the partial result rides on the error
    assert not failed.success and failed.status != 0 and failed.residual == err.value.residual
    assert failed.nit <= 12 and failed.history[-1] == failed.residual


def test_orbit_started_from_another_orbit(specs, trims):
    """The timestep-halved and the 6-DoF orbits, shot from the planar one, are the orbits
    shot from rest, in fewer iterations (the 6-DoF one in none: no Jacobian is computed)."""
    spec = specs["dronefly"]
    planar = find_orbit(Simulator(spec), trims["dronefly"])
    fine = Simulator(spec.with_values({"simulation.steps_per_wingbeat": 400}))
    free = Simulator(spec, "free")
    for sim, max_nit in ((fine, 2), (free, 0)):
        cold = find_orbit(sim, trims["dronefly"])
        warm = find_orbit(sim, trims["dronefly"], guess=OrbitGuess(orbit_unknowns(planar)))
        assert warm.success and warm.nit <= max_nit < cold.nit
        for name in ("u", "w", "q", "theta"):
            assert abs(warm.state[name] - cold.state[name]) < 1e-9 * max(
                1.0, abs(cold.state[name]))
        assert abs(warm.kinematics.alpha_down - cold.kinematics.alpha_down) < 1e-9


def test_stability_cli_json(capsys):
    assert main(["stability", "dronefly", "--json", "--skip-checks", "--no-lateral"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["insect"] == "dronefly" and "reference" in data


def test_to_dict_is_the_stability_json(specs, capsys):
    """Issue 20, defect 6: ``to_dict()`` is plain JSON, and exactly what ``mjhover stability
    --json`` prints; the report's sections keep their numpy values."""
    report = analyse(specs["dronefly"], Options(checks=False, lateral=False))
    report.orbit.sim.close()
    data = report.to_dict()
    text = json.dumps(data, allow_nan=False)   # TypeError on an ndarray or a complex
    assert json.loads(text) == data
    assert main(["stability", "dronefly", "--json", "--skip-checks", "--no-lateral"]) == 0
    assert json.loads(capsys.readouterr().out) == data
    np.testing.assert_array_equal(complex_values(data["floquet"]["exponents"]),
                                  report.floquet["exponents"])
    assert isinstance(report.floquet["exponents"], np.ndarray)


def test_stability_cli_writes_plots(tmp_path, capsys):
    out = tmp_path / "plots"
    assert main(["stability", "hawkmoth", "--skip-checks", "--no-lateral", "--validate",
                 "--plot", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Wu & Sun 2012 Floquet (CFD)" in text and "mjhover Floquet (QS)" in text
    for name in ("exponents", "orbit", "validation"):
        path = out / f"hawkmoth_{name}.png"
        assert path.stat().st_size > 10_000


@pytest.mark.parametrize("name", INSECTS)
def test_lateral_text_of_a_wu_sun_insect(reports, name):
    """Wu & Sun 2012 studied these insects but gave no lateral exponents: the text says so
    (issue 20, item 21: the others have no published lateral reference at all)."""
    from mjhover.viz.text import format_stability

    line = next(x for x in format_stability(reports[name]).splitlines()
                if x.startswith("Lateral exponents"))
    assert "not given by Wu & Sun" in line


def test_halving_changes_per_exponent():
    """The halving diagnostic names the exponents in display order, matches the halved ones
    one to one whatever their order, and tells a sign flip of a small growth rate that the
    relative change hides."""
    coarse = np.array([0.001 + 0.3j, 0.001 - 0.3j, -0.5, -0.1])
    fine = np.array([-0.1002, -0.5001, -0.0005 - 0.3001j, -0.0005 + 0.3001j])
    c = halving_changes(coarse, fine)
    assert list(c) == ["rho_1", "rho_2", "rho_3", "rho_4"]
    assert c["rho_1"]["exponent"].imag > 0 and c["rho_2"]["exponent"] == np.conj(
        c["rho_1"]["exponent"])
    assert c["rho_1"]["halved"] == -0.0005 + 0.3001j and c["rho_2"]["halved"] == -0.0005 - 0.3001j
    assert c["rho_3"]["halved"] == -0.5001 and c["rho_4"]["halved"] == -0.1002
    for entry in c.values():   # the complex change bounds the real part's
        assert entry["abs_change"] >= entry["re_abs_change"]
        assert entry["rel_change"] == pytest.approx(entry["abs_change"]
                                                    / abs(entry["exponent"]))
    # the pair's growth rate changes sign: unresolved, though its relative change is small
    assert not c["rho_1"]["sign_resolved"] and not c["rho_2"]["sign_resolved"]
    assert c["rho_1"]["rel_change"] < 1e-2 < c["rho_1"]["re_abs_change"] / 0.001
    assert c["rho_3"]["sign_resolved"] and c["rho_4"]["sign_resolved"]
    # the rule is |Re| > SIGN_SAFETY * |Re change|, strictly
    at = SIGN_SAFETY * 0.25
    assert not halving_changes(np.array([-at]), np.array([-at + 0.25]))["rho_1"]["sign_resolved"]
    assert halving_changes(np.array([-at]), np.array([-at + 0.2]))["rho_1"]["sign_resolved"]


def test_sign_unresolved_at_the_halved_grids_own_boundary(specs):
    """Issue 21, item 2: near a Neimark-Sacker boundary (the hawkmoth's wing-root offset) a
    coarse grid's growth rate is within its halving change of zero, and the diagnostic and the
    text say that its sign is not resolved.

    The point is located, not copied: a secant search on the wing-root offset for Re rho_1 = 0
    at the halved grid (2N steps). There the coarse value differs from zero by just its
    change, |Re rho_1(N)| ~ |Re change| < SIGN_SAFETY * |Re change|, whatever the numerics'
    accuracy. A deliberately coarse grid (100 steps per wingbeat) keeps it fast."""
    spec = specs["hawkmoth"].with_values({"simulation.steps_per_wingbeat": 100})
    options = Options(lateral=False, budget=False, cross_check=False)

    def at(offset: float) -> dict:
        report = analyse(spec.with_values({"body.wing_root_offset_body_lengths": offset}),
                         options)
        report.orbit.sim.close()
        return report.to_dict()

    def re_fine(data: dict) -> float:
        return data["diagnostics"]["timestep_halving"]["rho_1"]["halved"]["re"]

    points = [(x, at(x)) for x in (-0.027, -0.015)]
    for _ in range(6):
        (x0, d0), (x1, d1) = points[-2:]
        change = d1["diagnostics"]["timestep_halving"]["rho_1"]["re_abs_change"]
        if abs(re_fine(d1)) < 0.25 * change:
            break
        x2 = x1 - re_fine(d1) * (x1 - x0) / (re_fine(d1) - re_fine(d0))
        points.append((x2, at(x2)))
    data = points[-1][1]
    changes = data["diagnostics"]["timestep_halving"]
    assert abs(re_fine(data)) < 0.25 * changes["rho_1"]["re_abs_change"]
    assert not changes["rho_1"]["sign_resolved"] and not changes["rho_2"]["sign_resolved"]
    assert changes["rho_3"]["sign_resolved"] and changes["rho_4"]["sign_resolved"]
    text = format_stability(data)
    lines = text.splitlines()
    at_warning = [j for j, line in enumerate(lines) if "WARNING" in line]
    assert len(at_warning) == 1 and "rho_1,2" in lines[at_warning[0]]
    advice = " ".join(lines[at_warning[0]:at_warning[0] + 2])
    assert "simulation.steps_per_wingbeat" in advice and "--" not in advice   # no CLI flag
    assert json.loads(json.dumps(data, allow_nan=False)) == data


def test_the_cycle_average_of_a_is_the_one_probe_vector_field_bitwise(specs, trims):
    """along_orbit_matrix, written for the planar joints, is the plain definition: per phase
    the wings placed, each state moved by +-eps, vector_field, central_quotient, summed in
    order; equal to the last bit."""
    sim = Simulator(specs["dronefly"])
    orbit = find_orbit(sim, trims["dronefly"])
    eps = 1e-6
    d = mujoco.MjData(sim.model)
    sim.set_kinematics(orbit.kinematics, data=d)
    scales = state_scales(sim.spec, LONGITUDINAL)
    n = sim.steps_per_wingbeat
    total = np.zeros((4, 4))
    with REGISTRY.installed():
        for k in range(n):
            base = dict(zip(orbit.period_run.names, orbit.period_run.samples[k], strict=True))
            t = k * sim.period / n
            sim.place_wings(t, data=d)
            d.time = t
            plus, minus = [], []
            for j, var in enumerate(LONGITUDINAL):
                hi, lo = dict(base), dict(base)
                hi[var] += eps * scales[j]
                lo[var] -= eps * scales[j]
                plus.append(vector_field(sim, d, hi, scales))
                minus.append(vector_field(sim, d, lo, scales))
            total += central_quotient(plus, minus, eps)
    assert along_orbit_matrix(orbit, eps).tobytes() == (total / n).tobytes()
    sim.close()


def test_the_batched_forward_of_a_is_the_loop_bitwise(specs, trims, monkeypatch):
    """The one threaded mujoco.batch forward of A(t)'s probes (on the hawkmoth's refined
    grid) gives what mj_forward gives probe by probe on one MjData; it may, because each
    probe's state is all mj_forward reads: no activations, no constraints."""
    sim = Simulator(specs["hawkmoth"])
    assert sim.model.na == 0 and sim.model.neq == 0
    assert sim.data.nefc == 0 and sim.model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    orbit = find_orbit(sim, trims["hawkmoth"])
    batched = along_orbit_matrix(orbit)
    monkeypatch.setattr(REGISTRY, "dispatches_natively", lambda: False)   # the loop
    assert along_orbit_matrix(orbit).tobytes() == batched.tobytes()
    sim.close()
