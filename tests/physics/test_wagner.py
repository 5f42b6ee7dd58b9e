"""The Wagner lag of the circulation (aero.circulation = "wagner", docs/stateful-aero.md
section 7) against Wagner's function, evaluated here independently by quadrature of
Theodorsen's function; the compiled backend against numpy; the lag's periodic response in the
cycle means against flying the held body; the stability report's lag modes against Jones'
decay rates on the reference section's clock.

The expected values are computed here from the spec's own numbers (the mean chord, r_2, U)
and from Jones' published constants, not from mjhover.insect.circulation.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scipy import integrate, special

from mjhover.core.errors import ParameterError
from mjhover.insect.model import model_xml
from mjhover.physics import native
from mjhover.physics.callbacks import REGISTRY
from mjhover.physics.simulator import Simulator

BACKENDS = ["numpy"] + (["c"] if native.library() is not None else [])
JONES = ((0.165, 0.0455), (0.335, 0.3))   # R. T. Jones 1940: (A_i, b_i)


def wagner(s: float) -> float:
    """Wagner's function at s semichords: 1/2 + (2/pi) int_0^inf (F(k) - 1/2)/k sin(k s) dk,
    F the real part of Theodorsen's function C(k) = H1(k) / (H1(k) + i H0(k)) (Hankel
    functions of the second kind); the head of the integral by adaptive quadrature, its tail
    by QUADPACK's Fourier integral."""
    def g(k: float) -> float:
        h1, h0 = special.hankel2(1, k), special.hankel2(0, k)
        return float((h1 / (h1 + 1j * h0)).real - 0.5) / k

    head = integrate.quad(lambda k: g(k) * math.sin(k * s), 0.0, 1.0, limit=200)[0]
    tail = integrate.quad(g, 1.0, np.inf, weight="sin", wvar=s, limlst=200)[0]
    return 0.5 + 2.0 / math.pi * (head + tail)


def jones(s: float) -> float:
    return 1.0 - sum(a * math.exp(-b * s) for a, b in JONES)


def wagner_spec(specs, name: str, **values):
    return specs[name].with_values({"aero.circulation": "wagner", **values})


def test_jones_is_within_its_known_error_of_wagners_function():
    """Jones' two exponentials against the quadrature: within 0.01 up to 100 semichords
    (Wagner's function rises from 1/2 at the start to 1)."""
    samples = [0.1, 0.5, 1, 2, 4, 6, 10, 15, 20, 30, 50, 100]
    exact = [wagner(s) for s in samples]
    assert wagner(1e-3) == pytest.approx(0.5, abs=1e-3)
    assert np.all(np.diff(exact) > 0) and exact[-1] < 1
    assert max(abs(jones(s) - w) for s, w in zip(samples, exact, strict=True)) < 0.01


def frozen_wings_at_speed(spec, backend: str, speed: float, pitch: float) -> Simulator:
    """A planar simulator whose body moves forward at ``speed`` (mm/ms) and whose wings are
    still, spread sideways at stroke angle 0 and pitched by ``pitch`` (rad): no gravity, the
    wing motors without gear and every dof's armature 1e8 mg mm^2 (so the air loads change the
    velocities by less than 1e-7 of themselves over the run), the lag's states at 0."""
    sim = Simulator(spec, "planar", backend=backend)
    m, d, ix = sim.model, sim.data, sim.handler.indices
    m.opt.gravity[:] = 0
    for side in ("left", "right"):
        for actuator in ix.wing_act[side]:
            m.actuator_gear[actuator, 0] = 0
    m.dof_armature[:] = 1e8
    sim.reset({"u": speed})
    for side in ("left", "right"):
        d.qpos[ix.wing_qpos[side]] = [0.0, 0.0, pitch]
        d.qvel[ix.wing_dof[side]] = 0.0
    with REGISTRY.installed():
        mujoco.mj_forward(m, d)
    return sim


