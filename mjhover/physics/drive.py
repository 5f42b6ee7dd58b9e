"""The wing drive (numpy reference): computed torques that make the wings follow their kinematics.

The wing joints follow the prescribed kinematics whatever the body does. Inside
``mjcb_control`` the drive solves the equations of motion for the wing-joint torques that give
the joints the acceleration ``a = a_ref(t) + kp (q_ref - q) + kd (qd_ref - qd)`` (computed
torque), and applies them through the wing motors. The feedback (critically damped, time
constant ``DRIVE_BANDWIDTH_STEPS`` steps) only removes RK4's truncation error on the fast flip,
keeping the joints within about 1.5e-6 rad of the analytic kinematics. As the wing
accelerations do not depend on the body state, the drive adds no dynamics of its own to the
body's linearisation: it is a kinematic constraint, not a servo.

Units mm, mg, ms; joint angles in rad. The compiled twin is ``mjh_control`` in
``mjhover/physics/_qsaero.c`` (see :mod:`mjhover.physics.native`).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from mjhover.core.errors import ParameterError
from mjhover.insect.kinematics import SIDES, joint_state
from mjhover.insect.model import WING_JOINTS

DRIVE_BANDWIDTH_STEPS = 10.0   # drive error time constant, in timesteps
SETTLE_BANDWIDTHS = 12          # drive time constants flown to settle the wings


@dataclass(frozen=True)
class ModelIndices:
    """Where an insect model keeps its body and wings: MuJoCo ids and addresses.

    ``wing_qpos``, ``wing_dof`` and ``wing_act`` map a side to the (stroke, deviation, pitch)
    qpos addresses, dof addresses and actuator ids; ``body_dofs`` are the dofs of the body's
    joints, ``wing_dofs`` those of both wings (left then right).
    """

    body_id: int
    wing_id: dict[str, int]
    wing_qpos: dict[str, np.ndarray]
    wing_dof: dict[str, np.ndarray]
    wing_act: dict[str, np.ndarray]
    body_dofs: np.ndarray
    wing_dofs: np.ndarray

    @classmethod
    def of(cls, model: mujoco.MjModel) -> ModelIndices:
        """Look the body, wings, joints and actuators up by name; ValueError names what is
        missing."""
        name = mujoco.mj_name2id
        body_id = name(model, mujoco.mjtObj.mjOBJ_BODY, "body")
        wing_id = {s: name(model, mujoco.mjtObj.mjOBJ_BODY, f"{s}_wing") for s in SIDES}
        joints = {s: [name(model, mujoco.mjtObj.mjOBJ_JOINT, f"{s}_{j}") for j in WING_JOINTS]
                  for s in SIDES}
        wing_act = {s: np.array([name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"{s}_{j}")
                                 for j in WING_JOINTS]) for s in SIDES}
        found = {"body body": body_id}
        for s in SIDES:
            found[f"body {s}_wing"] = wing_id[s]
            for j, joint, actuator in zip(WING_JOINTS, joints[s], wing_act[s], strict=True):
                found[f"joint {s}_{j}"] = joint
                found[f"actuator {s}_{j}"] = actuator
        missing = [what for what, index in found.items() if index < 0]
        if missing:
            raise ParameterError(f"model: no {', '.join(missing)} (an mjhover insect model has "
                                 "a body and two wings, each with stroke, deviation and pitch "
                                 "joints and actuators)")
        wing_dof = {s: model.jnt_dofadr[joints[s]] for s in SIDES}
        wing_dofs = np.concatenate([wing_dof[s] for s in SIDES])
        return cls(body_id=body_id, wing_id=wing_id,
                   wing_qpos={s: model.jnt_qposadr[joints[s]] for s in SIDES},
                   wing_dof=wing_dof, wing_act=wing_act,
                   body_dofs=np.setdiff1d(np.arange(model.nv), wing_dofs), wing_dofs=wing_dofs)


def drive_accelerations(ix: ModelIndices, m: mujoco.MjModel, d: mujoco.MjData,
                        period: float) -> np.ndarray:
    """Wing-joint accelerations of the drive (rad/ms^2): reference plus critically damped
    feedback; ``period`` is the wingbeat period in ms."""
    omega = 1.0 / (DRIVE_BANDWIDTH_STEPS * m.opt.timestep)
    kp, kd = omega * omega, 2.0 * omega
    acc = []
    for side in SIDES:
        q_ref, qd_ref, qdd_ref = joint_state(d.userdata, side, d.time, period)
        q = d.qpos[ix.wing_qpos[side]]
        qd = d.qvel[ix.wing_dof[side]]
        acc.append(qdd_ref + kp * (q_ref - q) + kd * (qd_ref - qd))
    return np.concatenate(acc)


def apply_drive(ix: ModelIndices, m: mujoco.MjModel, d: mujoco.MjData, period: float) -> None:
    """Write the wing motors' ``ctrl`` (mN mm): the torques giving the drive accelerations."""
    a_w = drive_accelerations(ix, m, d, period)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    force = d.qfrc_passive - d.qfrc_bias + d.qfrc_applied
    if np.any(d.xfrc_applied):
        for b in np.flatnonzero(np.any(d.xfrc_applied != 0, axis=1)):
            mujoco.mj_applyFT(m, d, d.xfrc_applied[b, :3], d.xfrc_applied[b, 3:],
                              d.xipos[b], b, force)
    b, w = ix.body_dofs, ix.wing_dofs
    a_b = np.linalg.solve(M[np.ix_(b, b)], force[b] - M[np.ix_(b, w)] @ a_w)
    tau = M[np.ix_(w, b)] @ a_b + M[np.ix_(w, w)] @ a_w - force[w]
    n = len(WING_JOINTS)
    for i, side in enumerate(SIDES):
        d.ctrl[ix.wing_act[side]] = tau[i * n:(i + 1) * n]
