"""The momentum inflow state (aero.inflow = "momentum", docs/stateful-aero.md) against
momentum theory, its documented time constant, and the compiled backend against numpy.

The expected values are computed here from the spec's own numbers (the disc A = Phi R^2, the
weight, rho), independently of mjhover.insect.inflow.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from mjhover.core.errors import SpecError
from mjhover.insect.model import INFLOW_ACTUATOR, model_xml
from mjhover.physics import native
from mjhover.physics.callbacks import REGISTRY
from mjhover.physics.simulator import Simulator

BACKENDS = ["numpy"] + (["c"] if native.library() is not None else [])


def momentum_spec(specs, name: str, **values):
    return specs[name].with_values({"aero.inflow": "momentum", **values})


def disc(spec) -> tuple[float, float, float]:
    """(A mm^2, rho mg/mm^3, v_0 mm/ms) of the docs' disc, from the spec's values."""
    area = math.radians(spec.kinematics.stroke_amplitude_deg) * spec.wing.length_mm ** 2
    rho = spec.aero.air_density_kg_m3 * 1e-3
    weight = spec.body.mass_mg * spec.simulation.gravity_m_s2 * 1e-3   # mN
    return area, rho, math.sqrt(weight / (2 * rho * area))


def test_default_models_have_no_inflow_state(specs):
    for spec in specs.values():
        m = mujoco.MjModel.from_xml_string(model_xml(spec, "planar"))
        assert m.na == 0 and m.nu == 6
        assert INFLOW_ACTUATOR not in model_xml(spec, "planar")


def held_wingbeats(sim, wingbeats: int):
    """Fly ``wingbeats`` wingbeats with the body held at the reference attitude, at rest
    (set back after every step); yield after each step, with positions and velocities
    computed."""
    for _ in range(wingbeats * sim.steps_per_wingbeat):
        sim.step()
        sim.set_body_state({}, sim.data)
        with REGISTRY.installed():
            mujoco.mj_forward(sim.model, sim.data)
        yield


def thrust_along_normal(sim, beta: float) -> float:
    """The wings' forces along the stroke-plane normal (mN), from the reported wrenches."""
    d = sim.data
    normal = d.xmat[sim.handler.indices.body_id].reshape(3, 3) @ np.array(
        [math.sin(beta), 0.0, math.cos(beta)])
    return float(sum(w.force @ normal for w in sim.handler.wing_wrenches(sim.model, d).values()))


@pytest.mark.parametrize("backend", BACKENDS)
def test_the_inflow_follows_pitt_peters_momentum_theory(specs, backend):
    """At every step of a flapping wingbeat (body held, so the disc does not climb) the
    inflow's rate is (T - 2 rho A v |v|) / m_a, T the wings' forces along the disc normal and
    m_a = 8/3 rho R_d^3 (R_d = sqrt(A / pi))."""
    beta = math.radians(10.0)
    spec = momentum_spec(specs, "dronefly", **{"aero.added_mass": "none",
                                              "kinematics.stroke_plane_angle_deg": 10.0})
    area, rho, _ = disc(spec)
    apparent_mass = 8 / 3 * rho * math.sqrt(area / math.pi) ** 3
    sim = Simulator(spec, "planar", backend=backend)
    sim.reset()
    d, adr = sim.data, sim.handler.inflow_adr
    rates = []
    for _ in held_wingbeats(sim, 1):
        v = float(d.act[adr])
        expected = (thrust_along_normal(sim, beta) - 2 * rho * area * v * abs(v)) / apparent_mass
        assert d.act_dot[adr] == pytest.approx(expected, rel=1e-9, abs=1e-12)
        rates.append(expected)
    assert min(rates) < 0 < max(rates)   # the thrust pulses: the inflow rises and falls
    sim.close()


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_hovering_disc_settles_on_momentum_theory(specs, backend):
    """Held at the fixed-body trim (mean thrust = weight), the inflow settles on a periodic
    ripple; over a wingbeat the momentum it gives the air balances the thrust,
    mean T = 2 rho A mean v^2, and its rms is momentum theory's sqrt(W / (2 rho A))."""
    from mjhover.analysis.trim import body_fixed_trim

    spec = momentum_spec(specs, "bumblebee", **{"aero.added_mass": "none"})
    area, rho, v0 = disc(spec)
    sim = Simulator(spec, "planar", backend=backend)
    sim.set_kinematics(body_fixed_trim(sim).kinematics)
    sim.reset()
    d, adr, n = sim.data, sim.handler.inflow_adr, sim.steps_per_wingbeat
    inflow, thrust = [], []
    for k, _ in enumerate(held_wingbeats(sim, 8)):   # tau / T = 0.25: the start is forgotten
        if k >= 7 * n - 1:
            inflow.append(float(d.act[adr]))
            thrust.append(thrust_along_normal(
                sim, math.radians(spec.kinematics.stroke_plane_angle_deg)))
    weights = np.ones(n + 1)
    weights[[0, -1]] = 0.5
    mean_square = float(np.dot(weights, np.square(inflow))) / n
    mean_thrust = float(np.dot(weights, thrust)) / n
    assert 2 * rho * area * mean_square == pytest.approx(mean_thrust, rel=2e-3)
    assert math.sqrt(mean_square) == pytest.approx(v0, rel=0.02)
    assert np.ptp(inflow) > 0.01 * v0          # it does ripple with the thrust
    sim.close()


