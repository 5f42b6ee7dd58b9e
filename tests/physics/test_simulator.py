"""Simulator: wing drive, conservation, callback isolation, divergence reporting."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mjhover.analysis.flight import simulate
from mjhover.core.errors import DivergenceError, ParameterError
from mjhover.insect.model import attachment_stamp, model_xml
from mjhover.physics.callbacks import REGISTRY, compile_xml
from mjhover.physics.simulator import Simulator

REFINED_GRID = {"simulation.steps_per_wingbeat": 200, "simulation.flip_substeps": 8,
                "simulation.flip_window_wingbeats": 0.04}


@pytest.mark.parametrize("name, grid", [("dronefly", {}), ("hawkmoth", {}),
                                        ("hawkmoth", REFINED_GRID)])
def test_wings_track_the_kinematics_with_a_free_body(specs, trims, name, grid):
    """Within the drive's 1.5e-6 rad (mjhover.physics.drive), on a refined step grid too,
    whose drive bandwidth (1 / (10 dt)) jumps eightfold at each window's edge."""
    sim = Simulator(specs[name].with_values(grid), "free")
    sim.set_kinematics(trims[name].kinematics)
    sim.reset({"u": 0.05, "q": 1e-3})
    worst = 0.0
    for _ in range(50 * sim.steps_per_wingbeat):
        sim.step()
        worst = max(worst, np.max(np.abs(sim.wing_angles() - sim.wing_reference(sim.data.time))))
    assert worst < 1.5e-6
    state = sim.body_state()
    assert abs(state["x"]) + abs(state["z"]) > 1e-3   # the body did move meanwhile


