"""One-step Jacobians of MuJoCo's step along the orbit, and their product over a period.

This is the second, independent route to the monodromy matrix (SCIENCE.md section 7): the
product of the Jacobians of every timestep, in the body's generalized coordinates (tangent
space for a free joint's quaternion), mapped to the non-dimensional reduced coordinates at
phase 0. ``mjd_transitionFD`` would give these Jacobians but rejects the RK4 integrator the
simulator uses; the same central differences of ``mj_step`` are taken here instead (on an
Euler copy of a model the two agree, see the tests). Only the body block is needed: the wing
drive makes the wing state independent of the body state, so the body block of the product
is the product of the body blocks.
"""

from __future__ import annotations

import mujoco
import numpy as np

from mjhover.callbacks import REGISTRY
from mjhover.orbit import Orbit, PeriodMap


def _perturbed(m, qpos: np.ndarray, qvel: np.ndarray, j: int, h: float, nb: int,
               body_dofs: np.ndarray):
    qp, qv = qpos.copy(), qvel.copy()
    if j < nb:
        dq = np.zeros(m.nv)
        dq[body_dofs[j]] = h
        mujoco.mj_integratePos(m, qp, dq, 1.0)
    else:
        qv[body_dofs[j - nb]] += h
    return qp, qv


def _body_vector(m, qpos0: np.ndarray, qpos: np.ndarray, qvel: np.ndarray,
                 body_dofs: np.ndarray) -> np.ndarray:
    """Body generalized state as a tangent vector relative to ``qpos0``."""
    dq = np.zeros(m.nv)
    mujoco.mj_differentiatePos(m, dq, 1.0, qpos0, qpos)
    return np.concatenate([dq[body_dofs], qvel[body_dofs]])


def step_jacobian(sim, d: mujoco.MjData, h: float = 1e-7) -> np.ndarray:
    """Central-difference Jacobian of one ``mj_step`` w.r.t. the body state at ``d``."""
    m = sim.model
    body = sim.handler.body_dofs
    nb = len(body)
    qpos, qvel, time = d.qpos.copy(), d.qvel.copy(), d.time
    scratch = mujoco.MjData(m)
    scratch.userdata[:] = d.userdata
    ref = None
    cols = []
    with REGISTRY.installed():
        for j in range(2 * nb):
            pair = []
            for sign in (1.0, -1.0):
                qp, qv = _perturbed(m, qpos, qvel, j, sign * h, nb, body)
                scratch.qpos[:], scratch.qvel[:], scratch.time = qp, qv, time
                mujoco.mj_step(m, scratch)
                if ref is None:
                    ref = scratch.qpos.copy()
                pair.append(_body_vector(m, ref, scratch.qpos, scratch.qvel, body))
            cols.append((pair[0] - pair[1]) / (2 * h))
    return np.array(cols).T


def product_monodromy(orbit: Orbit, h: float = 1e-7) -> np.ndarray:
    """Monodromy (reduced + position coordinates, non-dimensional) from one-step Jacobians."""
    sim = orbit.sim
    m = sim.model
    nb = len(sim.handler.body_dofs)
    d = mujoco.MjData(m)
    sim.set_kinematics(orbit.kinematics, data=d)
    sim.reset(orbit.state, time=0.0, data=d)
    qpos0, qvel0 = d.qpos.copy(), d.qvel.copy()
    product = np.eye(2 * nb)
    for _ in range(sim.steps_per_wingbeat):
        product = step_jacobian(sim, d, h) @ product
        sim.step(data=d)
    G = _reduced_jacobian(orbit, qpos0, qvel0)
    return G @ product @ np.linalg.inv(G)


def _reduced_jacobian(orbit: Orbit, qpos0: np.ndarray, qvel0: np.ndarray,
                      h: float = 1e-7) -> np.ndarray:
    """d(non-dimensional reduced + position state) / d(body tangent state) at phase 0."""
    sim = orbit.sim
    m = sim.model
    body = sim.handler.body_dofs
    nb = len(body)
    pm = PeriodMap(orbit)
    d = mujoco.MjData(m)
    cols = []
    for j in range(2 * nb):
        pair = []
        for sign in (1.0, -1.0):
            d.qpos[:], d.qvel[:] = _perturbed(m, qpos0, qvel0, j, sign * h, nb, body)
            state = sim.body_state(d)
            pair.append(np.array([state[n] for n in pm.names]) / pm.scales)
        cols.append((pair[0] - pair[1]) / (2 * h))
    return np.array(cols).T
