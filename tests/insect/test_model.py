"""MJCF generation: committed assets reproduce, load in plain MuJoCo, carry the spec's masses."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mjhover.core.errors import ParameterError, SpecError
from mjhover.insect.model import (
    BODIES,
    asset_path,
    build_mjcf,
    check_body,
    mjcf_text,
    model_xml,
)
from mjhover.insect.planform import beta_shape, wing_inertia, wing_planform
from mjhover.spec import BUILTIN_INSECTS, load_spec

CASES = [(n, j) for n in BUILTIN_INSECTS for j in ("free", "planar")]


@pytest.mark.parametrize(("name", "joints"), CASES)
def test_committed_xml_matches_regeneration(name, joints):
    path = asset_path(name, joints)
    assert path.read_text() == model_xml(load_spec(name), joints), (
        f"{path.name} is stale: run `mjhover build-assets`")


@pytest.mark.parametrize(("name", "joints"), CASES)
def test_the_mesh_text_is_dm_controls_character_for_character(name, joints):
    spec = load_spec(name)
    assert mjcf_text(build_mjcf(spec, joints, "RK4")) == build_mjcf(
        spec, joints, "RK4").to_xml_string(precision=12)


@pytest.mark.parametrize(("name", "joints"), CASES)
def test_xml_loads_in_plain_mujoco_with_the_spec_masses(name, joints):
    spec = load_spec(name)
    m = mujoco.MjModel.from_xml_path(str(asset_path(name, joints)))
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "body")
    assert m.body_subtreemass[body] == pytest.approx(spec.body.mass_mg, rel=1e-12)
    assert m.body_mass[body] == pytest.approx(spec.body.mass_mg - 2 * spec.wing.mass_mg)
    # solid ellipsoid: Iy = m (a^2 + b^2) / 5 about the lateral axis
    a, b = spec.body.length_mm / 2, spec.body.diameter_mm / 2
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    rot = d.ximat[body].reshape(3, 3)
    inertia_world = rot @ np.diag(m.body_inertia[body]) @ rot.T
    assert inertia_world[1, 1] == pytest.approx(m.body_mass[body] * (a * a + b * b) / 5)
    assert m.nu == 6 and m.nuserdata == 25
    assert m.nv == (12 if joints == "free" else 9)
    for side in ("left", "right"):
        for j in ("stroke", "deviation", "pitch"):
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{side}_{j}")
            aid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"{side}_{j}")
            assert jid >= 0 and aid >= 0 and m.actuator_trnid[aid, 0] == jid
            assert m.jnt_type[jid] == mujoco.mjtJoint.mjJNT_HINGE


@pytest.mark.parametrize("name", BUILTIN_INSECTS)
def test_planform_reproduces_area_and_moments(name):
    spec = load_spec(name)
    strips = wing_planform(spec)
    R, c = spec.wing.length_mm, spec.wing.mean_chord_mm
    assert strips.area_mm2 == pytest.approx(R * c, rel=1e-12)
    # moments of area of the strips against the beta distribution (midpoint-rule accuracy)
    area = strips.chord_mm * strips.width_mm
    r1 = np.sum(area * strips.radius_mm) / (strips.area_mm2 * R)
    r2 = np.sqrt(np.sum(area * strips.radius_mm**2) / (strips.area_mm2 * R * R))
    assert r1 == pytest.approx(spec.r1_over_R, rel=1e-3)
    assert r2 == pytest.approx(spec.wing.r2_over_R, rel=2e-3)
    p, q = beta_shape(spec.r1_over_R, spec.wing.r2_over_R)
    assert p > 0 and q > 0


@pytest.mark.parametrize("name", BUILTIN_INSECTS)
def test_wing_mass_distribution(name):
    """Mass, spanwise centre 0.38 R, chordwise centre a quarter chord behind the pitch axis."""
    spec = load_spec(name)
    strips = wing_planform(spec)
    for sign in (1, -1):
        w = wing_inertia(spec, strips, sign)
        assert w.mass_mg == pytest.approx(spec.wing.mass_mg, rel=1e-12)
        assert w.centre_mm[1] == pytest.approx(sign * 0.38 * spec.wing.length_mm, rel=1e-12)
        # uniform chordwise: centre 0.25 c behind the pitch axis at every strip
        assert w.centre_mm[0] < 0
        eig = np.linalg.eigvalsh(w.inertia_mg_mm2)
        assert np.all(eig > 0) and eig[0] + eig[1] >= eig[2]
    # the two wings are mirror images
    left, right = wing_inertia(spec, strips, 1), wing_inertia(spec, strips, -1)
    mirror = np.diag([1.0, -1.0, 1.0])
    assert np.allclose(mirror @ left.inertia_mg_mm2 @ mirror, right.inertia_mg_mm2, rtol=1e-13)


def test_the_model_does_not_depend_on_the_aerodynamics(specs):
    """model_xml keeps its texts by everything but spec.aero: the MJCF must not change with
    it (the aerodynamics live in the handler)."""
    from mjhover.insect.model import build_mjcf

    spec = specs["hawkmoth"]
    other = spec.with_values({"aero.lift_scale": 0.0, "aero.rotational_force": False,
                              "aero.added_mass": "none", "aero.coefficients": "dickinson1999",
                              "aero.centre_of_pressure_chord": 0.5})
    for joints in ("free", "planar"):
        assert (build_mjcf(spec, joints).to_xml_string(precision=12)
                == build_mjcf(other, joints).to_xml_string(precision=12))


def test_one_check_of_the_body_names_the_parameter_and_the_choices():
    assert [check_body(b) for b in BODIES] == ["planar", "free"]
    for bad in ("Free", "", None, 6):
        with pytest.raises(ParameterError, match=r"^body: .* is not one of planar, free$") as err:
            check_body(bad)
        assert not isinstance(err.value, SpecError)   # an argument, not a spec field
    with pytest.raises(ParameterError, match=r"^body: 'x'"):
        model_xml(load_spec("dronefly"), "x")


def test_a_renamed_builtin_is_the_same_model(specs, trims):
    """Issue 20, defect 9: a spec's insect.name finds no file; renamed, a built-in builds
    from its spec, flies and trims exactly as the original (its Gymnasium env included)."""
    from mjhover.analysis.trim import body_fixed_trim
    from mjhover.physics.simulator import Simulator
    from mjhover.rl.hover_env import HoverEnv

    renamed = specs["dronefly"].with_values({"insect.name": "mymoth"})
    assert renamed.name == "mymoth"
    for body in BODIES:
        assert model_xml(renamed, body).replace("mymoth", "dronefly") == model_xml(
            specs["dronefly"], body)
    sim = Simulator(renamed, "planar")
    try:
        trim = body_fixed_trim(sim)
        sim.set_kinematics(trim.kinematics)
        sim.reset({"u": 0.01})
        sim.step(sim.steps_per_wingbeat)
        assert np.all(np.isfinite(sim.data.qpos))
    finally:
        sim.close()
    assert trim.kinematics == trims["dronefly"].kinematics
    assert trim.residual == trims["dronefly"].residual
    env = HoverEnv(insect="dronefly", body="planar", spec_overrides={"insect.name": "mymoth"})
    try:
        obs, _ = env.reset(seed=1)
        obs, reward, *_ = env.step(np.zeros(env.action_space.shape))
        assert np.all(np.isfinite(obs)) and np.isfinite(reward)
    finally:
        env.close()
    with pytest.raises(ParameterError, match="mymoth"):
        asset_path("mymoth", "planar")