@pytest.mark.parametrize("backend", BACKENDS)
def test_an_impulsive_start_follows_wagners_function(specs, backend):
    """Wagner's problem: a wing started impulsively at speed U and a fixed angle of attack.
    With the body moving and the wings still, every strip's circulation changes from 0 at
    t = 0; the lift (the force normal to the motion) over its quasi-steady value follows
    Wagner's function of s = 2 U t / c_bar within Jones' error, from 1/2 at the start."""
    spec = wagner_spec(specs, "bumblebee", **{"aero.added_mass": "none",
                                              "aero.rotational_force": False})
    speed, c_bar = 4.0, spec.wing.mean_chord_mm
    sim = frozen_wings_at_speed(spec, backend, speed, pitch=0.6)
    m, d, h = sim.model, sim.data, sim.handler
    start = d.time
    worst, worst_jones, ratios = 0.0, 0.0, []
    while 2 * speed * (d.time - start) / c_bar < 25:
        lagged = sum(w.force for w in h.wing_wrenches(m, d).values())
        steady = sum(w.force for w in h.lag_terms(m, d)[0].values())
        assert abs(steady[2]) > 0.5 * abs(steady[0])   # lift along z, drag along -x
        assert lagged[0] == pytest.approx(steady[0], rel=1e-6)   # the drag does not lag
        s = 2 * speed * (d.time - start) / c_bar
        ratios.append(lagged[2] / steady[2])
        worst_jones = max(worst_jones, abs(ratios[-1] - jones(s)))   # the model as built
        if s > 0 and len(ratios) % 25 == 0:
            worst = max(worst, abs(ratios[-1] - wagner(s)))   # the physics it stands for
        sim.step()
        sim.forward_velocities()
    assert ratios[0] == pytest.approx(0.5, abs=1e-12)
    assert np.all(np.diff(ratios) > 0)
    assert worst_jones < 1e-6
    assert worst < 0.01


@pytest.mark.parametrize("body", ["planar", "free"])
def test_the_lags_change_is_the_circulation_of_the_bodys_motion(specs, body):
    """dGamma, the change of a wing's reference circulation from its flapping's own, against
    the same section's circulation computed from MuJoCo's wing velocities twice: with the
    body moving (translating and rotating about every axis it has), and in a copy of the state
    with the body at rest and the wings' joint rates unchanged."""
    from mjhover.physics.aero import section_circulation

    spec = wagner_spec(specs, "hawkmoth")
    sim = Simulator(spec, body, backend="numpy")
    state = {"u": 0.5, "w": -0.3, "q": 0.02, "theta": 0.1}
    if body == "free":
        state.update({"v": 0.2, "p": -0.03, "r": 0.015, "phi": 0.05})
    sim.reset(state, time=2.1)
    m, d, h = sim.model, sim.data, sim.handler
    at_rest = mujoco.MjData(m)
    at_rest.qpos[:], at_rest.qvel[:], at_rest.time = d.qpos, d.qvel, d.time
    at_rest.qvel[h.indices.body_dofs] = 0.0
    sim.forward_velocities(at_rest)
    terms = h.lag_terms(m, d)[1]

    def circulation(data, side):
        vel = np.zeros(6)
        wid = h.indices.wing_id[side]
        mujoco.mj_objectVelocity(m, data, mujoco.mjtObj.mjOBJ_XBODY, wid, vel, 0)
        rot = data.xmat[wid].reshape(3, 3)
        return section_circulation(h.aero[side], rot.T @ vel[3:], rot.T @ vel[:3])[0]

    for side in ("left", "right"):
        expected = circulation(d, side) - circulation(at_rest, side)
        assert abs(expected) > 0.05 * abs(circulation(d, side))   # the body's motion counts
        assert terms[side].change == pytest.approx(expected, rel=1e-12, abs=1e-14)


def perturbed(sim: Simulator) -> None:
    """A moving, pitching body mid-stroke with every air-load state away from 0."""
    state = {"u": 0.3, "w": -0.2, "q": 0.01, "theta": 0.05}
    state.update({n: 0.3 * (i + 1) for i, n in enumerate(sim.aero_states)})
    sim.reset(state, time=1.3)


