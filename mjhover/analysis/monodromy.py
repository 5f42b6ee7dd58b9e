"""The monodromy matrix of a hover orbit, by two independent routes.

:func:`finite_difference_monodromy`: central differences of the period map (non-dimensional
reduced + position coordinates, columns flown as one batch).

:func:`product_monodromy`: the second, independent route
(docs/checks.md#23-two-routes-to-the-monodromy): the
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

from mjhover.analysis.orbit import OrbitResult
from mjhover.analysis.periods import STATE, PeriodMap, fly_rollouts
from mjhover.core.cpus import threads
from mjhover.core.errors import ParameterError, require_positive
from mjhover.numerics.differences import central_quotient
from mjhover.numerics.floquet import monodromy_matrix
from mjhover.physics.callbacks import REGISTRY


def finite_difference_monodromy(orbit: OrbitResult, eps: float,
                                names: tuple[str, ...] | None = None) -> np.ndarray:
    """Monodromy by central differences of the period map (step ``eps``, non-dimensional)."""
    eps = require_positive("eps", eps)
    pm = PeriodMap(orbit.sim, orbit.kinematics, orbit.state, names)
    return monodromy_matrix(pm, pm.x0, eps, batch_map=pm.batch)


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


def refuse_air_load_states(sim) -> None:
    """The one-step Jacobians cover the body state (qpos, qvel) only: with an air-load state
    (an activation) they would run on a stale one, so they are refused."""
    if sim.aero_states:
        raise ParameterError(f"sim: the one-step Jacobians cover the body state only; this "
                             f"model has air-load states ({', '.join(sim.aero_states)}): "
                             "allowed only with aero.inflow 'none' and aero.circulation "
                             "'quasi_steady'")


def step_jacobian(sim, d: mujoco.MjData, h: float = 1e-7) -> np.ndarray:
    """Central-difference Jacobian of one timestep (:meth:`Simulator.step`: the substeps of a
    refined one included) w.r.t. the body state at ``d``."""
    h = require_positive("h", h)
    refuse_air_load_states(sim)
    m = sim.model
    body = sim.handler.indices.body_dofs
    nb = len(body)
    qpos, qvel, time = d.qpos.copy(), d.qvel.copy(), d.time
    scratch = mujoco.MjData(m)
    scratch.userdata[:] = d.userdata
    ref = None
    pairs = []   # (image at +h, image at -h) per tangent direction
    with REGISTRY.installed():
        for j in range(2 * nb):
            pair = []
            for sign in (1.0, -1.0):
                qp, qv = _perturbed(m, qpos, qvel, j, sign * h, nb, body)
                scratch.qpos[:], scratch.qvel[:], scratch.time = qp, qv, time
                sim.step(data=scratch)
                if ref is None:
                    ref = scratch.qpos.copy()
                pair.append(_body_vector(m, ref, scratch.qpos, scratch.qvel, body))
            pairs.append(pair)
    return central_quotient(*zip(*pairs, strict=True), h)


def product_monodromy(orbit: OrbitResult, h: float = 1e-7) -> np.ndarray:
    """Monodromy (reduced + position coordinates, non-dimensional) from one-step Jacobians
    (central differences of step ``h`` in the generalized coordinates, simulation units)."""
    h = require_positive("h", h)
    sim = orbit.sim
    refuse_air_load_states(sim)
    m = sim.model
    nb = len(sim.handler.indices.body_dofs)
    d = mujoco.MjData(m)
    sim.set_kinematics(orbit.kinematics, data=d)
    sim.reset(orbit.state, time=0.0, data=d)
    qpos0, qvel0 = d.qpos.copy(), d.qvel.copy()
    if REGISTRY.dispatches_natively():
        jacobians = _batched_step_jacobians(sim, d, h)
    else:
        jacobians = []
        for _ in range(sim.steps_per_wingbeat):
            jacobians.append(step_jacobian(sim, d, h))
            sim.step(data=d)
    product = np.eye(2 * nb)
    for jac in jacobians:
        product = jac @ product
    G = _reduced_jacobian(orbit, qpos0, qvel0)
    return G @ product @ np.linalg.inv(G)


def _batched_step_jacobians(sim, d: mujoco.MjData, h: float) -> list[np.ndarray]:
    """Every one-step Jacobian of a period in two threaded rollouts: the nominal period,
    then one step from each perturbed state along it."""
    m = sim.model
    body = sim.handler.indices.body_dofs
    nb = len(body)
    n = sim.steps_per_wingbeat
    spec = STATE
    x0 = np.zeros(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, x0, spec)
    control = d.userdata.copy()[None, None, :]
    workers = sim.rollout_workers(threads())
    nominal, _ = fly_rollouts(sim, workers, x0[None], control, n)
    path = np.vstack([x0[None], nominal[0, :-1]])        # state at the start of each step
    after = fly_rollouts(sim, workers, _step_probes(m, path, h, body).reshape(-1, path.shape[1]),
                         control, 1)[0].reshape(n, 2 * nb, 2, -1)
    return [central_quotient(plus, minus, h) for plus, minus in _step_images(m, after, body)]


def _scalar_qpos(m: mujoco.MjModel, body_dofs: np.ndarray) -> np.ndarray | None:
    """The qpos address of each body dof where every one is a hinge or a slide (the planar
    body: there a tangent step is a plain sum and difference); None with a free joint."""
    joints = m.dof_jntid[body_dofs]
    scalar = (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE)
    if not all(m.jnt_type[j] in scalar for j in joints):
        return None
    return m.jnt_qposadr[joints]


def _step_probes(m: mujoco.MjModel, path: np.ndarray, h: float, body: np.ndarray
                 ) -> np.ndarray:
    """The full-physics states (step, tangent direction, +h / -h, state) one timestep's
    Jacobians start from: each state of ``path`` with one body coordinate moved by +-h
    (:func:`_perturbed`, as arrays where the body's joints are scalar)."""
    nb = len(body)
    probes = np.repeat(path[:, None, None, :], 2 * nb, axis=1).repeat(2, axis=2)
    qpos_at = _scalar_qpos(m, body)
    if qpos_at is not None:   # mj_integratePos of a hinge or slide: qpos + 1.0 * dq
        columns = np.concatenate([1 + qpos_at, 1 + m.nq + body])   # (time, qpos, qvel, ...)
        for j, column in enumerate(columns):
            for i, sign in enumerate((1.0, -1.0)):
                probes[:, j, i, column] = path[:, column] + sign * h
        return probes
    scratch = mujoco.MjData(m)
    for k in range(len(path)):
        mujoco.mj_setState(m, scratch, path[k], STATE)
        qpos, qvel = scratch.qpos.copy(), scratch.qvel.copy()
        for j in range(2 * nb):
            for i, sign in enumerate((1.0, -1.0)):
                scratch.qpos[:], scratch.qvel[:] = _perturbed(m, qpos, qvel, j, sign * h, nb,
                                                              body)
                mujoco.mj_getState(m, scratch, probes[k, j, i], STATE)
    return probes


def _step_images(m: mujoco.MjModel, after: np.ndarray, body: np.ndarray
                 ) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per timestep, the images (+h, -h) of its probes (``after``: step, direction, sign,
    full-physics state) as body tangent vectors relative to the first probe's image
    (:func:`_body_vector`; a plain difference where the body's joints are scalar)."""
    qpos_at = _scalar_qpos(m, body)
    if qpos_at is not None:   # mj_differentiatePos of a hinge or slide: (qpos - ref) / 1.0
        positions = after[..., 1 + qpos_at]
        vectors = np.concatenate([positions - positions[:, :1, :1],
                                  after[..., 1 + m.nq + body]], axis=-1)
        return [(v[:, 0], v[:, 1]) for v in vectors]
    scratch = mujoco.MjData(m)
    out = []
    for images in after:
        mujoco.mj_setState(m, scratch, images[0, 0], STATE)
        ref = scratch.qpos.copy()
        pairs = []
        for j in range(len(images)):
            for i in range(2):
                mujoco.mj_setState(m, scratch, images[j, i], STATE)
                pairs.append(_body_vector(m, ref, scratch.qpos, scratch.qvel, body))
        out.append((np.array(pairs[0::2]), np.array(pairs[1::2])))
    return out


def _reduced_jacobian(orbit: OrbitResult, qpos0: np.ndarray, qvel0: np.ndarray,
                      h: float = 1e-7) -> np.ndarray:
    """d(non-dimensional reduced + position state) / d(body tangent state) at phase 0."""
    sim = orbit.sim
    m = sim.model
    body = sim.handler.indices.body_dofs
    nb = len(body)
    pm = PeriodMap(orbit.sim, orbit.kinematics, orbit.state)
    d = mujoco.MjData(m)
    pairs = []   # (image at +h, image at -h) per tangent direction
    for j in range(2 * nb):
        pair = []
        for sign in (1.0, -1.0):
            d.qpos[:], d.qvel[:] = _perturbed(m, qpos0, qvel0, j, sign * h, nb, body)
            state = sim.body_state(d)
            pair.append(pm.nondim(state))
        pairs.append(pair)
    return central_quotient(*zip(*pairs, strict=True), h)
