"""Sun's body-state convention (one module for every caller) and the divergence guard."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mjhover.core.errors import DivergenceError
from mjhover.insect import bodystate, resolved
from mjhover.physics.guard import DivergenceGuard
from mjhover.physics.simulator import Simulator

angle = st.floats(-1.2, 1.2)
speed = st.floats(-2.0, 2.0)


@settings(max_examples=40, deadline=None)
@given(u=speed, w=speed, v=speed, p=speed, q=speed, r=speed, phi=angle, theta=angle,
       psi=st.floats(-3.0, 3.0))
def test_the_free_body_state_round_trips_through_qpos_and_qvel(specs, u, w, v, p, q, r, phi,
                                                              theta, psi):
    sim = Simulator(specs["dronefly"], "free")
    state = {"u": u, "w": w, "v": v, "p": p, "q": q, "r": r, "phi": phi, "theta": theta,
             "psi": psi, "x": 1.0, "y": -2.0, "z": 3.0}
    bodystate.set_body_state(sim.data, "free", state)
    back = bodystate.body_state(sim.data, "free")
    assert all(abs(back[k] - state[k]) < 1e-9 for k in state)


def test_sun_axes_point_forward_right_and_down(specs):
    """u forward, w down, theta nose-up: a nose-up body moving forward and down, planar."""
    sim = Simulator(specs["dronefly"], "planar")
    bodystate.set_body_state(sim.data, "planar", {"u": 1.0, "theta": 0.0})
    assert sim.data.qvel[0] == 1.0 and sim.data.qvel[1] == 0.0      # world x forward
    bodystate.set_body_state(sim.data, "planar", {"w": 1.0})
    assert sim.data.qvel[1] == -1.0                                 # w down: world z falls
    bodystate.set_body_state(sim.data, "planar", {"theta": 0.1})
    assert bodystate.pitch_series("planar", sim.data.qpos[None, :])[0] == 0.1


def test_the_pitch_series_of_a_free_body_is_its_euler_pitch(specs):
    sim = Simulator(specs["dronefly"], "free")
    rows = []
    for theta in (-0.7, 0.0, 0.4):
        bodystate.set_body_state(sim.data, "free", {"theta": theta, "phi": 0.2, "psi": 0.3})
        rows.append(sim.data.qpos.copy())
    assert np.allclose(bodystate.pitch_series("free", np.array(rows)), [-0.7, 0.0, 0.4])


def test_scales_are_sun_units(specs):
    spec = specs["hawkmoth"]
    U = resolved.reference_velocity(spec)
    T = 1000.0 / spec.kinematics.frequency_hz
    assert np.allclose(bodystate.state_scales(spec, ("u", "q", "theta", "x")),
                       [U, 1 / T, 1.0, U * T])


@pytest.mark.parametrize(("key", "value"), [("theta", 0.6), ("theta", -0.6), ("phi", 0.6)])
def test_the_guard_stops_at_the_attitude_limit(specs, key, value):
    sim = Simulator(specs["dronefly"], "free")
    guard = DivergenceGuard(sim.data, "free", max_attitude_deg=30.0)
    bodystate.set_body_state(sim.data, "free", {key: 0.5})
    assert guard.reason() is None                       # 28.6 deg is inside
    bodystate.set_body_state(sim.data, "free", {key: value})
    assert f"|{key}| exceeded 30 deg" in guard.reason()
    with pytest.raises(DivergenceError) as err:
        guard.check()
    assert abs(err.value.state[key] - value) < 1e-12


def test_the_guard_flags_a_state_that_is_not_finite(specs):
    sim = Simulator(specs["dronefly"])
    guard = DivergenceGuard(sim.data, "planar")
    sim.data.qvel[0] = np.nan
    assert guard.reason() == "state is not finite"


def test_a_guard_from_reset_counts_the_resets_own_warnings(specs):
    """A start MuJoCo flags in the reset's forward pass is caught from the reset on."""
    sim = Simulator(specs["dronefly"])
    sim.reset()
    sim.data.qvel[0] = 1e300               # MuJoCo flags a huge velocity in the next step
    mujoco.mj_forward(sim.model, sim.data)
    mujoco.mj_step(sim.model, sim.data)
    late = DivergenceGuard(sim.data, "planar")
    early = DivergenceGuard(sim.data, "planar", from_reset=True)
    assert late.warned() is None and early.warned() is not None
