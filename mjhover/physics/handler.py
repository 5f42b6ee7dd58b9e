"""A model's wing handler: its aerodynamics (mjcb_passive) and wing drive (mjcb_control).

:func:`attach` is the one way to give an insect model its physics, for the
:class:`~mjhover.physics.simulator.Simulator` and the dm_control physics alike: it builds the
:class:`WingHandler`, stamps the model as attached (the mjhover marker,
:mod:`mjhover.insect.model`),
enters it in the compiled backend's table when that backend runs, registers the handler with
the callback :data:`~mjhover.physics.callbacks.REGISTRY`, and ties both entries to the model's
lifetime (they go when the model is freed, and act on no other model).
:meth:`WingHandler.detach` removes them at once (``env.close()``).

The numpy path here is the readable reference of the compiled callbacks
(:mod:`mjhover.physics.native`):
the strip forces of :mod:`mjhover.physics.aero` on the wing motion MuJoCo computed, and the drive of
:mod:`mjhover.physics.drive`. Units mm, mg, ms; wrenches in world axes.
"""

from __future__ import annotations

import os
import weakref
from dataclasses import dataclass

import mujoco
import numpy as np

from mjhover.core.errors import ParameterError
from mjhover.insect.circulation import LAG_TERMS, CirculationLag
from mjhover.insect.inflow import sector_centroid
from mjhover.insect.kinematics import (
    SIDES,
    SPAN_SIGN,
    blend_weight,
    cross,
    joint_motion,
    joint_state,
    stroke_plane_rotation,
    unpack_userdata,
)
from mjhover.insect.model import INFLOW_ACTUATOR, lag_actuator, stamp_address
from mjhover.insect.resolved import resolve
from mjhover.physics import native
from mjhover.physics.aero import (
    AeroModel,
    added_mass_wrench,
    aero_model,
    deficit_wrench,
    lag_inputs,
    quasi_steady_wrench,
)
from mjhover.physics.callbacks import REGISTRY
from mjhover.physics.drive import ModelIndices, apply_drive
from mjhover.spec import InsectSpec

BACKENDS = ("auto", "c", "numpy")


@dataclass(frozen=True)
class WingWrench:
    """Aerodynamic force (mN) and moment about the body CoM (mN mm) of one wing, world axes."""

    force: np.ndarray
    moment: np.ndarray


@dataclass(frozen=True)
class LagTerms:
    """One wing's Wagner-lag inputs at one instant: the change dGamma of its reference
    section's circulation (mm^2/ms), the section's speed through the air (mm/ms), and the
    force (mN) and moment about the body CoM (mN mm, world axes) of a unit circulation deficit
    (D = 1 mm^2/ms); the wing's wrench is linear in D."""

    change: float
    speed: float
    force: np.ndarray
    moment: np.ndarray