@pytest.mark.parametrize("backend", BACKENDS)
def test_the_inflow_decays_with_the_documented_time_constant(specs, backend):
    """Wings that make no thrust (every force coefficient scaled to 0): the hover inflow
    decays as Pitt-Peters' m_a dv/dt = -2 rho A v^2 gives, v = v_0 / (1 + t / (2 tau)), with
    the docs' tau = m_a / (4 rho A v_0)."""
    spec = momentum_spec(specs, "hawkmoth", **{
        "aero.added_mass": "none", "aero.lift_scale": 0.0, "aero.drag_scale": 0.0,
        "aero.rotational_scale": 0.0})
    area, rho, v0 = disc(spec)
    tau = (8 / 3 * rho * math.sqrt(area / math.pi) ** 3) / (4 * rho * area * v0)
    assert tau / sim_period(spec) == pytest.approx(0.22, abs=0.01)   # docs/stateful-aero.md
    sim = Simulator(spec, "planar", backend=backend)
    for model in (sim.model, sim.fine_model):   # the disc stays put (no climb): no weight,
        model.opt.gravity[:] = 0.0               # and a body too heavy for the wings'
        model.body_mass[sim.handler.indices.body_id] *= 1e12       # reactions to move
        model.body_inertia[sim.handler.indices.body_id] *= 1e12
    sim.reset()
    d, adr = sim.data, sim.handler.inflow_adr
    assert d.act[adr] == v0
    for _ in range(sim.steps_per_wingbeat):
        sim.step()
        assert thrust_along_normal(sim, 0.0) == 0.0
        assert d.act[adr] == pytest.approx(v0 / (1 + d.time / (2 * tau)), rel=1e-9)
    sim.close()


def sim_period(spec) -> float:
    return 1e3 / spec.kinematics.frequency_hz