def test_the_drive_does_not_feel_the_body(specs, trims):
    """Wing joint trajectories are identical whatever the body does: the drive is a kinematic
    constraint and adds no state of its own to the body's linearisation."""
    sim = Simulator(specs["hawkmoth"], "free")
    sim.set_kinematics(trims["hawkmoth"].kinematics)
    runs = []
    for body in ({}, {"u": 0.5, "w": -0.3, "q": 0.01, "theta": 0.2, "p": 0.02, "phi": 0.1}):
        sim.reset(body)
        rows = []
        for _ in range(sim.steps_per_wingbeat // 2):
            sim.step()
            wing_rates = sim.data.qvel[sim.handler.indices.wing_dofs]
            rows.append(np.concatenate([sim.wing_angles(), wing_rates]))
        runs.append(np.array(rows))
    assert np.max(np.abs(runs[0] - runs[1])) < 1e-12


@pytest.mark.parametrize("name", ["dronefly", "hawkmoth"])
def test_prescribed_wings_conserve_momentum_without_air_and_gravity(specs, trims, name):
    spec = specs[name].with_values({"simulation.gravity_m_s2": 0.0})
    sim = Simulator(spec, "free", aerodynamics=False)
    sim.set_kinematics(trims[name].kinematics)
    sim.reset()
    m, d = sim.model, sim.data
    body = sim.handler.indices.body_id

    def momentum():
        mujoco.mj_forward(m, d)
        mujoco.mj_subtreeVel(m, d)
        return d.subtree_linvel[body] * m.body_subtreemass[body], d.subtree_angmom[body].copy()

    p0, l0 = momentum()
    # momentum scale: what one wing alone carries over the stroke
    wing_scale = spec.wing.mass_mg * np.radians(spec.kinematics.stroke_amplitude_deg) / 2 * (
        2 * np.pi / sim.period) * 0.38 * spec.wing.length_mm
    worst_p = worst_l = 0.0
    for _ in range(2 * sim.steps_per_wingbeat):
        sim.step()
        p, ang = momentum()
        worst_p = max(worst_p, np.max(np.abs(p - p0)))
        worst_l = max(worst_l, np.max(np.abs(ang - l0)))
    assert worst_p < 2e-3 * wing_scale
    assert worst_l < 2e-3 * wing_scale * spec.wing.length_mm
    assert np.linalg.norm(p0) > 0.1 * wing_scale   # the wings do carry momentum


def _trajectory(sim, steps):
    out = []
    for _ in range(steps):
        sim.step()
        out.append(np.concatenate([sim.data.qpos, sim.data.qvel]))
    return np.array(out)


def test_two_insects_interleaved_match_each_alone_bitwise(specs, trims):
    sims = {}
    for name in ("dronefly", "hawkmoth"):
        sims[name] = Simulator(specs[name], "free")
        sims[name].set_kinematics(trims[name].kinematics)
    steps = 60
    alone = {}
    for name, sim in sims.items():
        sim.reset({"u": 0.02})
        alone[name] = _trajectory(sim, steps)
    for sim in sims.values():
        sim.reset({"u": 0.02})
    mixed = {name: [] for name in sims}
    for _ in range(steps):
        for name, sim in sims.items():
            mixed[name].append(_trajectory(sim, 1)[0])
    for name in sims:
        assert np.array_equal(np.array(mixed[name]), alone[name])


def test_registry_restores_and_falls_through():
    calls = []

    def user_passive(m, d):
        calls.append("passive")

    xml = "<mujoco><worldbody><body><joint/><geom size='1' mass='1'/></body></worldbody></mujoco>"
    other = mujoco.MjModel.from_xml_string(xml)
    mujoco.set_mjcb_passive(user_passive)
    try:
        with REGISTRY.installed():
            assert mujoco.get_mjcb_passive() is not user_passive
            mujoco.mj_step(other, mujoco.MjData(other))   # a model mjhover does not own
            compiled = compile_xml(xml)                     # compiling is safe inside
            assert compiled.nq == 1
            with REGISTRY.installed():                      # nestable
                pass
            assert REGISTRY.is_installed
        assert mujoco.get_mjcb_passive() is user_passive
        assert calls == ["passive"]
    finally:
        mujoco.set_mjcb_passive(None)


def test_a_handler_only_sees_its_own_model(specs, monkeypatch):
    """Python dispatch (numpy backend); the compiled dispatch is covered by the interleaving
    test and the backend equivalence tests."""
    a = Simulator(specs["dronefly"], backend="numpy")
    b = Simulator(specs["hawkmoth"], backend="numpy")
    seen = []
    original = type(a.handler).passive

    def spy(self, m, d):
        seen.append((self.model is m, m is a.model))
        return original(self, m, d)

    monkeypatch.setattr(type(a.handler), "passive", spy)
    a.reset()
    b.reset()
    a.step(2)
    assert seen and all(own for own, _ in seen)


@pytest.mark.parametrize("backend", ["numpy", "c"])
def test_a_model_stays_driven_while_it_exists(specs, trims, backend):
    """A caller may keep the MjModel and drop the Simulator: the model still gets its air
    loads and its drive (the same steps as with the Simulator alive); once the model is gone,
    so is its registration."""
    import gc

    from mjhover.physics import native

    if backend == "c" and native.library() is None:
        pytest.skip("compiled backend not built")
    kin = trims["hawkmoth"].kinematics
    kept = Simulator(specs["hawkmoth"], backend=backend)
    twin = Simulator(specs["hawkmoth"], backend=backend)
    for sim in (kept, twin):
        sim.set_kinematics(kin)
        sim.reset({"u": 0.01})
    model, data, key = kept.model, kept.data, id(kept.model)
    del kept
    gc.collect()
    with REGISTRY.installed():   # both bare mj_step: the outer grid, whatever the spec's
        for _ in range(20):
            mujoco.mj_step(model, data)
            mujoco.mj_step(twin.model, twin.data)
    assert np.array_equal(data.qpos, twin.data.qpos)
    assert np.array_equal(data.ctrl, twin.data.ctrl)
    del model, data
    gc.collect()
    assert key not in REGISTRY._handlers


def test_a_model_without_the_wing_joints_is_refused(specs):
    """A custom model missing a wing joint gets an error naming it, not a wrong drive."""
    from mjhover.insect.model import model_xml
    from mjhover.physics.handler import attach

    xml = model_xml(specs["hawkmoth"], "free")
    start = xml.index('<joint name="right_pitch"')
    xml = xml[:start] + xml[xml.index(">", start) + 1:]
    broken = compile_xml(xml.replace('joint="right_pitch"', 'joint="right_stroke"'))
    with pytest.raises(ValueError, match="joint right_pitch"):
        attach(broken, specs["hawkmoth"], backend="numpy")


def test_divergence_stops_with_time_and_state(specs, trims):
    sim = Simulator(specs["hawkmoth"])
    with pytest.raises(DivergenceError) as err:
        simulate(sim, 20, start="given", kinematics=trims["hawkmoth"].kinematics,
                 perturb={"q": 0.3}, max_attitude_deg=20)
    message = str(err.value)
    assert "diverged at t =" in message and "theta" in message
    assert err.value.time_ms > 0 and abs(err.value.state["theta"]) > np.radians(20)


def test_simulate_records_and_saves(specs, trims, tmp_path):
    sim = Simulator(specs["dronefly"], "free")
    result = simulate(sim, 1, start="given", kinematics=trims["dronefly"].kinematics,
                      perturb={"u": 0.01}, samples_per_wingbeat=20)
    cols = result.columns
    assert len(cols["t_ms"]) == 21
    assert cols["t_ms"][-1] == pytest.approx(sim.period)
    assert cols["u_m_s"][0] == pytest.approx(0.01 * 2 * np.radians(
        specs["dronefly"].kinematics.stroke_amplitude_deg) * 0.164 * 0.534 * 11.2)
    for suffix in (".npz", ".csv"):
        path = result.save(tmp_path / f"run{suffix}")
        assert path.exists() and not list(tmp_path.glob(".*.tmp*"))
    loaded = np.load(tmp_path / "run.npz")
    assert np.array_equal(loaded["aero_fz_world_mN"], cols["aero_fz_world_mN"])


@pytest.mark.parametrize("name", ["dronefly", "hawkmoth"])
def test_simulate_from_the_limit_cycle_returns_to_it(specs, name):
    """Flown from the orbit, the body comes back to the same state, at the same place, every
    wingbeat: a periodic orbit with zero mean drift."""
    from mjhover.analysis.orbit import hover_cycle

    sim = Simulator(specs[name])
    result = simulate(sim, 3, samples_per_wingbeat=1)
    hover = hover_cycle(specs[name], "planar")
    c = result.columns
    U = 2 * np.radians(specs[name].kinematics.stroke_amplitude_deg) * (
        specs[name].kinematics.frequency_hz * 1e-3) * specs[name].wing.r2_over_R * (
        specs[name].wing.length_mm)
    for k in range(1, 4):
        assert abs(c["u_m_s"][k] - hover.state["u"]) < 1e-8 * U
        assert abs(c["w_m_s"][k] - hover.state["w"]) < 1e-8 * U
        assert abs(c["theta_rad"][k] - hover.state["theta"]) < 1e-8
        assert abs(c["x_mm"][k]) < 1e-6 and abs(c["z_mm"][k]) < 1e-6
    assert np.ptp(c["theta_rad"]) < 1e-8   # sampled once per wingbeat: always the same


def test_settled_wings_respect_a_pending_switch(specs, trims):
    """The settled-wing cache must not hand out a motion from another blend state."""
    sim = Simulator(specs["hawkmoth"])
    kin = trims["hawkmoth"].kinematics
    sim.set_kinematics(kin)
    sim.schedule_kinematics(kin.with_changes(stroke_amplitude=0.7 * kin.stroke_amplitude),
                            t_switch=0.5 * sim.period)
    for t in (0.0, 0.8 * sim.period, 3.0 * sim.period):
        sim.reset({}, time=t)
        assert np.max(np.abs(sim.wing_angles() - sim.wing_reference(t))) < 1e-5


def test_cycle_mean_leaves_the_simulator_alone(specs, trims):
    from mjhover.analysis.trim import cycle_mean

    sim = Simulator(specs["dronefly"])
    sim.set_kinematics(trims["dronefly"].kinematics)
    sim.reset({"u": 0.1}, time=1.0)
    before = (sim.data.qpos.copy(), sim.data.qvel.copy(), sim.data.userdata.copy(), sim.data.time)
    cycle_mean(sim, trims["dronefly"].kinematics.with_changes(alpha_down=0.5), {"q": 0.01})
    after = (sim.data.qpos, sim.data.qvel, sim.data.userdata, sim.data.time)
    for a, b in zip(before, after, strict=True):
        assert np.array_equal(a, b)


def test_hover_cycle_follows_the_spec_values(specs):
    from mjhover.analysis.orbit import hover_cycle

    base = hover_cycle(specs["dronefly"], "planar")
    heavier = hover_cycle(specs["dronefly"].with_values({"body.mass_mg": 146.0}), "planar")
    assert heavier.kinematics.alpha_down > base.kinematics.alpha_down


# -- arguments: a ParameterError naming the parameter, never a TypeError or a silent no-op --
@pytest.mark.parametrize("n", [-1, 1.5, float("nan"), True, "2"])
def test_step_counts_are_whole_numbers(specs, n):
    sim = Simulator(specs["dronefly"])
    with pytest.raises(ParameterError, match=r"^n: "):
        sim.step(n)


@pytest.mark.parametrize("time", [float("nan"), float("inf"), True])
def test_reset_time_is_finite(specs, time):
    sim = Simulator(specs["dronefly"])
    with pytest.raises(ParameterError, match=r"^time: "):
        sim.reset(time=time)


def test_reset_refuses_a_state_it_does_not_know(specs):
    sim = Simulator(specs["dronefly"])
    with pytest.raises(ParameterError, match="unknown state 'bogus'"):
        sim.reset({"bogus": 1.0})


@pytest.mark.parametrize("spec", ["dronefly", None, 5])
def test_a_simulator_needs_a_spec_object(spec):
    with pytest.raises(ParameterError, match=r"^spec: must be an InsectSpec"):
        Simulator(spec)


def test_an_unknown_integrator_is_a_parameter_error(specs):
    with pytest.raises(ParameterError, match=r"^integrator: 'bogus' is not one of"):
        Simulator(specs["dronefly"], integrator="bogus")


@pytest.mark.parametrize("keyword, value, needle", [
    ("wingbeats", True, "wingbeats: must be a number"),
    ("wingbeats", "1", "wingbeats: must be a number"),
    ("max_attitude_deg", True, "max_attitude_deg: must be a number"),
    pytest.param("samples_per_wingbeat", 10 ** 400, "", id="samples_per_wingbeat-10**400"),
    ("perturb", {"u": "a"}, "perturb: u must be a finite number"),
    ("perturb", {"u": True}, "perturb: u must be a finite number"),
    ("initial", {"u": float("nan")}, "initial: u must be a finite number"),
    ("initial", {"bogus": 0.0}, "initial: unknown state 'bogus'"),
])
def test_simulate_refuses_what_is_not_a_finite_number(specs, trims, keyword, value, needle):
    sim = Simulator(specs["dronefly"])
    kwargs = {"wingbeats": 1, "start": "trim", keyword: value}
    if keyword == "initial":
        kwargs.update(start="given", kinematics=trims["dronefly"].kinematics)
    if keyword == "samples_per_wingbeat":   # no upper bound: the step's count caps it
        simulate(sim, **kwargs)
        return
    with pytest.raises(ParameterError, match=needle):
        simulate(sim, **kwargs)


def test_a_compiled_model_is_kept_and_each_caller_gets_its_own_copy(specs):
    """compile_xml hands out copies of one compile: every array equal to a fresh compile's,
    and attaching one (a simulator) stamps that copy only."""
    xml = model_xml(specs["dronefly"], "planar")
    fresh = REGISTRY.compile(xml)
    sim = Simulator(specs["dronefly"], "planar")
    other = compile_xml(xml)
    assert other is not sim.model
    assert attachment_stamp(sim.model) != 0 and attachment_stamp(other) == 0
    for name in dir(fresh):
        value = getattr(fresh, name)
        if isinstance(value, np.ndarray) and name != "numeric_data":
            assert value.tobytes() == getattr(other, name).tobytes(), name
    assert fresh.numeric_data.tobytes() == other.numeric_data.tobytes()
    sim.close()


def test_scratch_data_is_lent_as_a_fresh_one(specs):
    """Simulator.scratch lends a used MjData again only after mj_resetData, which leaves
    every array and count as a fresh MjData(model) has them."""
    sim = Simulator(specs["dronefly"])
    with sim.scratch() as used:
        sim.reset({"u": 0.1, "q": 0.01}, data=used)
        sim.step(20, data=used)
        mujoco.mj_inverse(sim.model, used)
    with sim.scratch() as again:
        assert again is used
        fresh = mujoco.MjData(sim.model)
        for name in dir(fresh):
            value = getattr(fresh, name) if not name.startswith("_") else None
            if isinstance(value, np.ndarray):
                assert value.tobytes() == getattr(again, name).tobytes(), name
            elif isinstance(value, int | float):
                assert value == getattr(again, name), name
        with sim.scratch() as other:   # lent twice at once: two data
            assert other is not again
    sim.close()


def test_the_phase_table_is_the_kinematics_at_each_phase(specs):
    """phase_joint_states is joint_state at t = k T / n, kept read-only and per kinematics."""
    from mjhover.insect.kinematics import SIDES, joint_state

    sim = Simulator(specs["dronefly"])
    n = 16
    table = sim.phase_joint_states(n)
    assert len(table) == n and sim.phase_joint_states(n) is table
    for k, row in enumerate(table):
        for side in SIDES:
            expected = joint_state(sim.data.userdata, side, k * sim.period / n, sim.period)
            for got, want in zip(row[side], expected, strict=True):
                assert got.tobytes() == want.tobytes() and not got.flags.writeable
    other = mujoco.MjData(sim.model)
    sim.set_kinematics(sim.kinematics()["left"].with_changes(alpha_down=0.5), data=other)
    assert sim.phase_joint_states(n, other) is not table
    sim.close()
