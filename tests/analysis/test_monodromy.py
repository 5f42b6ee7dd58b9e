"""The one-step Jacobians of the monodromy cross-check are MuJoCo's own finite differences."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mjhover.analysis.monodromy import step_jacobian
from mjhover.physics.callbacks import REGISTRY
from mjhover.physics.simulator import Simulator


@pytest.mark.parametrize("body", ["planar", "free"])
def test_step_jacobian_equals_mjd_transitionFD_on_an_euler_model(specs, trims, body):
    """mjd_transitionFD rejects RK4, so compare on an Euler copy of the same insect."""
    sim = Simulator(specs["hawkmoth"], body, integrator="Euler")
    sim.set_kinematics(trims["hawkmoth"].kinematics)
    sim.reset({"u": 0.2, "w": -0.1, "q": 0.003, "theta": 0.05}, time=0.37 * sim.period)
    m, d = sim.model, sim.data
    ours = step_jacobian(sim, d, h=1e-6)
    A = np.zeros((2 * m.nv + m.na, 2 * m.nv + m.na))
    with REGISTRY.installed():
        mujoco.mjd_transitionFD(m, d, 1e-6, True, A, None, None, None)
    body_dofs = sim.handler.indices.body_dofs
    idx = np.concatenate([body_dofs, m.nv + body_dofs])
    theirs = A[np.ix_(idx, idx)]
    assert np.linalg.norm(ours - theirs) / np.linalg.norm(theirs) < 1e-6
    # and the wing rows do not depend on the body: the drive is a kinematic constraint
    wing = np.concatenate([sim.handler.indices.wing_dofs, m.nv + sim.handler.indices.wing_dofs])
    assert np.max(np.abs(A[np.ix_(wing, idx)])) < 1e-6