@pytest.mark.skipif(native.library() is None, reason="compiled backend not built")
@pytest.mark.parametrize("name", ["dronefly", "hawkmoth"])
def test_compiled_and_numpy_agree_with_an_inflow_perturbation(specs, name):
    """Off hover (body moving, inflow away from v_0) both backends give the same loads and
    target, and fly the same wingbeat."""
    spec = momentum_spec(specs, name)
    sims = {b: Simulator(spec, "free", backend=b) for b in ("c", "numpy")}
    for sim in sims.values():
        sim.reset({"u": 0.1, "w": -0.2, "v": 0.05, "q": 0.002, "p": -0.001},
                  time=0.3 * sim.period)   # in the downstroke: a positive thrust
        sim.data.act[sim.handler.inflow_adr] += 0.3
        with REGISTRY.installed():
            mujoco.mj_forward(sim.model, sim.data)
    c, n = sims["c"], sims["numpy"]
    assert c.data.ctrl[c.handler.inflow_act] > 0
    np.testing.assert_allclose(c.data.ctrl, n.data.ctrl, rtol=1e-12, atol=1e-12)
    scale = np.max(np.abs(n.data.qfrc_passive))
    np.testing.assert_allclose(c.data.qfrc_passive, n.data.qfrc_passive, rtol=0,
                               atol=1e-12 * scale)
    for sim in sims.values():
        sim.step(sim.steps_per_wingbeat)
    np.testing.assert_allclose(c.data.act, n.data.act, rtol=1e-10)
    np.testing.assert_allclose(c.data.qvel, n.data.qvel, rtol=1e-9, atol=1e-12)
    for sim in sims.values():
        sim.close()


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_climbing_disc_takes_more_air_through_it(specs, backend):
    """Momentum theory's mass flow: a disc climbing at V_c along its normal passes
    rho A (V_c + v) of air, so at the same thrust the inflow's rate falls by
    2 rho A V_c v / m_a. The disc's climb is that of its area centroid: a body rising at V
    (w = -V, Sun's w is down) climbs at V cos(beta); a pitch rate q about the centre of mass
    moves the centroid, which lies at (2/3) R sin(Phi/2)/(Phi/2) sin(phi_bar) ahead of the
    hinges (stroke-plane axes), with the velocity q x r."""
    spec = momentum_spec(specs, "bumblebee", **{"aero.added_mass": "none"})
    area, rho, _ = disc(spec)
    apparent_mass = 8 / 3 * rho * math.sqrt(area / math.pi) ** 3
    beta = math.radians(spec.kinematics.stroke_plane_angle_deg)
    normal = np.array([math.sin(beta), 0.0, math.cos(beta)])
    sim = Simulator(spec, "planar", backend=backend)
    kin = sim.kinematics()["left"]
    half = 0.5 * kin.stroke_amplitude
    reach = 2 / 3 * spec.wing.length_mm * math.sin(half) / half
    hinge = np.array(sim.insect.wing_roots_mm["left"]) * np.array([1.0, 0.0, 1.0])
    along = np.array([math.cos(beta), 0.0, -math.sin(beta)])   # stroke-plane x in the body
    centroid = hinge + reach * math.sin(kin.mean_stroke) * along
    d, adr = sim.data, sim.handler.inflow_adr
    for velocity, climb in (({"w": -0.5}, 0.5 * normal[2]),
                            # q nose-up is about -y: q x r = (-q r_z, 0, q r_x)
                            ({"q": 0.01}, 0.01 * (centroid[0] * normal[2]
                                                  - centroid[2] * normal[0]))):
        sim.reset(velocity, time=0.3 * sim.period)
        v = float(d.act[adr])
        thrust = thrust_along_normal(sim, beta)
        flux = 2 * rho * area * abs(climb + v) * v
        assert d.act_dot[adr] == pytest.approx((thrust - flux) / apparent_mass, rel=1e-9)
        assert abs(climb) > 1e-3
    sim.close()


@pytest.mark.skipif(native.library() is None, reason="compiled backend not built")
def test_the_backends_cycle_means_agree_with_a_perturbed_inflow(specs):
    """The held-body cycle means, compiled and numpy, with the inflow held off its hover
    value, and the inflow's change lowers the mean vertical force."""
    from mjhover.analysis.trim import cycle_mean

    spec = momentum_spec(specs, "hawkmoth")
    sims = {b: Simulator(spec, "planar", backend=b) for b in ("c", "numpy")}
    kin = {b: sim.kinematics()["left"] for b, sim in sims.items()}
    means = {b: cycle_mean(sim, kin[b], {"u": 0.05}, inflow=0.1) for b, sim in sims.items()}
    np.testing.assert_allclose(means["c"].aero_force, means["numpy"].aero_force, rtol=1e-10)
    np.testing.assert_allclose(means["c"].aero_moment, means["numpy"].aero_moment, rtol=1e-10,
                               atol=1e-12)
    hover = cycle_mean(sims["c"], kin["c"], {"u": 0.05})
    assert means["c"].aero_force[2] < hover.aero_force[2]
    for sim in sims.values():
        sim.close()