@pytest.mark.parametrize("body", ["planar", "free"])
@pytest.mark.parametrize("inflow", ["none", "momentum"])
def test_compiled_and_numpy_agree_with_the_lag(specs, body, inflow):
    """The wrenches, the lag's controls (its rates) and the generalized forces of the two
    backends at a perturbed state, and the whole state after one wingbeat."""
    if "c" not in BACKENDS:
        pytest.skip("compiled backend not built")
    spec = wagner_spec(specs, "hawkmoth", **{"aero.inflow": inflow})
    sims = {b: Simulator(spec, body, backend=b) for b in ("c", "numpy")}
    for sim in sims.values():
        perturbed(sim)
    c, n = (sims[b] for b in ("c", "numpy"))
    wc, wn = c.aero_wrenches(), n.aero_wrenches()
    for side in wc:
        for a, b in ((wc[side].force, wn[side].force), (wc[side].moment, wn[side].moment)):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * np.max(np.abs(b)))
    for sim in sims.values():
        sim.data.qfrc_passive[:] = 0
        with REGISTRY.installed():
            mujoco.mj_forward(sim.model, sim.data)
    lag = [a for ids in c.handler.lag_act.values() for a in ids]
    np.testing.assert_allclose(c.data.ctrl[lag], n.data.ctrl[lag], rtol=1e-12, atol=0)
    np.testing.assert_allclose(c.data.act_dot, n.data.act_dot, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(c.data.qfrc_passive, n.data.qfrc_passive, rtol=0,
                               atol=1e-12 * np.max(np.abs(n.data.qfrc_passive)))
    for sim in sims.values():
        sim.step(sim.steps_per_wingbeat)
    end_c, end_n = c.state(), n.state()
    for key, value in end_n.items():
        assert end_c[key] == pytest.approx(value, rel=1e-10, abs=1e-12), key


def test_the_lag_states_are_four_filters_with_jones_time_constants(specs):
    """Four force-free actuators with filter dynamics, tau_i = c_bar / (2 b_i U) with
    U = 2 Phi n r_2; none in the default models."""
    for spec in specs.values():
        assert "lag_" not in model_xml(spec, "planar")
    spec = wagner_spec(specs, "dronefly")
    sim = Simulator(spec, "free", backend="numpy")
    k = spec.kinematics
    u_ref = (2 * math.radians(k.stroke_amplitude_deg) * k.frequency_hz * 1e-3
             * spec.wing.r2_over_R * spec.wing.length_mm)
    m = sim.model
    for side, ids in sim.handler.lag_act.items():
        for actuator, (_, b) in zip(ids, JONES, strict=True):
            assert m.actuator_dyntype[actuator] == mujoco.mjtDyn.mjDYN_FILTER
            assert m.actuator_gainprm[actuator, 0] == 0 and not m.actuator_biasprm[actuator].any()
            assert m.actuator_dynprm[actuator, 0] == pytest.approx(
                spec.wing.mean_chord_mm / (2 * b * u_ref), rel=1e-11), side   # 12 digits in XML
    assert sim.aero_states == ("lag_slow", "lag_fast", "lag_slow_asym", "lag_fast_asym")
    state = {"lag_slow": 1.0, "lag_fast": -2.0, "lag_slow_asym": 0.25, "lag_fast_asym": 0.5}
    sim.reset(state)
    left, right = (sim.data.act[sim.handler.lag_adr[s]] for s in ("left", "right"))
    np.testing.assert_array_equal(left, [1.25, -1.5])
    np.testing.assert_array_equal(right, [0.75, -2.5])
    assert sim.air_state() == state


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_body_held_at_rest_sees_no_lag(specs, trims, backend):
    """With the body at rest the wings' circulation is their flapping's own, so the lag's
    change is 0 at every phase and the body-fixed trim's cycle means are quasi-steady's."""
    from mjhover.analysis.trim import cycle_mean

    kinematics = trims["bumblebee"].kinematics
    plain = Simulator(specs["bumblebee"], "planar", backend=backend)
    lagged = Simulator(wagner_spec(specs, "bumblebee"), "planar", backend=backend)
    a, b = cycle_mean(plain, kinematics), cycle_mean(lagged, kinematics)
    np.testing.assert_allclose(b.aero_force, a.aero_force, rtol=0,
                               atol=1e-13 * np.max(np.abs(a.aero_force)))
    np.testing.assert_allclose(b.aero_moment, a.aero_moment, rtol=0,
                               atol=1e-13 * np.max(np.abs(a.aero_moment)))


def test_the_cycle_means_lag_is_the_held_bodys_settled_one(specs, trims):
    """The cycle mean's periodic lag (solved on the phase grid and closed exactly) against
    flying the held body (moving down at 0.1 U) for 16 wingbeats, the lag settling from 0
    (its slow term relaxes in 1.5 wingbeats, so e^-10 is left), and averaging the last one:
    the lag's part of the mean force (with the lag, less without) agrees to 1 %."""
    from mjhover.analysis.trim import cycle_mean

    spec = wagner_spec(specs, "bumblebee")
    kinematics = trims["bumblebee"].kinematics
    u_ref = (2 * math.radians(spec.kinematics.stroke_amplitude_deg)
             * spec.kinematics.frequency_hz * 1e-3 * spec.wing.r2_over_R * spec.wing.length_mm)
    body = {"w": 0.1 * u_ref}
    parts = {}
    for variant in ("quasi_steady", "wagner"):
        sim = Simulator(spec.with_values({"aero.circulation": variant}), "planar",
                        backend=BACKENDS[-1])
        sim.set_kinematics(kinematics)
        sim.reset(body)
        n = sim.steps_per_wingbeat
        total = np.zeros(3)
        for step in range(16 * n):
            sim.step()
            sim.set_body_state(body)
            with REGISTRY.installed():
                mujoco.mj_forward(sim.model, sim.data)
            if step >= 15 * n:
                total += sum(w.force for w in sim.aero_wrenches().values())
        parts[variant] = (total / n, cycle_mean(sim, kinematics, body).aero_force)
    flown = parts["wagner"][0] - parts["quasi_steady"][0]
    means = parts["wagner"][1] - parts["quasi_steady"][1]
    assert abs(flown[2]) > 0.02 * abs(parts["quasi_steady"][0][2])   # a real lag part
    np.testing.assert_allclose(means[[0, 2]], flown[[0, 2]], rtol=0.01,
                               atol=0.01 * abs(flown[2]))


def test_registration_refuses_a_model_without_the_lags_actuators(specs):
    from mjhover.physics.handler import WingHandler

    plain = mujoco.MjModel.from_xml_string(model_xml(specs["dronefly"], "planar"))
    with pytest.raises(ParameterError, match=r"aero\.circulation"):
        WingHandler(plain, wagner_spec(specs, "dronefly"))
    if "c" in BACKENDS:
        import ctypes

        sim = Simulator(wagner_spec(specs, "dronefly"), "planar", backend="c")
        reg = native.build_registration(sim.handler)
        reg.lag_act[1][1] = -1   # three of the four
        address = ctypes.c_void_p(sim.model._address)
        assert native.library().mjh_register(address, ctypes.byref(reg), None) == native.REFUSED


@pytest.fixture(scope="module")
def reports(specs):
    """The stability analysis of the reference insects with the lag (planar, no checks)."""
    from mjhover.analysis.stability import Options, analyse

    out = {name: analyse(wagner_spec(specs, name), Options(checks=False, lateral=False))
           for name in ("dronefly", "hawkmoth", "bumblebee")}
    yield out
    for report in out.values():
        report.orbit.sim.close()


@pytest.mark.parametrize("name", ["dronefly", "hawkmoth", "bumblebee"])
def test_the_lag_adds_two_modes_that_decay_on_the_sections_clock(specs, reports, name):
    """Two more multipliers in the planar monodromy, real and positive, whose exponents per
    wingbeat are Jones' -b_i s_T, s_T = 4 Phi r_2 / c_bar the semichords the reference
    section travels per wingbeat on the stroke alone: within 1 % for a mode of the air alone
    (share above 0.999), within 10 % where it shares its eigenvector with the body (the
    hawkmoth's, docs/stateful-aero.md section 9); the symmetry multipliers stay 1 and the
    budget's parts still sum to the derivatives, the lag's part among them."""
    spec = specs[name]
    report = reports[name]
    s_t = (4 * math.radians(spec.kinematics.stroke_amplitude_deg) * spec.wing.r2_over_R
           * spec.wing.length_mm / spec.wing.mean_chord_mm)
    modes = sorted(report.floquet["aero_modes"], key=lambda m: -m["exponent"].real)
    assert report.floquet["states"] == ["u", "w", "q", "theta", "lag_slow", "lag_fast"]
    assert len(modes) == 2
    for mode, (_, b) in zip(modes, JONES, strict=True):
        assert abs(mode["exponent"].imag) < 1e-12 and mode["multiplier"].real > 0
        tolerance = 0.01 if mode["share"] > 0.999 else 0.1
        assert mode["exponent"].real == pytest.approx(-b * s_t, rel=tolerance)
    np.testing.assert_allclose(report.diagnostics["symmetry_multipliers"], 1.0, atol=1e-9)
    budget = report.averaged["budget"]
    assert any(abs(v) > 1e-3 for v in budget["lag"].values())
    for key, value in report.averaged["derivatives"].items():
        assert sum(part[key] for part in budget.values()) == pytest.approx(value, abs=1e-10)
    assert report.to_dict()["aero_model"] == {"inflow": "none", "circulation": "wagner",
                                              "states": ["lag_slow", "lag_fast"]}


def test_the_six_dof_orbit_keeps_the_antisymmetric_lag_at_zero(specs, reports):
    """In 6 DoF the lag's antisymmetric states join the lateral block: the symmetric orbit
    holds them at 0, they decay as the symmetric ones do, and the longitudinal exponents match
    the planar model's."""
    from mjhover.analysis.stability import Options, _lateral

    planar = reports["dronefly"]
    lateral = _lateral(wagner_spec(specs, "dronefly"), planar.orbit,
                       planar.floquet["exponents"], Options(checks=False), 1e-3 * 6.1)
    assert lateral["longitudinal_rel_diff_vs_planar"] < 1e-6
    rho = np.asarray(lateral["exponents"], dtype=complex)
    for z in rho[np.abs(rho.imag) > 1e-12]:   # every oscillation whole, its conjugate beside
        assert np.min(np.abs(rho - np.conj(z))) < 1e-12
    rates = sorted(m["exponent"].real for m in lateral["aero_modes"])
    planar_rates = sorted(m["exponent"].real for m in planar.floquet["aero_modes"])
    np.testing.assert_allclose(rates, planar_rates, rtol=0.05)
    np.testing.assert_allclose(lateral["symmetry_multipliers"], 1.0, atol=1e-8)


def test_the_environments_fly_the_lag(specs, dm_control_flown):
    """The Gymnasium and dm_control environments run with the lag: its states live in
    MuJoCo's and move, and stay out of the observation (an insect senses its body, not its
    wake's vorticity)."""
    import gymnasium as gym

    plain = gym.make("mjhover/DroneflyHover-v0")
    env = gym.make("mjhover/DroneflyHover-v0", spec_overrides={"aero.circulation": "wagner"})
    obs, _ = env.reset(seed=0)
    assert obs.shape == plain.reset(seed=0)[0].shape
    sim = env.unwrapped.sim
    for _ in range(3):
        obs, _, terminated, _, _ = env.step(env.action_space.sample())
        assert np.all(np.isfinite(obs)) and not terminated
    assert np.any(sim.data.act != 0)
    env.close()
    plain.close()
    dm_env, step = dm_control_flown(specs["dronefly"], "circulation", "wagner")
    assert np.isfinite(step.reward)
    assert dm_env.physics.model.na == 4 and np.any(dm_env.physics.data.act != 0)


def test_simulate_flies_and_records_the_lag(specs, tmp_path):
    """``mjhover simulate --circulation wagner --perturb lag_slow=...``: the lag's states are
    recorded (mm^2/ms), the perturbation lands on them in c_bar U, and the slow term relaxes
    towards the orbit's as it flies."""
    import csv

    from mjhover.cli import main

    spec = specs["bumblebee"]
    u_ref = (2 * math.radians(spec.kinematics.stroke_amplitude_deg)
             * spec.kinematics.frequency_hz * 1e-3 * spec.wing.r2_over_R * spec.wing.length_mm)
    path = tmp_path / "flight.csv"
    assert main(["simulate", "bumblebee", "--cycles", "3", "--circulation", "wagner",
                 "--perturb", "lag_slow=0.1", "--out", str(path)]) == 0
    rows = list(csv.DictReader(path.open()))
    plain = tmp_path / "plain.csv"
    assert main(["simulate", "bumblebee", "--cycles", "3", "--circulation", "wagner",
                 "--out", str(plain)]) == 0
    orbit = list(csv.DictReader(plain.open()))
    kick = float(rows[0]["lag_slow_mm2_ms"]) - float(orbit[0]["lag_slow_mm2_ms"])
    assert kick == pytest.approx(0.1 * spec.wing.mean_chord_mm * u_ref, rel=1e-9)   # CSV digits
    late = float(rows[-1]["lag_slow_mm2_ms"]) - float(orbit[-1]["lag_slow_mm2_ms"])
    assert 0 < late < kick
