"""Quasi-steady aerodynamics against published coefficients and an independent integration."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from mjhover.analysis.trim import cycle_mean
from mjhover.core.units import period_ms
from mjhover.insect.kinematics import WingKinematics, pitch_angle, stroke_angle, wing_motion
from mjhover.insect.planform import wing_inertia, wing_planform
from mjhover.insect.resolved import reference_velocity, wing_root_position
from mjhover.physics.aero import added_mass_wrench, aero_model, quasi_steady_wrench
from mjhover.physics.simulator import Simulator


def published_coefficients(name: str, alpha_deg: float) -> tuple[float, float]:
    """C_L, C_D as printed: Dickinson et al. 1999; Berman & Wang 2007 (hawkmoth set)."""
    if name == "dickinson1999":
        cl = 0.225 + 1.58 * math.sin(math.radians(2.13 * alpha_deg - 7.20))
        cd = 1.92 - 1.55 * math.cos(math.radians(2.04 * alpha_deg - 9.82))
        return cl, cd
    a = math.radians(alpha_deg)
    return 1.678 * math.sin(2 * a), 0.07 * math.cos(a) ** 2 + 3.06 * math.sin(a) ** 2


@pytest.mark.parametrize("name", ["dronefly", "hawkmoth"])
@pytest.mark.parametrize("alpha_deg", [5.0, 20.0, 35.0, 45.0, 60.0, 80.0])
def test_single_strip_in_uniform_stream_reproduces_its_coefficients(specs, name, alpha_deg):
    spec = specs[name].with_values({"wing.n_strips": 1, "aero.rotational_force": False})
    model = aero_model(spec, wing_planform(spec), +1)
    speed = 3.0  # mm/ms
    a = math.radians(alpha_deg)
    # the wing moves leading edge first with its upper surface tilted up by alpha
    v = speed * np.array([math.cos(a), 0.0, -math.sin(a)])
    force, _ = quasi_steady_wrench(model, np.eye(3), v, np.zeros(3))
    q_area = 0.5 * model.rho * speed**2 * model.chord[0] * model.width
    drag = -force @ v / speed
    lift_dir = np.array([math.sin(a), 0.0, math.cos(a)])   # normal to v, upwards
    lift = force @ lift_dir
    cl, cd = published_coefficients(spec.aero.coefficients, alpha_deg)
    eps = spec.aero.lift_sign_eps
    regularised = math.tanh(math.cos(a) / eps) * math.tanh(math.sin(a) / eps)
    assert drag / q_area == pytest.approx(cd, rel=1e-12)
    assert lift / q_area == pytest.approx(cl * regularised, rel=1e-12)
    assert force[1] == 0.0


def test_rotational_force_follows_sane_and_dickinson(specs):
    spec = specs["hawkmoth"].with_values({"wing.n_strips": 1})
    model = aero_model(spec, wing_planform(spec), +1)
    no_rot = aero_model(spec.with_values({"aero.rotational_force": False}), wing_planform(spec), +1)
    v = np.array([3.0, 0.0, -1.0])
    pitch_up = np.array([0.0, -0.02, 0.0])   # chord rotating towards the upper normal
    f_rot = quasi_steady_wrench(model, np.eye(3), v, pitch_up)[0] - quasi_steady_wrench(
        no_rot, np.eye(3), v, pitch_up)[0]
    expected = (math.pi * (0.75 - 0.25) * model.rho * np.linalg.norm(v[[0, 2]]) * 0.02
                * model.chord[0] ** 2 * model.width * math.tanh(3.0 / model.eps_rot_velocity))
    assert f_rot == pytest.approx([0.0, 0.0, expected], rel=1e-12, abs=1e-15)


def _impulse_normal_only_mean(spec, kin, n=400):
    """Mean of the *wrong* normal-only form -m_a (n . a) n, for contrast."""
    T = period_ms(spec.kinematics.frequency_hz)
    model = aero_model(spec, wing_planform(spec), +1)
    m_a = 0.25 * np.pi * model.rho * model.chord**2 * model.width
    p = np.stack([model.x_half_chord, model.span_y, 0 * model.span_y], 1)
    total = np.zeros(3)
    for t in np.arange(n) * T / n:
        R, w, wd = wing_motion(kin, t, T, "left")
        pts = p @ R.T
        acc = np.cross(wd, pts) + np.cross(w, np.cross(w, pts))
        normal = R[:, 2]
        total += -(m_a * (acc @ normal)).sum() * normal
    return total / n


@pytest.mark.parametrize("name", ["dronefly", "hawkmoth"])
def test_cycle_mean_added_mass_force_vanishes(specs, name):
    spec = specs[name]
    sim = Simulator(spec)
    kin = WingKinematics(np.radians(spec.kinematics.stroke_amplitude_deg), np.radians(-10),
                         np.radians(35), np.radians(35))
    T = sim.period
    model = sim.handler.aero["left"]

    def mean(n):
        return sum(added_mass_wrench(model, *wing_motion(kin, t, T, "left"))[0]
                   for t in np.arange(n) * T / n) / n

    one_wing_weight_share = sim.weight / 2
    coarse, fine = mean(1000), mean(4000)
    assert np.all(np.abs(fine) < 1e-6 * one_wing_weight_share)
    # what is left is quadrature error: it vanishes as the sampling is refined (O(h^2))
    assert np.linalg.norm(fine) < np.linalg.norm(coarse) / 8
    # the normal-only form that docs/reference-model.md#24-added-mass warns about has a
    # spurious mean of order 0.1-0.3 W
    wrong = _impulse_normal_only_mean(spec, kin)
    assert abs(wrong[2]) > 0.03 * one_wing_weight_share


# ---- an independent implementation of the same model, for the body-fixed cycle means ----

def rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def independent_cycle_mean(spec, kin, n):
    """Body held at the reference, wings on the prescribed kinematics; plain loops."""
    T = period_ms(spec.kinematics.frequency_hz)
    strips = wing_planform(spec)
    rho = spec.aero.air_density_kg_m3 * 1e-3
    eps_l = spec.aero.lift_sign_eps
    eps_r = spec.aero.rotation_sign_eps_over_U * reference_velocity(spec)
    g = spec.simulation.gravity_m_s2 * 1e-3
    dr = strips.width_mm
    force, moment, weight_moment = np.zeros(3), np.zeros(3), np.zeros(3)

    def wing_pose(t, sign):
        phi, phid, _ = stroke_angle(kin, t, T)
        eta, etad, _ = pitch_angle(kin, t, T)
        stroke = rot_z(-sign * phi)        # left wing strokes about -z, right about +z
        R = stroke @ rot_y(-eta)           # both pitch about -y
        omega = phid * np.array([0, 0, -sign]) + etad * (stroke @ np.array([0, -1.0, 0]))
        return R, omega

    def impulses(t, sign):
        R, omega = wing_pose(t, sign)
        out = []
        for r, c in zip(strips.radius_mm, strips.chord_mm, strict=True):
            p = R @ np.array([-0.25 * c, sign * r, 0.0])   # half chord
            m_a = math.pi / 4 * rho * c * c * dr
            out.append(m_a * np.dot(np.cross(omega, p), R[:, 2]) * R[:, 2])
        return np.array(out)

    for k in range(n):
        t = k * T / n
        for side, sign in (("left", 1), ("right", -1)):
            root = wing_root_position(spec, side)
            R, omega = wing_pose(t, sign)
            chord_dir, span_dir, normal = R[:, 0], R[:, 1], R[:, 2]
            for r, c in zip(strips.radius_mm, strips.chord_mm, strict=True):
                v = np.cross(omega, R @ np.array([0.0, sign * r, 0.0]))
                v = v - np.dot(v, span_dir) * span_dir
                speed = np.linalg.norm(v)
                if speed == 0.0:         # exactly at reversal: no translational load
                    continue
                vc, vn = np.dot(v, chord_dir), np.dot(v, normal)
                alpha = math.degrees(math.atan2(abs(vn), abs(vc)))
                cl, cd = published_coefficients(spec.aero.coefficients, alpha)
                q = 0.5 * rho * speed**2 * c * dr
                lift_dir = np.cross(v / speed, span_dir)
                if np.dot(lift_dir, -vn * normal) < 0:   # lift on the normal-force side
                    lift_dir = -lift_dir
                lift_dir *= abs(math.tanh(vc / speed / eps_l) * math.tanh(vn / speed / eps_l))
                f = q * cl * lift_dir - q * cd * v / speed
                alpha_rate = np.dot(omega, -span_dir)
                f = f + (math.pi * 0.5 * rho * speed * alpha_rate * c * c * dr
                         * math.tanh(vc / eps_r)) * normal
                point = root + R @ np.array([(0.25 - 0.30) * c, sign * r, 0.0])
                force += f
                moment += np.cross(point, f)
            # added mass: F = -d/dt of the impulse, by central differences in time
            delta = 1e-6 * T
            f_am = -(impulses(t + delta, sign) - impulses(t - delta, sign)) / (2 * delta)
            for (r, c), f in zip(zip(strips.radius_mm, strips.chord_mm, strict=True), f_am,
                                 strict=True):
                point = root + R @ np.array([-0.25 * c, sign * r, 0.0])
                force += f
                moment += np.cross(point, f)
            centre = root + R @ wing_inertia(spec, strips, sign).centre_mm
            weight_moment += np.cross(centre, [0.0, 0.0, -spec.wing.mass_mg * g])
    return force / n, moment / n, weight_moment / n


@pytest.mark.parametrize("name", ["dronefly", "hawkmoth"])
def test_body_fixed_cycle_means_match_an_independent_integration(specs, trims, name):
    spec = specs[name]
    kin = trims[name].kinematics
    n = 100
    spec_n = spec.with_values({"simulation.steps_per_wingbeat": n})
    sim = Simulator(spec_n)
    mean = cycle_mean(sim, kin)
    # the phases the cycle mean samples: the grid's finest spacing (n times a refined grid's
    # flip substeps)
    force, moment, weight_moment = independent_cycle_mean(spec_n, kin, sim.grid.finest_steps)
    W, c = sim.weight, spec.wing.mean_chord_mm
    assert np.allclose(mean.aero_force, force, rtol=0, atol=1e-6 * W)
    assert np.allclose(mean.aero_moment, moment, rtol=0, atol=1e-6 * W * c)
    assert np.allclose(mean.wing_weight_moment, weight_moment, rtol=0, atol=1e-6 * W * c)
    assert abs(mean.aero_force[2]) > 0.5 * W   # the comparison is not between zeros


@pytest.mark.parametrize("name", ["dronefly", "hawkmoth"])
def test_wings_are_mirror_images_in_symmetric_flapping(specs, trims, name):
    """Free body, symmetric state: no side force, no roll or yaw moment, to round-off."""
    sim = Simulator(specs[name], "free")
    sim.set_kinematics(trims[name].kinematics)
    W, c = sim.weight, specs[name].wing.mean_chord_mm
    for phase in np.linspace(0, 1, 13, endpoint=False):
        sim.reset({"u": 0.3, "w": -0.2, "q": 0.004, "theta": 0.1}, time=phase * sim.period)
        wr = sim.aero_wrenches()
        force = wr["left"].force + wr["right"].force
        moment = wr["left"].moment + wr["right"].moment
        rot = sim.data.xmat[sim.handler.indices.body_id].reshape(3, 3)
        moment_body = rot.T @ moment
        assert abs(force[1]) < 1e-12 * W
        assert abs(moment_body[0]) < 1e-12 * W * c and abs(moment_body[2]) < 1e-12 * W * c
        assert abs(wr["left"].force[1]) > 1e-6 * W or abs(wr["left"].moment[0]) > 1e-6 * W


def test_installed_callback_applies_the_evaluated_wrench(specs, trims):
    """qfrc_passive from mjcb_passive equals J^T of the wrench that aero_wrenches reports."""
    sim = Simulator(specs["hawkmoth"], "planar")
    sim.set_kinematics(trims["hawkmoth"].kinematics)
    sim.reset({"u": 0.2, "q": 0.003}, time=0.3 * sim.period)
    m, d = sim.model, sim.data
    wr = sim.aero_wrenches()
    expected = np.zeros(m.nv)
    for w in wr.values():
        mujoco.mj_applyFT(m, d, w.force, w.moment, d.xpos[sim.handler.indices.body_id],
                          sim.handler.indices.body_id, expected)
    assert np.allclose(d.qfrc_passive, expected, rtol=1e-13, atol=0)
    assert np.linalg.norm(expected) > 0