class WingHandler:
    """Aerodynamics and wing drive of one insect model (numpy, or the compiled backend).

    Build it with :func:`attach`. The handler refers to its model weakly: the callback
    registry keeps handlers, and must not keep their models alive.
    """

    def __init__(self, model: mujoco.MjModel, spec: InsectSpec, aerodynamics: bool = True):
        self._model = weakref.ref(model)
        self.aerodynamics = aerodynamics
        insect = resolve(spec)
        self.period = insect.period_ms
        self.stroke_plane_angle = np.radians(spec.kinematics.stroke_plane_angle_deg)
        strips = insect.planform
        self.aero: dict[str, AeroModel] = {
            side: aero_model(spec, strips, SPAN_SIGN[side]) for side in SIDES}
        self.indices = ModelIndices.of(model)
        # the inflow state (docs/stateful-aero.md): its disc, actuator and activation address
        self.inflow = insect.inflow
        self.inflow_act = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR,
                                            INFLOW_ACTUATOR)
        if (self.inflow is None) != (self.inflow_act < 0):
            raise ParameterError(
                f"model: aero.inflow is {spec.aero.inflow!r} but the model "
                f"{'has no' if self.inflow_act < 0 else 'has an'} {INFLOW_ACTUATOR!r} "
                "actuator; build the model from the same spec")
        self.inflow_adr = (-1 if self.inflow_act < 0
                           else int(model.actuator_actadr[self.inflow_act]))
        # the Wagner lag's states (docs/stateful-aero.md section 7): per wing, the actuators
        # and activation addresses of its slow and fast term
        self.circulation: CirculationLag | None = insect.circulation
        self.lag_act = {side: [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR,
                                                 lag_actuator(side, term))
                               for term in LAG_TERMS] for side in SIDES}
        found = [a >= 0 for ids in self.lag_act.values() for a in ids]
        if any(found) != (self.circulation is not None) or any(found) != all(found):
            raise ParameterError(
                f"model: aero.circulation is {spec.aero.circulation!r} but the model's "
                "Wagner-lag actuators (lag_<side>_<term>) do not match it; build the model "
                "from the same spec")
        self.lag_adr = {side: [int(model.actuator_actadr[a]) if a >= 0 else -1 for a in ids]
                        for side, ids in self.lag_act.items()}
        self.native = False   # set by attach once the compiled backend has the model
        self.attached = False   # set by attach, cleared by detach
        self._native_entry: native.NativeEntry | None = None
        self._forget: weakref.finalize | None = None

    @property
    def model(self) -> mujoco.MjModel | None:
        """The handler's model, or None once it no longer exists."""
        return self._model()

    @property
    def backend(self) -> str:
        return "c" if self.native else "numpy"

    def detach(self) -> None:
        """Remove the model from the compiled backend's table and the callback registry now,
        instead of when the model is freed (idempotent; the finalizers then do nothing). The
        model stays stamped, so stepping it afterwards is refused (NotAttachedError, or
        mujoco.FatalError from the compiled callbacks)."""
        if self._native_entry is not None:
            self._native_entry.release()
        if self._forget is not None:
            self._forget()
        self.attached = False

    # -- aerodynamics -------------------------------------------------------------------
    def wing_wrenches(self, m: mujoco.MjModel, d: mujoco.MjData) -> dict[str, WingWrench]:
        """Per-wing aerodynamic wrench for the current state (needs positions and cvel)."""
        if self.native:
            out = native.wrenches(m, d)
            return {s: WingWrench(force=out[i, 0], moment=out[i, 1]) for i, s in enumerate(SIDES)}
        return self.numpy_wing_wrenches(m, d)

    def inflow_perturbation(self, d: mujoco.MjData) -> float:
        """The inflow's change from hover that acts on the wings, act - v_0 (mm/ms), or 0
        without an inflow state."""
        if self.inflow is None:
            return 0.0
        return float(d.act[self.inflow_adr]) - self.inflow.hover_inflow

    def disc_climb(self, m: mujoco.MjModel, d: mujoco.MjData) -> float:
        """The climb velocity of the inflow's disc along its normal (mm/ms; needs positions
        and cvel; 0 without an inflow state): the velocity of its area centroid, the mean of
        the two wings' sectors' (each fixed in the body for given kinematics: the hinge's
        velocity plus the body's rotation about it)."""
        if self.inflow is None:
            return 0.0
        ix = self.indices
        body_rot = d.xmat[ix.body_id].reshape(3, 3)
        normal = body_rot @ np.array(self.inflow.normal_body)
        spin, vel = np.zeros(6), np.zeros(6)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, ix.body_id, spin, 0)
        plane = stroke_plane_rotation(self.stroke_plane_angle)
        climb = 0.0
        for side in SIDES:
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, ix.wing_id[side], vel, 0)
            arm = body_rot @ (plane @ self._sector_offset(d.userdata, side, d.time))
            climb += 0.5 * float((vel[3:] + cross(spin[:3], arm)) @ normal)
        return climb

    def _sector_offset(self, userdata: np.ndarray, side: str, t: float) -> np.ndarray:
        """:func:`~mjhover.insect.inflow.sector_centroid` of the kinematics in force at ``t``,
        blended over a switch as :func:`~mjhover.insect.kinematics.joint_state` blends the
        angles."""
        old, new, t_switch = unpack_userdata(userdata)
        i, sign, radius = SIDES.index(side), SPAN_SIGN[side], self.inflow.radius_mm

        def of(k) -> np.ndarray:
            return sector_centroid(k.stroke_amplitude, k.mean_stroke, radius, sign)

        if t >= t_switch + self.period or t < t_switch:
            return of((old if t < t_switch else new)[i])
        b = blend_weight(t, t_switch, self.period)[0]
        o, n = of(old[i]), of(new[i])
        return o + b * (n - o)

    def numpy_wing_wrenches(self, m: mujoco.MjModel, d: mujoco.MjData) -> dict[str, WingWrench]:
        """The numpy reference of :meth:`wing_wrenches` (whatever the backend)."""
        return self._numpy_wrenches(m, d)[0]

    def _numpy_wrenches(self, m: mujoco.MjModel, d: mujoco.MjData, deficit: bool = True
                        ) -> tuple[dict[str, WingWrench], float, float, dict[str, LagTerms]]:
        """The wrenches, the thrust along the disc normal (the quasi-steady forces, mN), the
        disc's climb velocity along it (:meth:`disc_climb`, mm/ms) and, with a Wagner lag,
        each wing's :class:`LagTerms`; each strip's velocity through the air gains the
        inflow's perturbation along the normal (the thrust and climb are 0 without an
        inflow). With ``deficit`` the wrenches (and the thrust) hold the lag's circulation
        deficit of the states in ``d.act``; without it, none (for the cycle means, which
        add their periodic deficit from the :class:`LagTerms`)."""
        ix = self.indices
        body_rot = d.xmat[ix.body_id].reshape(3, 3)
        centre = d.xpos[ix.body_id]
        out, lag = {}, {}
        vel = np.zeros(6)
        normal = (np.zeros(3) if self.inflow is None
                  else body_rot @ np.array(self.inflow.normal_body))
        inflow = self.inflow_perturbation(d)
        thrust = 0.0
        body_vel = np.zeros(6)
        if self.circulation is not None:
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, ix.body_id, body_vel, 0)
        for side in SIDES:
            wid = ix.wing_id[side]
            rot = d.xmat[wid].reshape(3, 3)
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, wid, vel, 0)
            arm = d.xpos[wid] - centre
            if self.circulation is not None:
                # the wing's motion relative to the body: its own flapping, which does not lag
                omega_wing = vel[:3] - body_vel[:3]
                v_wing = vel[3:] - body_vel[3:] - cross(body_vel[:3], arm)
            if self.inflow is not None:
                vel[3:] = vel[3:] + inflow * normal
            force, torque = quasi_steady_wrench(self.aero[side], rot, vel[3:], vel[:3])
            if self.circulation is not None:
                change, speed = lag_inputs(self.aero[side], rot, vel[3:], vel[:3], v_wing,
                                           omega_wing)
                f_unit, t_unit = deficit_wrench(self.aero[side], rot, vel[3:], vel[:3], 1.0)
                lag[side] = LagTerms(change=change, speed=speed, force=f_unit,
                                     moment=t_unit + cross(arm, f_unit))
                if deficit:
                    states = d.act[self.lag_adr[side]]
                    scale = float(CirculationLag.deficit(states, change))
                    force, torque = force + scale * f_unit, torque + scale * t_unit
            if self.inflow is not None:
                thrust += float(force @ normal)
            if self.aero[side].added_mass:
                r_rel, w_rel, wd_rel = joint_motion(
                    *joint_state(d.userdata, side, d.time, self.period), side,
                    self.stroke_plane_angle)
                f_am, t_am = added_mass_wrench(self.aero[side], r_rel, w_rel, wd_rel)
                force = force + body_rot @ f_am
                torque = torque + body_rot @ t_am
            out[side] = WingWrench(force=force, moment=torque + cross(arm, force))
        return out, thrust, self.disc_climb(m, d), lag

    def lag_terms(self, m: mujoco.MjModel, d: mujoco.MjData
                  ) -> tuple[dict[str, WingWrench], dict[str, LagTerms]]:
        """The wrenches without the lag's deficit and each wing's :class:`LagTerms` (empty
        without a lag), from the numpy maths (positions and cvel computed)."""
        wrenches, _, _, lag = self._numpy_wrenches(m, d, deficit=False)
        return wrenches, lag

    def passive(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        """mjcb_passive: add the aerodynamic wrenches to ``qfrc_passive``."""
        if self.native:
            native.passive(m, d)
            return
        if not self.aerodynamics:
            return
        body = self.indices.body_id
        wrenches, thrust, climb, lag = self._numpy_wrenches(m, d)
        if self.inflow is not None:
            d.ctrl[self.inflow_act] = self.inflow.control(float(d.act[self.inflow_adr]),
                                                          thrust, climb)
        for side, terms in lag.items():
            for act, adr in zip(self.lag_act[side], self.lag_adr[side], strict=True):
                d.ctrl[act] = self.circulation.control(float(d.act[adr]), terms.change,
                                                       terms.speed)
        for wrench in wrenches.values():
            mujoco.mj_applyFT(m, d, wrench.force, wrench.moment, d.xpos[body], body,
                              d.qfrc_passive)

    # -- wing drive ---------------------------------------------------------------------
    def control(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        """mjcb_control: the wing motors' torques (:mod:`mjhover.physics.drive`)."""
        if self.native:
            native.control(m, d)
            return
        apply_drive(self.indices, m, d, self.period)


def attach(model: mujoco.MjModel, spec: InsectSpec, aerodynamics: bool = True,
           backend: str = "auto") -> WingHandler:
    """Give an insect model its aerodynamics and wing drive, for as long as the model lives.

    ``backend`` is ``"auto"`` (compiled if built, else numpy with one warning), ``"c"``
    (RuntimeError if unavailable) or ``"numpy"``. With ``aerodynamics=False`` the passive
    callback applies no air loads (for conservation checks).
    """
    if backend not in BACKENDS:
        raise ParameterError(f"backend: {backend!r} is not one of {', '.join(BACKENDS)}")
    handler = WingHandler(model, spec, aerodynamics)
    address = stamp_address(model)
    previous = None if address is None else float(model.numeric_data[address])
    if address is not None:
        model.numeric_data[address] = new_stamp()   # read by native.register
    try:
        handler._native_entry = None if backend == "numpy" else native.register(handler)
    except BaseException:
        if address is not None:
            model.numeric_data[address] = previous
        raise
    handler.native = handler._native_entry is not None
    if backend == "c" and not handler.native:
        raise RuntimeError(f"compiled backend unavailable: {native.unavailable_reason()}")
    if backend == "auto" and not handler.native:
        native.warn_numpy_fallback()
    REGISTRY.register(model, handler)
    # on the model, not on a simulator: a caller may keep the model after the simulator
    handler._forget = weakref.finalize(model, forget_model, id(model), handler)
    handler.attached = True
    return handler


def new_stamp() -> float:
    """A fresh attachment stamp: a random nonzero integer below 2**53 (exact as a double)."""
    return float(int.from_bytes(os.urandom(7), "little") % (2**53 - 1) + 1)


def forget_model(model_id: int, handler: WingHandler) -> None:
    """Remove a model's handler from the callback registry (if it is still this handler)."""
    REGISTRY.unregister(model_id, handler)