@pytest.mark.skipif(native.library() is None, reason="compiled backend not built")
def test_registration_refuses_a_bad_inflow_state(specs):
    """mjh_register refuses an inflow actuator that is a wing motor, out of range, or no
    filter, and a disc of no area or no hover inflow."""
    import ctypes

    sim = Simulator(momentum_spec(specs, "dronefly"), "planar", backend="c")
    lib = native.library()
    address = ctypes.c_void_p(sim.model._address)
    for field, value in (("inflow_act", 0), ("inflow_act", sim.model.nu),
                         ("disc_area", 0.0), ("hover_inflow", -1.0)):
        reg = native.build_registration(sim.handler)
        setattr(reg, field, value)
        assert lib.mjh_register(address, ctypes.byref(reg), None) == native.REFUSED, field
    plain = Simulator(specs["dronefly"], "planar", backend="c")   # motors only: no filter
    reg = native.build_registration(plain.handler)
    reg.inflow_act, reg.disc_area, reg.hover_inflow = 5, 1.0, 1.0
    address = ctypes.c_void_p(plain.model._address)
    assert lib.mjh_register(address, ctypes.byref(reg), None) == native.REFUSED
    sim.close()
    plain.close()


def test_the_inflow_perturbation_acts_on_the_wings(specs):
    """More downwash than at hover lowers the thrust: the wings see less angle of attack."""
    spec = momentum_spec(specs, "dronefly")
    sim = Simulator(spec, "planar", backend=BACKENDS[-1])
    sim.reset(time=0.25 * sim.period)   # mid-downstroke
    d, adr = sim.data, sim.handler.inflow_adr
    thrust = []
    for extra in (0.0, 0.2):
        d.act[adr] = sim.handler.inflow.hover_inflow + extra
        with REGISTRY.installed():
            mujoco.mj_forward(sim.model, d)
        thrust.append(sum(w.force[2] for w in sim.handler.wing_wrenches(sim.model, d).values()))
    assert thrust[1] < 0.98 * thrust[0]
    sim.close()


def test_inflow_needs_weight(specs):
    with pytest.raises(SpecError, match=r"aero\.inflow"):
        Simulator(momentum_spec(specs, "dronefly", **{"simulation.gravity_m_s2": 0.0}))


@pytest.fixture(scope="module")
def reports(specs):
    """The stability analysis of each reference insect, quasi-steady and with the inflow."""
    from mjhover.analysis.stability import Options, analyse

    options = Options(checks=False, lateral=False)
    out = {}
    for name in ("dronefly", "hawkmoth", "bumblebee"):
        out[name] = {variant: analyse(spec, options) for variant, spec in (
            ("qs", specs[name]), ("momentum", momentum_spec(specs, name)))}
    yield out
    for pair in out.values():
        for report in pair.values():
            report.orbit.sim.close()


def momentum_factor(spec, zw_plus: float) -> float:
    """K = k / (4 rho A v_0), k = -dT/dw the quasi-steady heave damping (from Sun's Zw+,
    forces in 0.5 rho U^2 S_t with S_t both wings' area, velocities in U)."""
    area, _, v0 = disc(spec)
    u_ref = (2 * math.radians(spec.kinematics.stroke_amplitude_deg)
             * spec.kinematics.frequency_hz * 1e-3 * spec.wing.r2_over_R * spec.wing.length_mm)
    wings = 2 * spec.wing.length_mm * spec.wing.mean_chord_mm
    return abs(zw_plus) * u_ref * wings / (8 * area * v0)


@pytest.mark.parametrize("name", ["dronefly", "hawkmoth", "bumblebee"])
def test_the_quasi_static_inflow_takes_momentum_theorys_share_of_the_heave_damping(
        specs, reports, name):
    """Momentum theory at hover: the blades' dT = -k (dw + dv) and the disc's
    dT = 2 rho A v_0 (dw + 2 dv) leave the wings dw / (2 + 2K) of a heave velocity, so Zw
    falls by 1 / (2 + 2K) (docs/stateful-aero.md#2-predictions); the budget closes."""
    qs, momentum = reports[name]["qs"], reports[name]["momentum"]
    zw = qs.averaged["derivatives"]["Zw"]
    factor = 1 / (2 + 2 * momentum_factor(specs[name], zw))
    # exact (but for rounding) where the stroke plane is level at the reference attitude;
    # the bumblebee's is tilted by 6 deg, so its heave is not quite along the disc normal
    level = specs[name].kinematics.stroke_plane_angle_deg == 0
    assert momentum.averaged["derivatives"]["Zw"] / zw == pytest.approx(
        factor, rel=1e-9 if level else 0.02)
    budget = momentum.averaged["budget"]
    for key, value in momentum.averaged["derivatives"].items():
        assert sum(part[key] for part in budget.values()) == pytest.approx(value, abs=1e-10)


