"""Prescribed kinematics: exact derivatives, continuity, and the defining angles."""

from __future__ import annotations

import numpy as np
import pytest

from mjhover.insect.kinematics import (
    WingKinematics,
    joint_angles,
    pitch_angle,
    stroke_angle,
    wing_motion,
)

K = WingKinematics(stroke_amplitude=np.radians(121), mean_stroke=np.radians(-12),
                   alpha_down=np.radians(25), alpha_up=np.radians(30))
T = 38.0


@pytest.mark.parametrize("timing", [0.0, 0.05, -0.08])
def test_derivatives_match_finite_differences(timing):
    k = K.with_changes(rotation_timing=timing)
    h = 1e-5
    for t in np.linspace(0, 2 * T, 157):
        for fn in (stroke_angle, pitch_angle):
            _, ad, add = fn(k, t, T)
            am, adm, _ = fn(k, t - h, T)
            ap, adp, _ = fn(k, t + h, T)
            assert ad == pytest.approx((ap - am) / (2 * h), abs=1e-6)
            assert add == pytest.approx((adp - adm) / (2 * h), abs=1e-5)


def test_pitch_is_continuous_and_hits_the_mid_stroke_angles():
    t = np.linspace(0, 3 * T, 30001)
    eta = np.array([pitch_angle(K, x, T)[0] for x in t])
    flip = np.pi - K.alpha_up - K.alpha_down
    peak_rate = 2 * flip / (K.rotation_fraction * T)
    # no jump: no sample-to-sample change beyond the peak flip rate times the spacing
    assert np.max(np.abs(np.diff(eta))) <= 1.0001 * peak_rate * (t[1] - t[0])
    assert pitch_angle(K, 0.25 * T, T)[0] == pytest.approx(K.alpha_down)
    assert pitch_angle(K, 0.75 * T, T)[0] == pytest.approx(np.pi - K.alpha_up)
    # the flip lasts rotation_fraction of the period, centred on the reversal
    moving = np.abs([pitch_angle(K, x, T)[1] for x in t[:10001]]) > 0
    assert np.sum(moving) / 10000 == pytest.approx(2 * K.rotation_fraction, abs=1e-3)


def test_stroke_goes_forward_in_the_downstroke():
    phi0 = stroke_angle(K, 0.0, T)[0]
    phi_half = stroke_angle(K, 0.5 * T, T)[0]
    assert phi0 == pytest.approx(K.mean_stroke - K.stroke_amplitude / 2)
    assert phi_half == pytest.approx(K.mean_stroke + K.stroke_amplitude / 2)
    assert stroke_angle(K, 0.25 * T, T)[1] > 0


@pytest.mark.parametrize("side", ["left", "right"])
def test_wing_angular_velocity_matches_the_rotation(side):
    """omega from the joint rates equals the skew part of dR/dt R^T; omega_dot likewise."""
    h = 1e-5
    for t in np.linspace(0, T, 23):
        R, w, wd = wing_motion(K, t, T, side, 0.2)
        Rp, wp, _ = wing_motion(K, t + h, T, side, 0.2)
        Rm, wm, _ = wing_motion(K, t - h, T, side, 0.2)
        S = (Rp - Rm) / (2 * h) @ R.T
        assert np.allclose([S[2, 1], S[0, 2], S[1, 0]], w, atol=1e-6)
        assert np.allclose((wp - wm) / (2 * h), wd, atol=1e-5)


def test_left_and_right_wings_are_mirror_images():
    mirror = np.diag([1.0, -1.0, 1.0])
    for t in np.linspace(0, T, 11):
        Rl, wl, _ = wing_motion(K, t, T, "left")
        Rr, wr, _ = wing_motion(K, t, T, "right")
        # chord (x) and normal (z) mirror as vectors, the span flips by construction
        assert np.allclose(mirror @ Rl[:, 0], Rr[:, 0])
        assert np.allclose(mirror @ Rl[:, 2], Rr[:, 2])
        assert np.allclose(-(mirror @ wl), wr)   # angular velocity is an axial vector
    assert np.allclose(joint_angles(K, 3.0, T)[0], joint_angles(K, 3.0 + T, T)[0])


def test_a_scheduled_change_is_phase_continuous():
    """Blending old to new over a period: angles, rates and accelerations never jump, and the
    new kinematics hold exactly once the blend is over."""
    from mjhover.insect.kinematics import USERDATA_SIZE, joint_state

    new = K.with_changes(stroke_amplitude=K.stroke_amplitude + 0.2, mean_stroke=0.1,
                         alpha_down=K.alpha_down + 0.15, alpha_up=K.alpha_up - 0.1)
    ud = np.zeros(USERDATA_SIZE)
    ud[0:6] = ud[6:12] = K.to_array()
    ud[12:18] = ud[18:24] = new.to_array()
    t_switch = 2 * T
    ud[24] = t_switch
    h = 1e-6
    for t in np.linspace(t_switch - 0.01, t_switch + T + 0.01, 301):
        _, qd, qdd = joint_state(ud, "left", t, T)
        qm, qdm, _ = joint_state(ud, "left", t - h, T)
        qp, qdp, _ = joint_state(ud, "left", t + h, T)
        assert np.allclose(qd, (qp - qm) / (2 * h), atol=1e-5)
        assert np.allclose(qdd, (qdp - qdm) / (2 * h), atol=1e-4)
    for edge in (t_switch, t_switch + T):
        before = joint_state(ud, "left", edge - 1e-9, T)
        after = joint_state(ud, "left", edge + 1e-9, T)
        for a, b in zip(before, after, strict=True):
            assert np.allclose(a, b, atol=1e-6)
    later = t_switch + 1.5 * T
    assert np.array_equal(joint_state(ud, "left", later, T)[0], joint_angles(new, later, T)[0])
