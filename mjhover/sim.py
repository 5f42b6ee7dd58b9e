"""The simulator: an insect's MjModel/MjData with its wing drive and aerodynamics.

Units mm, mg, ms; see :mod:`mjhover.units`. Frames: world x forward, y left, z up; body axes
coincide with the world at the reference attitude. Body state in Sun's convention
(SCIENCE.md section 3): ``u`` forward and ``w`` *downward* velocity of the body's centre of
mass (wings excluded) in body axes, ``q`` nose-up pitch rate, ``theta`` nose-up pitch angle
from the reference attitude; in 6 DoF also ``v`` (to the right), roll rate ``p``, yaw rate
``r``, roll angle ``phi`` and heading ``psi`` (aerospace Z-Y-X angles, z down).

**Wing drive.** The wing joints follow the prescribed kinematics whatever the body does.
Inside ``mjcb_control`` the handler solves the equations of motion for the wing-joint torques
that give the joints the acceleration ``a = a_ref(t) + kp (q_ref - q) + kd (qd_ref - qd)``
(computed torque), and applies them through the wing motors. The feedback (critically damped,
time constant ``DRIVE_BANDWIDTH_STEPS`` steps) only removes RK4's truncation error on the fast
flip, keeping the joints within about 1.5e-6 rad of the analytic kinematics. As the wing
accelerations do not depend on the body state, the drive adds no dynamics of its own to the
body's linearisation: it is a kinematic constraint, not a servo. The wing motion it produces
is a fixed periodic function of time; :meth:`Simulator.reset` starts the wings on that
settled motion (the drive flown for 12 time constants from the analytic state, cached), so
that a flight restarted at any wingbeat continues as an uninterrupted one (to about 1e-10).

**Integrator.** RK4. MuJoCo's Euler integrator is first order for this coupled system: with
the wing flipping through about 125 deg in a quarter period it lost about 11 % of the wing
momentum exchanged during each flip at 500 steps per wingbeat (measured with air and gravity
off), while RK4 at 200 steps keeps it to about 0.06 % (``tests/test_sim.py`` bounds it).
RK4 evaluates the callbacks four times per step at the stage times.

**Kinematic parameters** of both wings live in ``d.userdata`` (layout in
:mod:`mjhover.kinematics`: old and new parameters and a switch time, for phase-continuous
changes), so the callbacks are pure functions of ``(m, d)`` and each MjData can fly its own
kinematics.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import mujoco
import numpy as np

from mjhover import native
from mjhover.aero import AeroModel, added_mass_wrench, aero_model, quasi_steady_wrench
from mjhover.callbacks import REGISTRY, compile_xml
from mjhover.kinematics import (
    SIDES,
    SPAN_SIGN,
    WingKinematics,
    cross,
    joint_motion,
    joint_state,
    pack_userdata,
    unpack_userdata,
)
from mjhover.model import WING_JOINTS, BodyJoints, model_xml
from mjhover.planform import planform
from mjhover.spec import InsectSpec
from mjhover.units import M_PER_S2_TO_MM_PER_MS2, period_ms

LONGITUDINAL = ("u", "w", "q", "theta")
DRIVE_BANDWIDTH_STEPS = 10.0   # drive error time constant, in timesteps
SETTLE_BANDWIDTHS = 12          # drive time constants flown to settle the wings
LATERAL = ("v", "p", "r", "phi")
FLIP = np.diag([1.0, -1.0, -1.0])   # MuJoCo axes (y left, z up) <-> Sun's (y right, z down)


def spec_kinematics(spec: InsectSpec) -> WingKinematics:
    """The spec's kinematics (its alpha and phi_bar are the trim's initial guesses)."""
    k = spec.kinematics
    return WingKinematics(
        stroke_amplitude=np.radians(k.stroke_amplitude_deg),
        mean_stroke=np.radians(k.mean_stroke_angle_deg),
        alpha_down=np.radians(k.alpha_down_deg),
        alpha_up=np.radians(k.alpha_up_deg),
        rotation_fraction=k.rotation_fraction,
        rotation_timing=k.rotation_timing,
    )


def read_kinematics(d: mujoco.MjData) -> dict[str, WingKinematics]:
    """The kinematic parameters in force after the last switch (``d.userdata``)."""
    _, new, _ = unpack_userdata(d.userdata)
    return dict(zip(SIDES, new, strict=True))


@dataclass(frozen=True)
class WingWrench:
    """Aerodynamic force (mN) and moment about the body CoM (mN mm) of one wing, world axes."""

    force: np.ndarray
    moment: np.ndarray


class WingHandler:
    """Aerodynamics (mjcb_passive) and wing drive (mjcb_control) of one insect model.

    The handler refers to its model weakly: the callback registry keeps handlers, and must not
    keep their models alive. The model's own finalizer (see :class:`Simulator`) unregisters
    the handler, so a model stays driven exactly as long as it exists.
    """

    def __init__(self, model: mujoco.MjModel, spec: InsectSpec, aerodynamics: bool = True,
                 backend: str = "auto"):
        self._model = weakref.ref(model)
        self.aerodynamics = aerodynamics
        self.period = period_ms(spec.kinematics.frequency_hz)
        self.stroke_plane_angle = np.radians(spec.kinematics.stroke_plane_angle_deg)
        strips = planform(spec)
        self.aero: dict[str, AeroModel] = {
            side: aero_model(spec, strips, SPAN_SIGN[side]) for side in SIDES}
        name = mujoco.mj_name2id
        self.body_id = name(model, mujoco.mjtObj.mjOBJ_BODY, "body")
        self.wing_id = {s: name(model, mujoco.mjtObj.mjOBJ_BODY, f"{s}_wing") for s in SIDES}
        joints = {s: [name(model, mujoco.mjtObj.mjOBJ_JOINT, f"{s}_{j}") for j in WING_JOINTS]
                  for s in SIDES}
        self.wing_qpos = {s: model.jnt_qposadr[joints[s]] for s in SIDES}
        self.wing_dof = {s: model.jnt_dofadr[joints[s]] for s in SIDES}
        self.wing_act = {s: np.array([name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"{s}_{j}")
                                      for j in WING_JOINTS]) for s in SIDES}
        found = {"body body": self.body_id}
        for s in SIDES:
            found[f"body {s}_wing"] = self.wing_id[s]
            for j, joint, actuator in zip(WING_JOINTS, joints[s], self.wing_act[s], strict=True):
                found[f"joint {s}_{j}"] = joint
                found[f"actuator {s}_{j}"] = actuator
        missing = [what for what, index in found.items() if index < 0]
        if missing:
            raise ValueError(f"model: no {', '.join(missing)} (an mjhover insect model has a "
                             "body and two wings, each with stroke, deviation and pitch joints "
                             "and actuators)")
        all_wing = np.concatenate([self.wing_dof[s] for s in SIDES])
        self.body_dofs = np.setdiff1d(np.arange(model.nv), all_wing)
        self.wing_dofs = all_wing
        if backend not in ("auto", "c", "numpy"):
            raise ValueError(f"backend: {backend!r} is not one of auto, c, numpy")
        self.native = backend != "numpy" and native.register(self)
        if backend == "c" and not self.native:
            raise RuntimeError(f"compiled backend unavailable: {native.unavailable_reason()}")
        if backend == "auto" and not self.native:
            native.warn_numpy_fallback()

    @property
    def model(self) -> mujoco.MjModel | None:
        """The handler's model, or None once it no longer exists."""
        return self._model()

    @property
    def backend(self) -> str:
        return "c" if self.native else "numpy"

    # -- aerodynamics -------------------------------------------------------------------
    def wing_wrenches(self, m: mujoco.MjModel, d: mujoco.MjData) -> dict[str, WingWrench]:
        """Per-wing aerodynamic wrench for the current state (needs positions and cvel)."""
        if self.native:
            out = native.wrenches(m, d)
            return {s: WingWrench(force=out[i, 0], moment=out[i, 1]) for i, s in enumerate(SIDES)}
        return self.numpy_wing_wrenches(m, d)

    def numpy_wing_wrenches(self, m: mujoco.MjModel, d: mujoco.MjData) -> dict[str, WingWrench]:
        """The numpy reference of :meth:`wing_wrenches` (whatever the backend)."""
        body_rot = d.xmat[self.body_id].reshape(3, 3)
        centre = d.xpos[self.body_id]
        out = {}
        vel = np.zeros(6)
        for side in SIDES:
            wid = self.wing_id[side]
            rot = d.xmat[wid].reshape(3, 3)
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, wid, vel, 0)
            force, torque = quasi_steady_wrench(self.aero[side], rot, vel[3:], vel[:3])
            if self.aero[side].added_mass:
                r_rel, w_rel, wd_rel = joint_motion(
                    *joint_state(d.userdata, side, d.time, self.period), side,
                    self.stroke_plane_angle)
                f_am, t_am = added_mass_wrench(self.aero[side], r_rel, w_rel, wd_rel)
                force = force + body_rot @ f_am
                torque = torque + body_rot @ t_am
            arm = d.xpos[wid] - centre
            out[side] = WingWrench(force=force, moment=torque + cross(arm, force))
        return out

    def passive(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        if self.native:
            native.passive(m, d)
            return
        if not self.aerodynamics:
            return
        for wrench in self.wing_wrenches(m, d).values():
            mujoco.mj_applyFT(m, d, wrench.force, wrench.moment, d.xpos[self.body_id],
                              self.body_id, d.qfrc_passive)

    # -- wing drive ---------------------------------------------------------------------
    def drive_accelerations(self, m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
        """Wing-joint accelerations of the drive: reference plus critically damped feedback."""
        omega = 1.0 / (DRIVE_BANDWIDTH_STEPS * m.opt.timestep)
        kp, kd = omega * omega, 2.0 * omega
        acc = []
        for side in SIDES:
            q_ref, qd_ref, qdd_ref = joint_state(d.userdata, side, d.time, self.period)
            q = d.qpos[self.wing_qpos[side]]
            qd = d.qvel[self.wing_dof[side]]
            acc.append(qdd_ref + kp * (q_ref - q) + kd * (qd_ref - qd))
        return np.concatenate(acc)

    def control(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        if self.native:
            native.control(m, d)
            return
        self.numpy_control(m, d)

    def numpy_control(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        """The numpy reference of the wing drive (whatever the backend)."""
        a_w = self.drive_accelerations(m, d)
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        force = d.qfrc_passive - d.qfrc_bias + d.qfrc_applied
        if np.any(d.xfrc_applied):
            for b in np.flatnonzero(np.any(d.xfrc_applied != 0, axis=1)):
                mujoco.mj_applyFT(m, d, d.xfrc_applied[b, :3], d.xfrc_applied[b, 3:],
                                  d.xipos[b], b, force)
        b, w = self.body_dofs, self.wing_dofs
        a_b = np.linalg.solve(M[np.ix_(b, b)], force[b] - M[np.ix_(b, w)] @ a_w)
        tau = M[np.ix_(w, b)] @ a_b + M[np.ix_(w, w)] @ a_w - force[w]
        n = len(WING_JOINTS)
        for i, side in enumerate(SIDES):
            d.ctrl[self.wing_act[side]] = tau[i * n:(i + 1) * n]


class Simulator:
    """One insect in MuJoCo: model, data, wing drive and aerodynamics.

    ``body_joints`` is ``"planar"`` (x, z, pitch) or ``"free"`` (6 DoF); with
    ``aerodynamics=False`` the passive callback applies no air loads (for conservation
    checks; :meth:`aero_wrenches` still evaluates them); ``integrator`` other than RK4 is for
    numerical checks only; ``backend`` is ``"auto"`` (compiled if built, else numpy),
    ``"c"`` or ``"numpy"``. Kinematic parameters
    are set with :meth:`set_kinematics`; :meth:`reset` places the body and the wings at a
    wingbeat phase; :meth:`step` advances with the callbacks installed.
    """

    def __init__(self, spec: InsectSpec, body_joints: BodyJoints = "planar",
                 aerodynamics: bool = True, integrator: str = "RK4", backend: str = "auto"):
        self.spec = spec
        self.body_joints = body_joints
        self.model = compile_xml(model_xml(spec, body_joints, integrator))
        self.data = mujoco.MjData(self.model)
        self.handler = WingHandler(self.model, spec, aerodynamics, backend)
        REGISTRY.register(self.model, self.handler)
        # on the model, not on this object: a caller may keep the model after the Simulator
        weakref.finalize(self.model, forget_model, id(self.model), self.model._address)
        self.period = self.handler.period
        self.timestep = float(self.model.opt.timestep)
        self.steps_per_wingbeat = spec.simulation.steps_per_wingbeat
        self.backend = self.handler.backend
        self.weight = self.model.body_subtreemass[self.handler.body_id] * (
            spec.simulation.gravity_m_s2 * M_PER_S2_TO_MM_PER_MS2)
        self._settled: dict[tuple[bytes, float, float | None],
                            tuple[np.ndarray, np.ndarray]] = {}
        self._workers: list[mujoco.MjData] = []
        self.set_kinematics(spec_kinematics(spec))

    # -- kinematics ---------------------------------------------------------------------
    def set_kinematics(self, left: WingKinematics, right: WingKinematics | None = None,
                       data: mujoco.MjData | None = None) -> None:
        """Store the wing kinematic parameters (right defaults to the mirror of left), in
        force at all times (no switch)."""
        d = self.data if data is None else data
        d.userdata[:] = pack_userdata((left, left if right is None else right))

    def schedule_kinematics(self, left: WingKinematics, right: WingKinematics | None = None,
                            t_switch: float | None = None,
                            data: mujoco.MjData | None = None) -> None:
        """Switch to new parameters phase-continuously: the wings blend from the parameters in
        force now to these over one period starting at ``t_switch`` (default: now)."""
        d = self.data if data is None else data
        _, current, _ = unpack_userdata(d.userdata)
        d.userdata[:] = pack_userdata(current, (left, left if right is None else right),
                                      d.time if t_switch is None else t_switch)

    def kinematics(self, data: mujoco.MjData | None = None) -> dict[str, WingKinematics]:
        return read_kinematics(self.data if data is None else data)

    def place_wings(self, t: float, data: mujoco.MjData | None = None) -> None:
        """Put the wing joints exactly on the analytic kinematics (angles and rates) at t (ms)."""
        d = self.data if data is None else data
        for side in SIDES:
            q, qd, _ = joint_state(d.userdata, side, t, self.period)
            d.qpos[self.handler.wing_qpos[side]] = q
            d.qvel[self.handler.wing_dof[side]] = qd

    def settle_wings(self, t: float, data: mujoco.MjData | None = None) -> None:
        """Put the wing joints on the drive's settled periodic motion at time t (ms).

        The drive's motion does not depend on the body, so it is computed once per
        (kinematics, phase) by flying the drive from the analytic state
        ``SETTLE_BANDWIDTHS`` time constants earlier; what is left of the start-up transient
        is below (1 + 12) e^-12 = 8e-5 of the 1.5e-6 rad pattern, about 1e-10 rad.
        """
        d = self.data if data is None else data
        wings = self.handler.wing_dofs
        qpos_idx = np.concatenate([self.handler.wing_qpos[s] for s in SIDES])
        phase = round((t / self.period) % 1.0, 12)
        old, new, t_switch = unpack_userdata(d.userdata)
        since = None
        if t - self.period >= t_switch + self.period:     # the blend is long over
            userdata = pack_userdata(new)
        elif t <= t_switch:                                # the switch is still to come
            userdata = pack_userdata(old)
        else:   # inside a blend the settled motion depends on the time since the switch too
            userdata = d.userdata.copy()
            since = round((t - t_switch) / self.period, 12)
        key = (userdata.tobytes(), phase, since)
        if key not in self._settled:
            steps = int(SETTLE_BANDWIDTHS * DRIVE_BANDWIDTH_STEPS)
            scratch = mujoco.MjData(self.model)
            scratch.userdata[:] = d.userdata
            scratch.time = t - steps * self.timestep
            self.place_wings(scratch.time, scratch)
            with REGISTRY.installed():
                mujoco.mj_forward(self.model, scratch)
            self.step(steps, scratch)
            self._settled[key] = (scratch.qpos[qpos_idx].copy(), scratch.qvel[wings].copy())
        d.qpos[qpos_idx], d.qvel[wings] = self._settled[key]

    # -- body state ---------------------------------------------------------------------
    def set_body_state(self, state: dict[str, float], data: mujoco.MjData | None = None) -> None:
        """Set the body from Sun-convention values (missing keys are zero)."""
        d = self.data if data is None else data
        g = {k: float(state.get(k, 0.0)) for k in
             ("u", "w", "q", "theta", "x", "z", "v", "p", "r", "phi", "y", "psi")}
        if self.body_joints == "planar":
            th = g["theta"]
            d.qpos[:3] = [g["x"], g["z"], th]
            d.qvel[:3] = [g["u"] * np.cos(th) + g["w"] * np.sin(th),
                          g["u"] * np.sin(th) - g["w"] * np.cos(th), g["q"]]
            return
        rot_sun = euler_to_matrix(g["phi"], g["theta"], g["psi"])
        rot = FLIP @ rot_sun @ FLIP
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, rot.ravel())
        d.qpos[:7] = [g["x"], g["y"], g["z"], *quat]
        v_body = FLIP @ np.array([g["u"], g["v"], g["w"]])
        d.qvel[:6] = [*(rot @ v_body), *(FLIP @ np.array([g["p"], g["q"], g["r"]]))]

    def body_state(self, data: mujoco.MjData | None = None) -> dict[str, float]:
        """The body state in Sun's convention, with positions (mm) and heading."""
        d = self.data if data is None else data
        if self.body_joints == "planar":
            x, z, th = d.qpos[:3]
            vx, vz, qd = d.qvel[:3]
            return {"u": vx * np.cos(th) + vz * np.sin(th), "w": vx * np.sin(th) - vz * np.cos(th),
                    "q": qd, "theta": th, "x": x, "z": z}
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, d.qpos[3:7])
        rot = rot.reshape(3, 3)
        phi, theta, psi = matrix_to_euler(FLIP @ rot @ FLIP)
        u, v, w = FLIP @ (rot.T @ d.qvel[:3])
        p, q, r = FLIP @ d.qvel[3:6]
        return {"u": u, "w": w, "q": q, "theta": theta, "v": v, "p": p, "r": r, "phi": phi,
                "x": d.qpos[0], "y": d.qpos[1], "z": d.qpos[2], "psi": psi}

    def reset(self, body: dict[str, float] | None = None, time: float = 0.0,
              data: mujoco.MjData | None = None) -> None:
        """Body at the given state (default: reference attitude at rest), wings on the drive's
        settled motion at ``time`` (ms), then ``mj_forward``."""
        d = self.data if data is None else data
        kin = d.userdata.copy()
        mujoco.mj_resetData(self.model, d)
        d.userdata[:] = kin
        d.time = time
        self.set_body_state(body or {}, d)
        self.settle_wings(time, d)
        with REGISTRY.installed():
            mujoco.mj_forward(self.model, d)

    def step(self, n: int = 1, data: mujoco.MjData | None = None) -> None:
        """Advance ``n`` timesteps with the aerodynamics and the wing drive."""
        d = self.data if data is None else data
        with REGISTRY.installed():
            for _ in range(n):
                mujoco.mj_step(self.model, d)

    def rollout_workers(self, n: int) -> list[mujoco.MjData]:
        """``n`` scratch MjData for threaded ``mujoco.rollout`` calls (kept between calls)."""
        while len(self._workers) < n:
            self._workers.append(mujoco.MjData(self.model))
        return self._workers[:n]

    # -- forces -------------------------------------------------------------------------
    def aero_wrenches(self, data: mujoco.MjData | None = None) -> dict[str, WingWrench]:
        """Per-wing aerodynamic wrench at the current state, without stepping.

        Runs MuJoCo's position and velocity stages (no callbacks) and evaluates the same maths
        the passive callback applies.
        """
        d = self.data if data is None else data
        m = self.model
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        return self.handler.wing_wrenches(m, d)

    def wing_angles(self, data: mujoco.MjData | None = None) -> np.ndarray:
        """(stroke, deviation, pitch) of left then right wing, rad."""
        d = self.data if data is None else data
        return np.concatenate([d.qpos[self.handler.wing_qpos[s]] for s in SIDES])

    def wing_reference(self, t: float, data: mujoco.MjData | None = None) -> np.ndarray:
        d = self.data if data is None else data
        return np.concatenate([joint_state(d.userdata, s, t, self.period)[0] for s in SIDES])


def forget_model(model_id: int, model_address: int) -> None:
    """Remove a model from the callback registry and the compiled backend's table."""
    REGISTRY.unregister(model_id)
    native.unregister(model_address)


def euler_to_matrix(phi: float, theta: float, psi: float) -> np.ndarray:
    """Body-to-world rotation from Z-Y-X (yaw psi, pitch theta, roll phi) angles."""
    cf, sf, ct, st, cp, sp = (np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta),
                              np.cos(psi), np.sin(psi))
    return np.array([
        [ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
        [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
        [-st, sf * ct, cf * ct],
    ])


def matrix_to_euler(rot: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`euler_to_matrix`: (phi, theta, psi)."""
    theta = -np.arcsin(np.clip(rot[2, 0], -1.0, 1.0))
    return float(np.arctan2(rot[2, 1], rot[2, 2])), float(theta), float(
        np.arctan2(rot[1, 0], rot[0, 0]))