@pytest.mark.parametrize("name", ["dronefly", "hawkmoth", "bumblebee"])
def test_the_inflow_adds_one_mode_that_relaxes_as_momentum_theory_says(specs, reports, name):
    """One more Floquet multiplier, real and positive: the inflow relaxes with tau / (1 + K)
    (its rate 1 / tau, stiffened by the blades' thrust response), so its exponent per
    wingbeat is -(T / tau)(1 + K); the symmetry multipliers stay 1 and the body's modes keep
    their kinds."""
    spec = specs[name]
    area, rho, v0 = disc(spec)
    tau = (8 / 3 * rho * math.sqrt(area / math.pi) ** 3) / (4 * rho * area * v0)
    qs, momentum = reports[name]["qs"], reports[name]["momentum"]
    k = momentum_factor(spec, qs.averaged["derivatives"]["Zw"])
    (mode,) = momentum.floquet["aero_modes"]
    assert abs(mode["exponent"].imag) < 1e-12 and 0 < mode["multiplier"].real < 1
    assert mode["share"] > 0.9   # a mode of the air: the body hardly moves in it
    expected = -(sim_period(spec) / tau) * (1 + k)
    assert mode["exponent"].real == pytest.approx(expected, rel=0.05)
    assert momentum.floquet["states"] == ["u", "w", "q", "theta", "inflow"]
    np.testing.assert_allclose(momentum.diagnostics["symmetry_multipliers"], 1.0, atol=1e-9)
    assert [m["label"] for m in momentum.floquet["modes"]] == [
        m["label"] for m in qs.floquet["modes"]]
    assert len(momentum.averaged_along_orbit["aero_eigenvalues"]) == 1
    assert momentum.to_dict()["aero_model"] == {"inflow": "momentum",
                                                "circulation": "quasi_steady",
                                                "states": ["inflow"]}
    assert qs.to_dict()["aero_model"] == {"inflow": "none", "circulation": "quasi_steady",
                                          "states": []}


def test_the_orbit_carries_the_inflow(reports):
    """The hover orbit with the inflow: periodic in the inflow too, and its mean inflow near
    the hover value (mean thrust = weight on the orbit)."""
    report = reports["hawkmoth"]["momentum"]
    orbit = report.orbit
    assert orbit.success and orbit.residual < 1e-10
    names = orbit.period_run.names
    inflow = orbit.period_run.samples[:, names.index("inflow")]
    hover = orbit.sim.handler.inflow.hover_inflow
    assert abs(inflow[-1] - inflow[0]) < 1e-9 * hover
    assert np.mean(inflow) == pytest.approx(hover, rel=0.03)


def test_the_environments_fly_the_inflow_variant(specs, dm_control_flown):
    """The Gymnasium and dm_control environments run with the inflow: its state lives in
    MuJoCo's and moves, and stays out of the observation (the body's state and the phase,
    as without it)."""
    import gymnasium as gym

    plain = gym.make("mjhover/DroneflyHoverPlanar-v0")
    env = gym.make("mjhover/DroneflyHoverPlanar-v0", spec_overrides={"aero.inflow": "momentum"})
    obs, _ = env.reset(seed=0)
    assert obs.shape == plain.reset(seed=0)[0].shape
    sim = env.unwrapped.sim
    start = float(sim.data.act[sim.handler.inflow_adr])
    for _ in range(3):
        obs, _, terminated, _, _ = env.step(env.action_space.sample())
        assert np.all(np.isfinite(obs)) and not terminated
    assert float(sim.data.act[sim.handler.inflow_adr]) != start
    from mjhover.rl.control import PeriodicLQR

    policy = PeriodicLQR(env)   # its period map holds the inflow, at hover where left out
    assert policy.A.shape == (7, 7)   # u, w, q, theta, inflow, x, z
    assert np.max(np.abs(policy.closed_loop_multipliers)) < 1
    assert np.all(np.isfinite(policy(env)))
    env.close()
    plain.close()
    dm_env, step = dm_control_flown(specs["dronefly"], "inflow", "momentum")
    assert np.isfinite(step.reward)
    assert dm_env.physics.model.na == 1 and dm_env.physics.data.act[0] > 0
